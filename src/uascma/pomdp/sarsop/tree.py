"""The belief tree SARSOP samples: belief nodes, their action-observation children, and bounds.

Nodes are shared between parents when two paths reach the same belief (a hash of the rounded
belief), so the "tree" is a directed graph; ``0`` is the root ``b0``.
"""

from __future__ import annotations

import numpy as np

#: Beliefs whose entries agree to this many decimals are the same node.
_BELIEF_KEY_DECIMALS = 12


class BeliefNode:
    """One belief with its cached backup results.

    Attributes:
        support: ``(k,)`` state indices where the belief is positive.
        probabilities: ``(k,)`` belief on ``support``.
        lower, upper: bounds of ``V*`` at this belief (reward units).
        expanded: whether a backup has filled the per-action arrays below.
        rewards: ``(A,)`` expected immediate reward ``R(b, a)``.
        obs_probability: ``(A, O)`` ``P(o | b, a)``.
        child_lower, child_upper: ``(A, O)`` ``P(o | b, a) * V(b_ao)`` for the two bounds.
        q_lower, q_upper: ``(A,)`` action-value bounds.
        children: ``(A, O)`` node index of ``b_ao``, ``-1`` until sampled.
        witnesses: ``(A, O)`` id (:attr:`.bounds.AlphaVectorSet.ids`) of the vector the last
            backup found best at ``b_ao``; ``-1`` where ``b_ao`` is impossible or the action
            had no lower-bound backup.
        point: index of this belief in the sawtooth point set, ``-1`` if not stored.
    """

    __slots__ = ("child_lower", "child_upper", "children", "expanded", "lower",
                 "obs_probability", "point", "probabilities", "q_lower", "q_upper", "rewards",
                 "support", "upper", "witnesses")

    def __init__(self, support: np.ndarray, probabilities: np.ndarray, lower: float,
                 upper: float) -> None:
        self.support = support
        self.probabilities = probabilities
        self.lower = lower
        self.upper = upper
        self.expanded = False
        self.point = -1
        # set by the first backup (None until the node is expanded)
        self.rewards: np.ndarray | None = None
        self.obs_probability: np.ndarray | None = None
        self.child_lower: np.ndarray | None = None
        self.child_upper: np.ndarray | None = None
        self.q_lower: np.ndarray | None = None
        self.q_upper: np.ndarray | None = None
        self.children: np.ndarray | None = None
        self.witnesses: np.ndarray | None = None

    def dense(self, n_states: int) -> np.ndarray:
        """The belief as a dense ``(S,)`` vector."""
        b = np.zeros(n_states)
        b[self.support] = self.probabilities
        return b


class BeliefTree:
    """All belief nodes reached so far, with de-duplication of equal beliefs."""

    def __init__(self, n_states: int):
        self.n_states = n_states
        self.nodes: list[BeliefNode] = []
        self._index: dict[bytes, int] = {}
        #: total support size of all node beliefs (the cost of scoring a vector at all nodes)
        self.entries = 0

    def __len__(self) -> int:
        return len(self.nodes)

    @staticmethod
    def _key(support: np.ndarray, probabilities: np.ndarray) -> bytes:
        return support.tobytes() + np.round(probabilities, _BELIEF_KEY_DECIMALS).tobytes()

    def find_or_add(self, belief: np.ndarray, lower: float, upper: float) -> tuple[int, bool]:
        """Index of the node for dense ``belief`` ``(S,)``, and whether it was created."""
        support = np.flatnonzero(belief > 0.0)
        probabilities = belief[support]
        key = self._key(support, probabilities)
        found = self._index.get(key)
        if found is not None:
            return found, False
        self.nodes.append(BeliefNode(support, probabilities, lower, upper))
        self.entries += int(support.shape[0])
        self._index[key] = len(self.nodes) - 1
        return len(self.nodes) - 1, True
