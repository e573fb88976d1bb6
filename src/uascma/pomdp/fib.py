"""The Fast Informed Bound (Hauskrecht 2000): an upper bound tighter than QMDP.

``Q(s, a) = R(s, a) + gamma * sum_o max_a' sum_s' T(s, a, s') O(s', a, o) Q(s', a')``: the agent
is told the state only after choosing the next action, so observations are used but the belief
is not, which makes ``max_a Q(., a) . b >= V*(b)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.qmdp import bound_solve_info
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP, check_residual
from uascma.pomdp.value_bounds import qmdp_vectors

#: Models with at most this many ``A * O * S * S`` entries use dense arrays in the sweeps.
_DENSE_ENTRIES = 2_000_000
#: ... and at most this many states (larger models are sparse enough for sparse products).
_DENSE_STATES = 128


def fib_vectors(model: CompiledPOMDP, tolerance: float = 1e-6,
                max_sweeps: int | None = None) -> tuple[np.ndarray, int, float]:
    """Upper-bounding FIB alpha vectors ``(A, S)``, the sweeps done and the margin added.

    Starts from the QMDP vectors (an upper bound of the FIB fixed point, so the iterates only
    decrease) and stops when ``gamma * r / (1 - gamma) <= tolerance`` with ``r`` the last
    sup-norm change of ``Q``; that margin is added (the FIB operator is a ``gamma``-contraction,
    so ``Q_FIB <= Q_{k+1} + gamma r / (1 - gamma)``), and the entrywise minimum with QMDP is
    kept, so the result is a valid upper bound of ``Q*`` however few sweeps were done.
    """
    gamma = model.discount
    n_a, n_o = model.n_actions, model.n_observations
    qmdp, _, _ = qmdp_vectors(model, tolerance)
    dense = model.n_states <= _DENSE_STATES and n_a * n_o * model.n_states ** 2 <= _DENSE_ENTRIES
    if dense:
        # M[a, o, s, s'] = T[a][s, s'] O[a][s', o]: one batched product per sweep
        t = np.stack([tr.toarray() for tr in model.transitions])
        blocks_dense = t[:, None, :, :] * model.observations.transpose(0, 2, 1)[:, :, None, :]
    else:
        # one sparse matrix T[a] diag(O[a][:, o]) per (a, o), skipping observations never seen
        blocks: list[list[sparse.csr_array]] = []
        for a in range(n_a):
            row = []
            for o in range(n_o):
                column = model.observations[a][:, o]
                if np.any(column > 0):
                    row.append(sparse.csr_array(model.transitions[a]
                                                @ sparse.diags_array(column)))
            blocks.append(row)
    q = qmdp.copy()
    sweeps, margin = 0, np.inf
    while True:
        q_states = q.T  # (S, A)
        if dense:
            future = (blocks_dense @ q_states).max(axis=3).sum(axis=1)  # (A, S)
            new_q = model.rewards.T + gamma * future
        else:
            new_q = np.empty_like(q)
            for a in range(n_a):
                total = np.zeros(model.n_states)
                for block in blocks[a]:
                    total += (block @ q_states).max(axis=1)
                new_q[a] = model.rewards[:, a] + gamma * total
        residual = float(np.max(np.abs(new_q - q)))
        q = new_q
        sweeps += 1
        check_residual(residual, "FIB iteration", sweeps)
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance or (max_sweeps is not None and sweeps >= max_sweeps):
            break
    return np.minimum(q + margin, qmdp), sweeps, margin


@dataclass(frozen=True)
class FIBSolver:
    """Fast Informed Bound; ``solve`` returns one upper-bounding alpha vector per action.

    Attributes:
        tolerance: margin added to make the vectors a valid upper bound (reward units).
        max_sweeps: cap on sweeps (``None``: until ``tolerance``); capped results stay valid.
    """

    tolerance: float = 1e-6
    max_sweeps: int | None = None

    def vectors(self, model: CompiledPOMDP) -> np.ndarray:
        """The ``(A, S)`` upper-bounding vectors for a compiled model."""
        return fib_vectors(model, self.tolerance, self.max_sweeps)[0]

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The FIB policy (its value is an upper bound of ``V*``)."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and info; ``info.lower`` is the blind-policy lower bound at ``b0``."""
        return bound_solve_info(pomdp, "fib", lambda model: fib_vectors(
            model, self.tolerance, self.max_sweeps))
