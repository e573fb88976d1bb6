"""QMDP: the upper bound of a POMDP's value from its fully observable MDP.

``Q_MDP(s, a)`` is the optimal action value of the underlying MDP; ``max_a Q_MDP(., a) . b``
bounds ``V*(b)`` from above because acting with full state knowledge can only do better. The
vectors are :func:`uascma.pomdp.value_bounds.qmdp_vectors`.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.value_bounds import blind_vectors, qmdp_vectors


@dataclass(frozen=True)
class UpperBoundSolver(abc.ABC):
    """An upper-bound solver (QMDP, FIB): one alpha vector per action, made a valid upper bound
    of ``Q*`` by the margin its sweeps leave; a subclass names itself and its sweeps.

    Attributes:
        tolerance: margin added to make the vectors a valid upper bound (reward units).
        max_sweeps: cap on sweeps (``None``: until ``tolerance``); the result stays a valid
            upper bound when capped, only looser.
    """

    #: the solver's name in its :class:`SolveInfo`
    name: ClassVar[str]

    tolerance: float = 1e-6
    max_sweeps: int | None = None

    @abc.abstractmethod
    def swept_vectors(self, model: CompiledPOMDP) -> tuple[np.ndarray, int, float]:
        """The ``(A, S)`` upper-bounding vectors, the sweeps done and the margin added."""
        raise NotImplementedError

    def vectors(self, model: CompiledPOMDP) -> np.ndarray:
        """The ``(A, S)`` upper-bounding vectors for a compiled model."""
        return self.swept_vectors(model)[0]

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The policy (its value is an upper bound of ``V*``)."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and info; ``info.lower`` is the blind-policy lower bound at ``b0``."""
        return bound_solve_info(pomdp, self.name, self.swept_vectors)


@dataclass(frozen=True)
class QMDPSolver(UpperBoundSolver):
    """QMDP upper bound (:func:`uascma.pomdp.value_bounds.qmdp_vectors`); ``max_sweeps`` caps
    the value-iteration sweeps (see :class:`UpperBoundSolver`)."""

    name: ClassVar[str] = "qmdp"

    def swept_vectors(self, model: CompiledPOMDP) -> tuple[np.ndarray, int, float]:
        return qmdp_vectors(model, self.tolerance, self.max_sweeps)


def bound_solve_info(pomdp: TabularPOMDP, name: str,
                     vectors: Callable[[CompiledPOMDP], tuple[np.ndarray, int, float]]
                     ) -> tuple[AlphaVectorPolicy, SolveInfo]:
    """Policy and info of an upper-bound solver (QMDP, FIB) given its vector function.

    ``vectors(model)`` returns the ``(A, S)`` vectors, the sweeps and the margin added;
    ``info.lower`` is the blind-policy lower bound at ``b0``.
    """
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
