"""QMDP: the upper bound of a POMDP's value from its fully observable MDP.

``Q_MDP(s, a)`` is the optimal action value of the underlying MDP; ``max_a Q_MDP(., a) . b``
bounds ``V*(b)`` from above because acting with full state knowledge can only do better.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP, check_residual

#: Models with at most this many ``A * S * S`` entries use a dense array in the sweeps.
_DENSE_ENTRIES = 2_000_000
#: ... and at most this many states (larger models are sparse enough for sparse products).
_DENSE_STATES = 128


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
    sweeps, margin = 0, np.inf
    dense = n_s <= _DENSE_STATES and n_a * n_s * n_s <= _DENSE_ENTRIES
    if dense:
        t_dense = np.stack([t.toarray() for t in model.transitions])  # (A, S, S)
    while True:
        if dense:
            q = rewards.T + gamma * (t_dense @ value)
        else:
            for a, t in enumerate(model.transitions):
                q[a] = rewards[:, a] + gamma * (t @ value)
        new_value = q.max(axis=0)
        residual = float(np.max(np.abs(new_value - value)))
        value = new_value
        sweeps += 1
        check_residual(residual, "QMDP value iteration", sweeps)
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance or (max_sweeps is not None and sweeps >= max_sweeps):
            break
    return q + margin, sweeps, margin


@dataclass(frozen=True)
class QMDPSolver:
    """QMDP upper bound; ``solve`` returns one alpha vector per action.

    Attributes:
        tolerance: margin added to make the vectors a valid upper bound (reward units).
        max_sweeps: cap on value-iteration sweeps (``None``: until ``tolerance``); the result
            stays a valid upper bound when capped, only looser.
    """

    tolerance: float = 1e-6
    max_sweeps: int | None = None

    def vectors(self, model: CompiledPOMDP) -> np.ndarray:
        """The ``(A, S)`` upper-bounding vectors for a compiled model."""
        return qmdp_vectors(model, self.tolerance, self.max_sweeps)[0]

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The QMDP policy (its value is an upper bound of ``V*``)."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and info; ``info.lower`` is the blind-policy lower bound at ``b0``."""
        return bound_solve_info(pomdp, "qmdp", lambda model: qmdp_vectors(
            model, self.tolerance, self.max_sweeps))


def bound_solve_info(pomdp: TabularPOMDP, name: str,
                     vectors: Callable[[CompiledPOMDP], tuple[np.ndarray, int, float]]
                     ) -> tuple[AlphaVectorPolicy, SolveInfo]:
    """Policy and info of an upper-bound solver (QMDP, FIB) given its vector function.

    ``vectors(model)`` returns the ``(A, S)`` vectors, the sweeps and the margin added;
    ``info.lower`` is the blind-policy lower bound at ``b0``.
    """
    from uascma.pomdp.blind import blind_vectors

    start = time.perf_counter()
    model = compile_pomdp(pomdp)
    q, sweeps, margin = vectors(model)
    lower = float(np.max(blind_vectors(model)[0] @ model.initial_belief))
    policy = AlphaVectorPolicy(q, np.arange(model.n_actions), pomdp.actions, pomdp.states)
    info = SolveInfo(lower=lower, upper=float(np.max(q @ model.initial_belief)),
                     time_s=time.perf_counter() - start, alpha_vectors=model.n_actions,
                     beliefs=0, iterations=sweeps, backups=sweeps * q.size,
                     stopped_by="converged",
                     extra={"solver": name, "margin": margin, "lower_from": "blind policy"})
    return policy, info
