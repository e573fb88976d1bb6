"""Belief arithmetic shared by the POMDP solvers: the Bayes update for all action-observation pairs.

A belief is a probability vector over states, shape ``(S,)``. The solvers work mostly with the
*joint* vector ``P(s', o | b, a) = O[a][s', o] * sum_s b(s) T[a][s, s']``, whose column sums are
``P(o | b, a)`` and whose normalised columns are the next beliefs ``b_ao``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from uascma.pomdp.tabular import SolverError, TabularPOMDP, check_solvable


@dataclass(frozen=True, eq=False)
class CompiledPOMDP:
    """Arrays of a :class:`TabularPOMDP` laid out for the solvers' inner loops.

    Attributes:
        transitions: ``T[a]`` CSR ``(S, S)`` per action.
        stacked_transposed: CSR ``(A*S, S)``, rows ``a*S + s'`` hold ``T[a][:, s']``; one
            product with a belief gives every action's predicted state distribution.
        observations: dense ``(A, S, O)``, ``P(o | s', a)``.
        rewards: ``(S, A)``.
        initial_belief: ``(S,)``.
        discount: in ``[0, 1)``.
    """

    transitions: tuple[sparse.csr_array, ...]
    stacked_transposed: sparse.csr_array
    observations: np.ndarray
    rewards: np.ndarray
    initial_belief: np.ndarray
    discount: float

    @property
    def n_states(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.rewards.shape[1])

    @property
    def n_observations(self) -> int:
        return int(self.observations.shape[2])

    def predict_all(self, belief: np.ndarray) -> np.ndarray:
        """Predicted next-state distributions ``(A, S)`` from a dense belief ``(S,)``."""
        result: np.ndarray = (self.stacked_transposed @ belief).reshape(self.n_actions,
                                                                        self.n_states)
        return result

    def joint_all(self, belief: np.ndarray) -> np.ndarray:
        """``P(s', o | b, a)`` as ``(S, A*O)``; column ``a*O + o`` is unnormalised ``b_ao``."""
        predicted = self.predict_all(belief)
        joint = predicted[:, :, None] * self.observations  # (A, S, O)
        result: np.ndarray = joint.transpose(1, 0, 2).reshape(self.n_states, -1)
        return result


def compile_pomdp(pomdp: TabularPOMDP) -> CompiledPOMDP:
    """Lay out ``pomdp``'s arrays for the solvers (done once per solve)."""
    transitions = tuple(sparse.csr_array(t, dtype=float) for t in pomdp.transitions)
    stacked = sparse.csr_array(sparse.vstack([t.T for t in transitions], format="csr"))
    observations = np.stack([np.asarray(o.toarray() if sparse.issparse(o) else o, dtype=float)
                             for o in pomdp.observations])
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    check_solvable(pomdp.rewards, transitions, float(pomdp.discount), "POMDP")
    if not np.isfinite(observations).all():
        raise SolverError("POMDP: the observation probabilities hold NaN or infinity")
    return CompiledPOMDP(transitions=transitions, stacked_transposed=stacked,
                         observations=observations,
                         rewards=np.asarray(pomdp.rewards, dtype=float),
                         initial_belief=b0 / b0.sum(), discount=float(pomdp.discount))


def update_belief(pomdp: TabularPOMDP | CompiledPOMDP, belief: np.ndarray, action: int,
                  observation: int) -> np.ndarray:
    """Bayes update of ``belief`` ``(S,)`` after ``action`` and ``observation`` (indices).

    Raises ``ValueError`` if the observation has probability zero under the belief.
    """
    if isinstance(pomdp, CompiledPOMDP):
        t, o = pomdp.transitions[action], pomdp.observations[action][:, observation]
    else:
        t = pomdp.transitions[action]
        o = np.asarray(pomdp.observations[action][:, [observation]].toarray()).ravel()
    joint = (t.T @ np.asarray(belief, dtype=float)) * o
    total = joint.sum()
    if total <= 0.0:
        raise ValueError(f"observation {observation} is impossible after action {action}")
    result: np.ndarray = joint / total
    return result
