"""Exact analysis of finite Markov chains: reachability, absorption and total reward.

Generic numerical kernels (they know nothing of what the states mean) for the chain a policy
induces on a model: ``P[s, s']`` a row-stochastic matrix (dense or scipy sparse), ``r[s]`` the
reward collected on each visit to ``s``, ``initial[s]`` the initial distribution.

Infinite horizon (Kemeny & Snell 1960, *Finite Markov Chains*, ch. III; the method of probabilistic
model checkers, Baier & Katoen 2008, *Principles of Model Checking*, sec. 10.1):

- :func:`reach_probability`: ``x[s] = P_s(F target)``. States that cannot reach the target in the
  graph of ``P`` get 0 (the "Prob0" precomputation), the target gets 1, and the rest solve the
  linear system ``(I - P_qq) x_q = P_q,target 1``, which is non-singular once the Prob0 states are
  removed.
- :func:`expected_visits`: ``v = initial_Q (I - Q)^{-1}`` over the non-absorbing states ``Q``, one
  sparse solve of the transposed system; requires that absorption is certain from every state the
  chain reaches (checked, :class:`ChainError` otherwise).
- :func:`total_reward`: ``v . r``, the expected undiscounted reward until absorption.

Finite horizon ``K`` (the transition-matrix simulator's step limit): :func:`propagate` returns the
distributions ``p_0 .. p_K``; :func:`bounded_reach_probability` and :func:`bounded_total_reward`
sum them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from scipy import sparse
from scipy.sparse import linalg as splinalg

from uascma.errors import UascmaError
from uascma.validate import check_size

#: Tolerance on row sums of a chain's matrix.
ROW_SUM_TOLERANCE = 1e-9


class ChainError(UascmaError):
    """A chain is malformed or its absorption is not certain; the message says which states."""


#: a chain's transition matrix as the functions below take it: dense or sparse
ChainMatrix: TypeAlias = np.ndarray | sparse.sparray | sparse.spmatrix


def as_csr(matrix: ChainMatrix) -> sparse.csr_array:
    """``matrix`` as a CSR array of floats, checked square and row-stochastic."""
    m = sparse.csr_array(matrix, dtype=float)
    if m.shape[0] != m.shape[1]:
        raise ChainError(f"transition matrix has shape {m.shape}, expected a square matrix")
    if m.nnz and m.data.min() < -ROW_SUM_TOLERANCE:
        raise ChainError("transition matrix has a negative entry")
    sums = np.asarray(m.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE)
    if len(bad):
        raise ChainError(f"row {bad[0]} of the transition matrix sums to {sums[bad[0]]:.12g}, "
                         f"not 1 ({len(bad)} bad rows)")
    return m


def absorbing_mask(P: sparse.csr_array) -> np.ndarray:
    """``(S,)`` bool: the states ``s`` with ``P[s, s] = 1``."""
    result: np.ndarray = np.abs(P.diagonal() - 1.0) <= ROW_SUM_TOLERANCE
    return result


def reachable_mask(P: sparse.csr_array, initial: np.ndarray) -> np.ndarray:
    """``(S,)`` bool: the states reachable in the graph of ``P`` from the support of ``initial``."""
    start = np.flatnonzero(np.asarray(initial) > 0)
    seen = np.zeros(P.shape[0], dtype=bool)
    seen[start] = True
    frontier = start
    graph = sparse.csr_array(P > 0)
    while len(frontier):
        nxt = np.unique(graph[frontier].indices)
        frontier = nxt[~seen[nxt]]
        seen[frontier] = True
    return seen


def can_reach_mask(P: sparse.csr_array, target: np.ndarray) -> np.ndarray:
    """``(S,)`` bool: the states from which some path of positive probability reaches ``target``."""
    return reachable_mask(sparse.csr_array(P.T), np.asarray(target, dtype=float))


def reach_probability(P: ChainMatrix, target: np.ndarray) -> np.ndarray:
    """``x[s] = P(eventually in target | start in s)`` for every state, shape ``(S,)``."""
    P = as_csr(P)
    target = np.asarray(target, dtype=bool)
    x = np.zeros(P.shape[0])
    x[target] = 1.0
    unknown = can_reach_mask(P, target) & ~target
    if unknown.any():
        q = np.flatnonzero(unknown)
        a = sparse.identity(len(q), format="csc") - P[q][:, q].tocsc()
        b = np.asarray(P[q][:, np.flatnonzero(target)].sum(axis=1)).ravel()
        x[q] = np.atleast_1d(splinalg.spsolve(a, b))
    return np.clip(x, 0.0, 1.0)


def expected_visits(P: ChainMatrix, initial: np.ndarray,
                    absorbing: np.ndarray | None = None) -> np.ndarray:
    """Expected number of visits ``v[s]`` to every non-absorbing state before absorption.

    ``absorbing`` defaults to the states with ``P[s, s] = 1``; their entries of the result are 0.

    Raises:
        ChainError: a state the chain reaches from ``initial`` cannot reach an absorbing state
            (absorption is not certain, so some expected visit count is infinite).
    """
    P = as_csr(P)
    initial = np.asarray(initial, dtype=float)
    absorbing = absorbing_mask(P) if absorbing is None else np.asarray(absorbing, dtype=bool)
    reach = reachable_mask(P, initial) & ~absorbing
    stuck = reach & ~can_reach_mask(P, absorbing)
    if stuck.any():
        raise ChainError(f"absorption is not certain: {int(stuck.sum())} reachable state(s) "
                         f"(first: index {int(np.flatnonzero(stuck)[0])}) never reach an "
                         "absorbing state")
    v = np.zeros(P.shape[0])
    q = np.flatnonzero(reach)
    if len(q):
        a = sparse.identity(len(q), format="csc") - P[q][:, q].T.tocsc()
        v[q] = np.atleast_1d(splinalg.spsolve(a, initial[q]))
    return np.maximum(v, 0.0)


def total_reward(P: ChainMatrix, rewards: np.ndarray, initial: np.ndarray,
                 absorbing: np.ndarray | None = None) -> float:
    """Expected undiscounted reward ``sum_t r(S_t)`` until absorption (absorbing states pay
    nothing): ``expected_visits . rewards``."""
    return float(expected_visits(P, initial, absorbing) @ np.asarray(rewards, dtype=float))


def propagate(P: ChainMatrix, initial: np.ndarray, steps: int) -> np.ndarray:
    """The distributions ``p_t = p_0 P^t`` for ``t = 0 .. steps``, shape ``(steps + 1, S)``."""
    if steps < 0:
        raise ChainError(f"steps must be >= 0, got {steps}")
    P = as_csr(P)
    check_size(f"{steps + 1:,} steps x {P.shape[0]:,} states of distributions",
               (steps + 1) * P.shape[0], 8)
    pt = sparse.csr_array(P.T)
    out = np.empty((steps + 1, P.shape[0]))
    out[0] = np.asarray(initial, dtype=float)
    for t in range(steps):
        out[t + 1] = pt @ out[t]
    return out


def bounded_reach_probability(P: ChainMatrix, target: np.ndarray, initial: np.ndarray,
                              steps: int) -> float:
    """``P(F<=steps target)``: the probability of entering ``target`` within ``steps`` steps."""
    P = as_csr(P)
    target = np.asarray(target, dtype=bool)
    # make the target absorbing, so that the mass in it at time K is the mass that entered it
    keep = sparse.diags_array((~target).astype(float)) @ P
    stop = sparse.diags_array(target.astype(float), format="csr")
    return float(propagate(keep + stop, initial, steps)[-1][target].sum())


def bounded_total_reward(P: ChainMatrix, rewards: np.ndarray, initial: np.ndarray, steps: int,
                         final_rewards: np.ndarray | None = None) -> float:
    """``E[sum_{t<steps} r(S_t) + f(S_steps)]`` with ``f = final_rewards`` (0 when ``None``)."""
    p = propagate(P, initial, steps)
    total = float((p[:-1] @ np.asarray(rewards, dtype=float)).sum())
    if final_rewards is not None:
        total += float(p[-1] @ np.asarray(final_rewards, dtype=float))
    return total


@dataclass(frozen=True)
class ReachabilityBounds:
    """``min`` and ``max`` over policies of ``P_s(F target)``, per state, shape ``(S,)``."""

    minimum: np.ndarray
    maximum: np.ndarray
    iterations: int


def optimal_reach_probability(transitions: np.ndarray, available: np.ndarray,
                              target: np.ndarray, *, tolerance: float = 1e-12,
                              max_iterations: int = 1_000_000) -> ReachabilityBounds:
    """``Pmin`` and ``Pmax`` of ``F target`` over the policies of an MDP, by value iteration.

    ``transitions`` ``T[a, s, s']``; ``available[s, a]`` the allowed actions. Value iteration
    from the target's indicator converges from below to both optima; for ``Pmin`` the states
    from which some policy avoids the target forever are first fixed at 0 by graph analysis (the
    Prob0E precomputation, Baier & Katoen 2008, sec. 10.6). Stops when an iteration changes no
    value by more than ``tolerance`` (so the answer is a lower bound within about ``tolerance``
    divided by the per-step absorption probability); raises :class:`ChainError` if that takes
    more than ``max_iterations``.
    """
    t = np.asarray(transitions, dtype=float)
    avail = np.asarray(available, dtype=bool)
    target = np.asarray(target, dtype=bool)
    # Prob0E: states from which some policy avoids the target forever (greatest fixed point)
    avoid = ~target
    while True:
        ok = avail & np.all((t.transpose(1, 0, 2) <= 0) | avoid[None, None, :], axis=2)
        new = avoid & ok.any(axis=1)
        if np.array_equal(new, avoid):
            break
        avoid = new
    results = []
    for maximise in (False, True):
        x = target.astype(float)
        iterations = 0
        while True:
            iterations += 1
            if iterations > max_iterations:
                raise ChainError(f"value iteration for reachability did not converge in "
                                 f"{max_iterations} iterations")
            q = np.einsum("ast,t->sa", t, x)
            q = np.where(avail, q, -np.inf if maximise else np.inf)
            new = q.max(axis=1) if maximise else q.min(axis=1)
            new[target] = 1.0
            if not maximise:
                new[avoid] = 0.0
            done = np.max(np.abs(new - x)) <= tolerance
            x = new
            if done:
                break
        results.append((x, iterations))
    return ReachabilityBounds(results[0][0], results[1][0], results[0][1] + results[1][1])
