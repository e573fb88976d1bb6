"""The two bounds of a POMDP's value that the point-based solvers start from, as alpha vectors
of a compiled model (:class:`uascma.pomdp.beliefs.CompiledPOMDP`):

- :func:`qmdp_vectors`, the upper bound: the action values of the fully observable MDP (acting
  with full state knowledge can only do better), :class:`uascma.pomdp.qmdp.QMDPSolver`'s;
- :func:`blind_vectors`, the lower bound: the value of repeating one action forever whatever is
  observed (each vector is the exact value of a real policy),
  :class:`uascma.pomdp.blind.BlindLowerBound`'s.

Each solver reports the other bound beside its own, so both live here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import sparse
from scipy.sparse import linalg as sparse_linalg

from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.tabular import check_residual

#: Models with at most this many ``A * S * S`` entries use a dense array in the sweeps.
_DENSE_ENTRIES = 2_000_000
#: ... and at most this many states (larger models are sparse enough for sparse products).
_DENSE_STATES = 128


def sweep_to_margin(sweep: Callable[[], float], gamma: float, tolerance: float,
                    max_sweeps: int | None, algorithm: str) -> tuple[int, float]:
    """Call ``sweep`` (one sweep of a ``gamma``-contraction, returning the sup-norm change it
    made) until the margin ``gamma * r / (1 - gamma)`` of its last change ``r`` is at most
    ``tolerance`` or ``max_sweeps`` are done; the sweeps done and that margin. A non-finite
    change stops the solve (:func:`uascma.pomdp.tabular.check_residual`)."""
    sweeps = 0
    while True:
        residual = sweep()
        sweeps += 1
        check_residual(residual, algorithm, sweeps)
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance or (max_sweeps is not None and sweeps >= max_sweeps):
            return sweeps, margin


def qmdp_vectors(model: CompiledPOMDP, tolerance: float = 1e-6,
                 max_sweeps: int | None = None) -> tuple[np.ndarray, int, float]:
    """Upper-bounding QMDP alpha vectors ``(A, S)``, the sweeps done and the margin added.

    Value iteration stops when the margin ``gamma * r / (1 - gamma)``, with ``r`` the last
    sup-norm change of ``V``, is below ``tolerance``; the margin is then added to every entry,
    which makes the vectors an upper bound of ``Q*`` whatever the state of convergence
    (``||V* - V_k|| <= r / (1 - gamma)``, so ``Q* <= Q_{k+1} + gamma r / (1 - gamma)``).
    """
    gamma = model.discount
    rewards = model.rewards
    n_s, n_a = rewards.shape
    value = rewards.max(axis=1).copy()
    q = np.empty((n_a, n_s))
    dense = n_s <= _DENSE_STATES and n_a * n_s * n_s <= _DENSE_ENTRIES
    if dense:
        t_dense = np.stack([t.toarray() for t in model.transitions])  # (A, S, S)

    def sweep() -> float:
        nonlocal q, value
        if dense:
            q = rewards.T + gamma * (t_dense @ value)
        else:
            for a, t in enumerate(model.transitions):
                q[a] = rewards[:, a] + gamma * (t @ value)
        new_value = q.max(axis=0)
        residual = float(np.max(np.abs(new_value - value)))
        value = new_value
        return residual

    sweeps, margin = sweep_to_margin(sweep, gamma, tolerance, max_sweeps,
                                     "QMDP value iteration")
    return q + margin, sweeps, margin


def blind_vectors(model: CompiledPOMDP) -> tuple[np.ndarray, float]:
    """Lower-bounding blind vectors ``(A, S)`` and the largest margin subtracted.

    Each vector is a sparse linear solve; its residual ``r = ||R_a + gamma T_a alpha - alpha||``
    is turned into the margin ``r / (1 - gamma)`` subtracted from it, so round-off cannot lift
    the vector above the true blind value.
    """
    gamma = model.discount
    n_s = model.n_states
    eye = sparse.identity(n_s, format="csc")
    vectors = np.empty((model.n_actions, n_s))
    worst = 0.0
    for a, t in enumerate(model.transitions):
        rhs = model.rewards[:, a]
        alpha = np.atleast_1d(sparse_linalg.spsolve(sparse.csc_matrix(eye - gamma * t), rhs))
        residual = float(np.max(np.abs(rhs + gamma * (t @ alpha) - alpha)))
        margin = residual / (1.0 - gamma)
        vectors[a] = alpha - margin
        worst = max(worst, margin)
    return vectors, worst


__all__ = ["blind_vectors", "qmdp_vectors"]
