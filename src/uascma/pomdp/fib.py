"""The Fast Informed Bound (Hauskrecht 2000): an upper bound tighter than QMDP.

``Q(s, a) = R(s, a) + gamma * sum_o max_a' sum_s' T(s, a, s') O(s', a, o) Q(s', a')``: the agent
is told the state only after choosing the next action, so observations are used but the belief
is not, which makes ``max_a Q(., a) . b >= V*(b)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import sparse

from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.qmdp import UpperBoundSolver
from uascma.pomdp.value_bounds import qmdp_vectors, sweep_to_margin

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

    def sweep() -> float:
        nonlocal q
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
        return residual

    sweeps, margin = sweep_to_margin(sweep, gamma, tolerance, max_sweeps, "FIB iteration")
    return np.minimum(q + margin, qmdp), sweeps, margin


@dataclass(frozen=True)
class FIBSolver(UpperBoundSolver):
    """Fast Informed Bound (:func:`fib_vectors`), tighter than QMDP; ``solve`` returns one
    upper-bounding alpha vector per action (see :class:`UpperBoundSolver`)."""

    name: ClassVar[str] = "fib"

    def swept_vectors(self, model: CompiledPOMDP) -> tuple[np.ndarray, int, float]:
        return fib_vectors(model, self.tolerance, self.max_sweeps)
