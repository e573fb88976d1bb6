"""The blind-policy lower bound: the value of repeating one action forever, whatever is observed.

Each action's vector ``alpha_a = (I - gamma T[a])^-1 R[:, a]`` is the exact value of a real
policy, so ``max_a alpha_a . b <= V*(b)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import linalg as sparse_linalg

from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.qmdp import qmdp_vectors
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP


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


@dataclass(frozen=True)
class BlindLowerBound:
    """Blind-policy lower bound; ``solve`` returns one alpha vector per action."""

    def vectors(self, model: CompiledPOMDP) -> np.ndarray:
        """The ``(A, S)`` lower-bounding vectors for a compiled model."""
        return blind_vectors(model)[0]

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The best-blind-action policy; its value at any belief is at least ``value(b)``."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and info; ``info.upper`` is the QMDP upper bound at ``b0``."""

        start = time.perf_counter()
        model = compile_pomdp(pomdp)
        vectors, margin = blind_vectors(model)
        upper = float(np.max(qmdp_vectors(model)[0] @ model.initial_belief))
        policy = AlphaVectorPolicy(vectors, np.arange(model.n_actions), pomdp.actions,
                                   pomdp.states)
        info = SolveInfo(lower=float(np.max(vectors @ model.initial_belief)), upper=upper,
                         time_s=time.perf_counter() - start, alpha_vectors=model.n_actions,
                         beliefs=0, iterations=1, backups=model.n_actions,
                         stopped_by="converged",
                         extra={"solver": "blind", "margin": margin, "upper_from": "qmdp"})
        return policy, info
