"""Exact POMDP value iteration with incremental pruning: the tests' oracle for small models
(test_sarsop.py, test_pomdp_solvers.py check the solvers' bounds against it; not shipped).

Each step applies the exact Bellman operator ``H`` to a set of alpha vectors (Cassandra, Littman
& Zhang 1997, incremental pruning: prune every ``(a, o)`` projection, then each partial cross
sum, then the union over actions), removing vectors that are maximal nowhere by Lark's linear
program (``scipy.optimize.linprog``, HiGHS).

Two sequences run side by side and bracket ``V*``: one from the blind-policy vectors
(``V_0 <= H V_0 <= V*``, increasing), one from the QMDP vectors (``V* <= H V_0 <= V_0``,
decreasing); after ``n`` steps both are within ``gamma^n`` times their initial distance of
``V*``, so ``lower <= V*(b0) <= upper`` holds at every step and the gap shrinks geometrically.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from uascma.errors import UascmaError
from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.value_bounds import blind_vectors, qmdp_vectors


class ExactSolverLimitError(UascmaError):
    """Exact value iteration produced more vectors than allowed (the model is too large)."""


def _remove_pointwise_dominated(vectors: np.ndarray, actions: np.ndarray,
                                tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Drop duplicates (within ``tol``) and vectors pointwise dominated by another one."""
    order = np.lexsort(vectors.T[::-1])
    vectors, actions = vectors[order], actions[order]
    keep = np.ones(vectors.shape[0], dtype=bool)
    for i in range(vectors.shape[0]):
        if not keep[i]:
            continue
        others = keep.copy()
        others[i] = False
        dominated_by = np.all(vectors[others] >= vectors[i] - tol, axis=1)
        if np.any(dominated_by):
            keep[i] = False
    return vectors[keep], actions[keep]


def _witness_lp(candidate: np.ndarray, kept: np.ndarray) -> tuple[float, np.ndarray | None]:
    """Largest ``d`` with ``(candidate - u) . b >= d`` for all kept ``u``; the belief found."""
    n_s = candidate.shape[0]
    # variables (b_1..b_S, d); maximise d
    cost = np.zeros(n_s + 1)
    cost[-1] = -1.0
    a_ub = np.hstack([kept - candidate, np.ones((kept.shape[0], 1))])
    b_ub = np.zeros(kept.shape[0])
    a_eq = np.hstack([np.ones((1, n_s)), np.zeros((1, 1))])
    bounds = [(0.0, None)] * n_s + [(None, None)]
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=bounds,
                     method="highs")
    if result.status != 0:
        return -np.inf, None
    return float(-result.fun), result.x[:n_s]


