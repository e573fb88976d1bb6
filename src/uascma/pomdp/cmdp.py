"""Constrained MDPs by the occupation-measure linear program (Altman 1999, *Constrained Markov
Decision Processes*, ch. 8, the "transient" total-cost model).

For an MDP ``T[a, s, s']`` whose trajectories leave a set of *transient* states with probability 1
(the rest are absorbing as far as the objective is concerned), the occupation measure
``x[s, a] = E[number of times a is taken in s]`` of any policy started from ``initial`` satisfies
the flow equations

    sum_a x[s', a] - sum_{s, a} T[a, s, s'] x[s, a] = initial[s']     for every transient s',

with ``x >= 0``; conversely every such ``x`` is the occupation measure of the stationary policy
``pi(a | s) = x[s, a] / sum_b x[s, b]`` (Altman, thm. 8.1). Expected total rewards and costs are
linear in ``x``, so

    maximise  sum r[s, a] x[s, a]   subject to  flow,  sum c_k[s, a] x[s, a] <= d_k,  x >= 0

is a linear program (solved here with HiGHS). An optimal basic solution randomises in at most
``k`` states, one per active constraint (Altman, thm. 3.8): the optimal constrained policy is in
general randomised, and a deterministic one can be strictly worse.

Knows nothing of what the states mean; the CMA mapping lives in
:mod:`uascma.policies.constrained`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse  # scipy.optimize (HiGHS) is imported where a linear program runs

from uascma.errors import UascmaError

#: Occupations below this fraction of the total are rounding and are dropped from the policy.
OCCUPATION_ZERO = 1e-12


class CMDPInfeasibleError(UascmaError):
    """No policy meets the constraints; ``minimum[k]`` is the least achievable cost ``k``."""

    def __init__(self, message: str, minimum: np.ndarray):
        self.minimum = minimum
        super().__init__(message)


@dataclass(frozen=True)
class ConstrainedSolution:
    """The optimal occupation measure and the stationary policy it defines.

    Attributes:
        occupation: ``x[s, a]``, shape ``(S, A)``, zero outside the transient states.
        policy: ``pi(a | s)``, shape ``(S, A)``; rows of states the policy never visits are 0.
        visited: ``(S,)`` bool, the states with positive occupation.
        objective: the optimal expected total reward.
        costs: ``(K,)`` expected total cost of each constraint under the policy (from ``x``).
        randomised_states: indices of the states where the policy mixes actions.
    """

    occupation: np.ndarray
    policy: np.ndarray
    visited: np.ndarray
    objective: float
    costs: np.ndarray
    randomised_states: tuple[int, ...]


@dataclass(frozen=True)
class OccupationMeasureLP:
    """The constrained-MDP linear program, solved with HiGHS.

    Attributes:
        feasibility_tolerance: HiGHS's primal and dual feasibility tolerance; tighter than its
            default (1e-7) so that a bound on a small probability is met to about 1e-10.
        tie_tolerance: relative loss of the main objective allowed to the secondary one.
    """

    feasibility_tolerance: float = 1e-10
    tie_tolerance: float = 0.0

    def solve(self, transitions: np.ndarray, available: np.ndarray, initial: np.ndarray,
              transient: np.ndarray, reward: np.ndarray, costs: np.ndarray,
              bounds: np.ndarray, secondary: np.ndarray | None = None) -> ConstrainedSolution:
        """Maximise the expected total ``reward`` s.t. expected total ``costs[k] <= bounds[k]``.

        Args:
            transitions: ``T[a, s, s']``, shape ``(A, S, S)``.
            available: ``(S, A)`` bool, the actions a policy may take.
            initial: ``(S,)`` initial distribution (its mass on non-transient states is ignored).
            transient: ``(S,)`` bool, the states where decisions are made and rewards and costs
                accrue; trajectories must leave them with probability 1 under every policy.
            reward: ``r[s, a]``, shape ``(S, A)``.
            costs: ``c[k, s, a]``, shape ``(K, S, A)``.
            bounds: ``(K,)``.
            secondary: optional ``(S, A)`` reward maximised among the optimal solutions
                (lexicographically: a second LP keeps the first objective within
                ``tie_tolerance`` of its optimum).

        Raises:
            CMDPInfeasibleError: no policy meets the bounds (with the minimum of each cost).
            UascmaError: HiGHS failed otherwise (unbounded: some policy stays transient forever).
        """
        t = np.asarray(transitions, dtype=float)
        n_a, n_s, _ = t.shape
        costs = np.atleast_3d(np.asarray(costs, dtype=float)).reshape(-1, n_s, n_a)
        bounds = np.atleast_1d(np.asarray(bounds, dtype=float))
        q = np.flatnonzero(np.asarray(transient, dtype=bool))
        pairs = [(s, a) for s in q for a in range(n_a) if available[s, a]]
        s_idx = np.array([p[0] for p in pairs])
        a_idx = np.array([p[1] for p in pairs])
        a_eq = self._flow_matrix(t, q, s_idx, a_idx)
        b_eq = np.asarray(initial, dtype=float)[q]
        c_obj = -np.asarray(reward, dtype=float)[s_idx, a_idx]
        a_ub = costs[:, s_idx, a_idx]
        result = self._linprog(c_obj, a_ub, bounds, a_eq, b_eq)
        if result.status == 2:
            minimum = np.array([
                self._linprog(a_ub[k], None, None, a_eq, b_eq).fun for k in range(len(bounds))])
            raise CMDPInfeasibleError(
                "no policy meets the constraint(s): the least achievable "
                + ", ".join(f"cost {k} is {m:.6g} > {b:.6g}"
                            for k, (m, b) in enumerate(zip(minimum, bounds, strict=True))
                            if m > b), minimum)
        if result.status != 0:
            raise UascmaError(f"the constrained-MDP linear program failed: {result.message}")
        if secondary is not None:
            best = -result.fun
            floor = best - self.tie_tolerance * max(1.0, abs(best))
            second = self._linprog(-np.asarray(secondary, dtype=float)[s_idx, a_idx],
                                   np.vstack([a_ub, c_obj[None, :]]),
                                   np.append(bounds, -floor), a_eq, b_eq)
            if second.status == 0:
                result = second
        x = np.zeros((n_s, n_a))
        x[s_idx, a_idx] = np.maximum(result.x, 0.0)
        total = x.sum()
        x[x < OCCUPATION_ZERO * max(total, 1.0)] = 0.0
        per_state = x.sum(axis=1)
        visited = per_state > 0
        policy = np.zeros_like(x)
        policy[visited] = x[visited] / per_state[visited, None]
        randomised = tuple(int(s) for s in np.flatnonzero((policy > 0).sum(axis=1) > 1))
        return ConstrainedSolution(x, policy, visited, float(np.sum(x * reward)),
                                   np.einsum("ksa,sa->k", costs, x), randomised)

    def _linprog(self, c: np.ndarray, a_ub: np.ndarray | None, b_ub: np.ndarray | None,
                 a_eq: sparse.csr_array, b_eq: np.ndarray) -> Any:
        """scipy's HiGHS linear program; its ``OptimizeResult`` (``status``, ``fun``, ``x``)."""
        from scipy.optimize import linprog

        tol = self.feasibility_tolerance
        return linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                       bounds=(0, None), method="highs",
                       options={"primal_feasibility_tolerance": tol,
                                "dual_feasibility_tolerance": tol})

    @staticmethod
    def _flow_matrix(t: np.ndarray, q: np.ndarray, s_idx: np.ndarray, a_idx: np.ndarray
                     ) -> sparse.csr_array:
        """Row ``s'`` (a transient state), column ``(s, a)``: ``1[s = s'] - T[a, s, s']``."""
        position = np.full(t.shape[1], -1)
        position[q] = np.arange(len(q))
        inflow = t[a_idx, s_idx][:, q]                       # (pairs, |q|)
        rows, cols = np.nonzero(inflow.T)
        out = sparse.coo_array((-inflow.T[rows, cols], (rows, cols)),
                               shape=(len(q), len(s_idx))).tocsr()
        own = sparse.coo_array((np.ones(len(s_idx)), (position[s_idx], np.arange(len(s_idx)))),
                               shape=(len(q), len(s_idx))).tocsr()
        return (out + own).tocsr()

