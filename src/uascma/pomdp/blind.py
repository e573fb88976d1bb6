"""The blind-policy lower bound: the value of repeating one action forever, whatever is observed.

Each action's vector ``alpha_a = (I - gamma T[a])^-1 R[:, a]`` is the exact value of a real
policy, so ``max_a alpha_a . b <= V*(b)``. The vectors are
:func:`uascma.pomdp.value_bounds.blind_vectors`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.value_bounds import blind_vectors, qmdp_vectors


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