def _prune_two_states(vectors: np.ndarray, actions: np.ndarray,
                      tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Upper envelope of the lines ``v0 + p (v1 - v0)`` over ``p`` in ``[0, 1]`` (``S = 2``).

    Convex-hull sweep over the lines sorted by slope, then a line is kept where it beats its
    hull neighbours by more than ``tol`` somewhere in ``[0, 1]`` (the LP test's criterion).
    """
    v0, slope = vectors[:, 0], vectors[:, 1] - vectors[:, 0]
    order = np.lexsort((v0, slope))  # by slope, then intercept
    hull: list[int] = []

    def crossing(i: int, j: int) -> float:
        return (v0[i] - v0[j]) / (slope[j] - slope[i])

    for k in order:
        if hull and slope[hull[-1]] == slope[k]:
            hull.pop()  # same slope, lower or equal intercept (sorted): k replaces it
        while len(hull) >= 2 and crossing(hull[-2], k) <= crossing(hull[-2], hull[-1]):
            hull.pop()
        hull.append(int(k))
    # hull lines are ordered by increasing slope, i.e. left to right along p. Sweep them,
    # comparing each with the last line kept and the next hull line, so that near-twins are
    # dropped one at a time and each drop costs at most tol against what remains.
    kept: list[int] = []
    for i, k in enumerate(hull):
        left = kept[-1] if kept else None
        right = hull[i + 1] if i + 1 < len(hull) else None
        lo = 0.0 if left is None else max(crossing(left, k), 0.0)
        hi = 1.0 if right is None else min(crossing(k, right), 1.0)
        if hi < lo:
            continue  # its interval misses [0, 1] once the left neighbour is known
        neighbours = [j for j in (left, right) if j is not None]
        if not neighbours:
            kept.append(k)
            continue
        # the advantage over the neighbours is concave piecewise linear in p: its maximum
        # is at an interval end or where the two neighbours cross
        probes = [lo, hi]
        if len(neighbours) == 2:
            probes.append(min(max(crossing(left, right), lo), hi))
        probes_p = np.array(probes)
        mine = v0[k] + slope[k] * probes_p
        best_other = np.max([v0[j] + slope[j] * probes_p for j in neighbours], axis=0)
        if float(np.max(mine - best_other)) > tol:
            kept.append(k)
    if not kept:
        kept = [hull[int(np.argmax(v0[hull] + 0.5 * slope[hull]))]]
    index = np.array(kept)
    return vectors[index], actions[index]


def prune(vectors: np.ndarray, actions: np.ndarray, tol: float,
          probes: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The parsimonious subset of ``vectors`` ``(K, S)``: those maximal at some belief.

    Vectors maximal at a probe belief (corners, the centre, and witnesses found before, kept in
    ``probes``) are kept without a linear program; every other candidate is tested by Lark's
    :func:`_witness_lp` against the kept ones, and if it wins somewhere by more than ``tol`` the
    best vector at that witness belief is kept and the witness joins the probes.
    """
    vectors, actions = _remove_pointwise_dominated(vectors, actions, tol)
    if vectors.shape[0] <= 1:
        return vectors, actions
    if vectors.shape[1] == 2:
        return _prune_two_states(vectors, actions, tol)
    return _prune_lp(vectors, actions, tol, probes)


def _prune_lp(vectors: np.ndarray, actions: np.ndarray, tol: float,
              probes: list[np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Lark's filter with probe beliefs (see :func:`prune`)."""
    n_s = vectors.shape[1]
    if probes is None:
        probes = []
    probe_matrix = np.vstack([np.eye(n_s), np.full((1, n_s), 1.0 / n_s), *probes])
    chosen = list(dict.fromkeys(int(i) for i in np.argmax(vectors @ probe_matrix.T, axis=0)))
    chosen_set = set(chosen)
    remaining = [i for i in range(vectors.shape[0]) if i not in chosen_set]
    while remaining:
        i = remaining.pop()
        margin, witness = _witness_lp(vectors[i], vectors[chosen])
        if margin <= tol or witness is None:
            continue
        probes.append(witness)
        candidates = [i, *remaining]
        best = candidates[int(np.argmax(vectors[candidates] @ witness))]
        chosen.append(best)
        if best != i:
            remaining.remove(best)
            remaining.append(i)  # test it again against the larger kept set
    return vectors[chosen], actions[chosen]


def bellman_step(model: CompiledPOMDP, vectors: np.ndarray, tol: float,
                 max_vectors: int) -> tuple[np.ndarray, np.ndarray]:
    """One exact Bellman backup of the value function ``max_k vectors[k] . b``, pruned."""
    gamma = model.discount
    n_o = model.n_observations
    all_vectors, all_actions = [], []
    probes: list[np.ndarray] = []
    for a in range(model.n_actions):
        partial = None
        for o in range(n_o):
            # projection: gamma T[a] (O[a][:, o] * alpha) + R[:, a] / |O|
            projected = gamma * (model.transitions[a] @ (vectors * model.observations[a][:, o]).T).T
            projected = projected + model.rewards[:, a] / n_o
            projected, _ = prune(projected, np.zeros(projected.shape[0], dtype=np.int64), tol,
                                 probes)
            if partial is None:
                partial = projected
                continue
            summed = (partial[:, None, :] + projected[None, :, :]).reshape(-1, vectors.shape[1])
            if summed.shape[0] > 50 * max_vectors:
                raise ExactSolverLimitError(f"cross sum of {summed.shape[0]} vectors exceeds "
                                            f"the limit (max_vectors={max_vectors})")
            partial, _ = prune(summed, np.zeros(summed.shape[0], dtype=np.int64), tol, probes)
        all_vectors.append(partial)
        all_actions.append(np.full(partial.shape[0], a, dtype=np.int64))
    result = prune(np.vstack(all_vectors), np.concatenate(all_actions), tol, probes)
    if result[0].shape[0] > max_vectors:
        raise ExactSolverLimitError(f"{result[0].shape[0]} vectors after pruning exceed "
                                    f"max_vectors={max_vectors}")
    return result


@dataclass(frozen=True)
class ExactValueIteration:
    """Exact finite-horizon value iteration bracketing ``V*(b0)`` (small models only).

    Attributes:
        precision: stop when the bracket at ``b0`` is at most this wide (reward units).
        max_horizon: stop after this many Bellman steps (``stopped_by="converged"``).
        max_vectors: raise :class:`ExactSolverLimitError` if a value function grows larger.
        tolerance: LP margin below which a vector counts as maximal nowhere, as a fraction
            of the reward scale ``(Rmax - Rmin) / (1 - gamma)``.
    """

    precision: float = 1e-4
    max_horizon: int = 2000
    max_vectors: int = 2000
    tolerance: float = 1e-10

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The policy of the lower sequence's last value function."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and info with the bracket ``lower <= V*(b0) <= upper``."""
        start = time.perf_counter()
        model = compile_pomdp(pomdp)
        b0 = model.initial_belief
        r = model.rewards
        scale = float((r.max() - r.min()) / (1.0 - model.discount)) or 1.0
        tol = self.tolerance * scale
        low_v = blind_vectors(model)[0]
        low_a = np.arange(model.n_actions)
        high_v = qmdp_vectors(model)[0]
        lower, upper = float(np.max(low_v @ b0)), float(np.max(high_v @ b0))
        # each pruning stage may drop a vector that wins by at most tol somewhere; over a step
        # that is at most (O + 2) tol, and discounted over all steps (O + 2) tol / (1 - gamma)
        slack = (model.n_observations + 2) * tol / (1.0 - model.discount)
        steps = 0
        stopped_by = "converged"
        while steps < self.max_horizon:
            if upper - lower <= self.precision:
                stopped_by = "precision"
                break
            low_v, low_a = bellman_step(model, low_v, tol, self.max_vectors)
            high_v, _ = bellman_step(model, high_v, tol, self.max_vectors)
            steps += 1
            # the sequences are monotone; keeping the best so far guards against LP round-off
            lower = max(lower, float(np.max(low_v @ b0)))
            upper = min(upper, float(np.max(high_v @ b0)) + slack)
            if lower > upper + 1e-9 * scale:
                raise RuntimeError(f"exact value iteration is inconsistent at step {steps}: "
                                   f"lower {lower!r} > upper {upper!r}")
        policy = AlphaVectorPolicy(low_v, low_a, pomdp.actions, pomdp.states)
        info = SolveInfo(lower=lower, upper=upper, time_s=time.perf_counter() - start,
                         alpha_vectors=policy.n_vectors, beliefs=0, iterations=steps,
                         backups=steps, stopped_by=stopped_by,
                         extra={"solver": "exact", "upper_vectors": int(high_v.shape[0])})
        return policy, info
