"""The policy classes; see the package docstring for the definitions.

Every policy is a :class:`uascma.protocols.BatchPolicy` (``actions`` for a batch of runs, what
the simulators call) and so a :class:`uascma.protocols.Policy` (``action`` for one decision);
those whose every action is a table lookup are also :class:`uascma.protocols.TabularPolicy`
(``policy_table``), which the transition-matrix simulator's compiled run loop evaluates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uascma.model.pomdp import OBSERVATION_NAMES
from uascma.model.states import ACTION_INDEX, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.pomdp.mdpsolvers import MDPPolicy
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.protocols import BatchPolicy, PolicyTable

#: what the simulators call: one action index per run (the one source is
#: :class:`uascma.protocols.BatchPolicy`)
Policy = BatchPolicy

_NOOP = ACTION_INDEX["NoOp"]


class _Stateless:
    """What a policy that draws nothing and keeps nothing between decisions has in common."""

    uses_random_stream = False
    uses_run_ids = False

    def reset(self) -> None:
        """Nothing to forget (see :meth:`uascma.protocols.BatchPolicy.reset`)."""


@dataclass(frozen=True, eq=False)
class TrueMDPPolicy(_Stateless):
    """The MDP policy on the true state (``action(state)``: a state index)."""

    mdp_policy: MDPPolicy
    name: str = "true-mdp"
    uses_belief: bool = False

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`."""
        return self.mdp_policy.actions[np.asarray(states)]

    def action(self, belief_or_state) -> int:
        """The action at the true state index ``belief_or_state``."""
        return self.mdp_policy.action(int(belief_or_state))

    def policy_table(self) -> PolicyTable:
        """``actions[s]`` at the true state."""
        return PolicyTable("state", np.asarray(self.mdp_policy.actions, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class MAPMDPPolicy(_Stateless):
    """The MDP policy on the belief's most probable state (ties: lowest state index;
    ``action(belief)``: a belief ``(S,)``)."""

    mdp_policy: MDPPolicy
    name: str = "map-mdp"
    uses_belief: bool = True

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`."""
        if map_states is None:
            map_states = np.argmax(beliefs, axis=1)
        return self.mdp_policy.actions[map_states]

    def action(self, belief_or_state) -> int:
        """The action at the most probable state of the belief ``belief_or_state``."""
        return self.mdp_policy.action(int(np.argmax(belief_or_state)))

    def policy_table(self) -> PolicyTable:
        """``actions[argmax b]``."""
        return PolicyTable("map_state", np.asarray(self.mdp_policy.actions, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class NoOpPolicy(_Stateless):
    """NoOp at every step, whatever happens (the paper's Baseline NoOp; ``action`` reads
    nothing)."""

    name: str = "noop"
    uses_belief: bool = False

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`."""
        return np.full(len(states), _NOOP, dtype=np.int64)

    def action(self, belief_or_state=None) -> int:
        """NoOp."""
        return _NOOP

    def policy_table(self) -> PolicyTable:
        """NoOp in every state."""
        return PolicyTable("state", np.full(len(STATE_NAMES), _NOOP, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class AlphaVectorBeliefPolicy(_Stateless):
    """An alpha-vector policy (SARSOP's lower bound, QMDP) evaluated on the belief.

    The best vector is chosen among those whose action is available in every state the belief
    supports. An exactly optimal policy never needs this (an unavailable action is strictly
    dominated, docs/model.md), but a lower-bound policy from an anytime solver can hold a vector
    for an action that is unavailable at beliefs the solver has not explored (a LandASAP vector
    learned in nominal flight, evaluated during an ELASAP landing); the executive would fly NoOp
    for it, and the mask makes the choice explicit.

    Attributes:
        alpha: the alpha vectors and their actions.
        available: ``(S, A)`` action mask of the model; ``None`` allows every action.
    """

    alpha: AlphaVectorPolicy
    available: np.ndarray | None = None
    name: str = "pomdp"
    uses_belief: bool = True

    def action(self, belief_or_state) -> int:
        """The action at the belief ``belief_or_state`` ``(S,)`` (with the mask)."""
        belief = np.asarray(belief_or_state, dtype=float)[None, :]
        return int(self.actions(np.zeros(1, dtype=np.int64), belief, None)[0])

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`."""
        beliefs = np.asarray(beliefs)
        # beliefs are concentrated: restrict the products to the states the batch supports
        support = np.flatnonzero(beliefs.any(axis=0))
        scores = beliefs[:, support] @ self.alpha.alphas[:, support].T
        if self.available is not None:
            unavailable = (~self.available[support]).astype(float)
            blocked = (beliefs[:, support] > 0).astype(float) @ unavailable > 0  # (N, A)
            scores = np.where(blocked[:, self.alpha.alpha_actions], -np.inf, scores)
            chosen = self.alpha.alpha_actions[np.argmax(scores, axis=1)]
            # every vector blocked (a budgeted solve without a vector for any action available
            # here): fly NoOp, available in every flight status, as the executive would
            return np.where(np.isneginf(scores).all(axis=1), _NOOP, chosen)
        return self.alpha.alpha_actions[np.argmax(scores, axis=1)]


def observation_to_state_table(battery: str) -> np.ndarray:
    """State index the Obs MDP reconstructs from each of the 18 observations (paper, Obs MDP)."""
    motor = {"MM1": ("NF", "MM1"), "MM0": ("SF", "MM0"), "JF": ("JF", "MM0")}
    table = np.empty(len(OBSERVATION_NAMES), dtype=np.int64)
    for o, name in enumerate(OBSERVATION_NAMES):
        fs, m, rm = name.split("|")
        mh, mm = motor[m]
        table[o] = STATE_INDEX[f"{fs}|{mh}|{mm}|{battery}|{rm}"]
    return table


@dataclass(frozen=True, eq=False)
class ObsMDPPolicy(_Stateless):
    """The MDP policy on the state rebuilt from the last observation (paper's Obs MDP;
    ``action(observation)``: the last observation index, ``None`` at the first decision).

    Attributes:
        mdp_policy: the solved MDP.
        initial_belief: the run's initial belief; its most probable battery health is used, and
            its most probable state at the first decision.
    """

    mdp_policy: MDPPolicy
    initial_belief: np.ndarray
    name: str = "obs-mdp"
    uses_belief: bool = False
    #: set by __post_init__: the state of each observation, and the first decision's state
    _table: np.ndarray = field(init=False, repr=False)
    _first: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        bh_mass = {bh: 0.0 for bh in FEATURES["BH"]}
        for s, p in enumerate(self.initial_belief[: len(STATE_NAMES) - 4]):
            bh_mass[STATE_NAMES[s].split("|")[3]] += p
        battery = max(FEATURES["BH"], key=lambda bh: bh_mass[bh])
        object.__setattr__(self, "_table", observation_to_state_table(battery))
        object.__setattr__(self, "_first", int(np.argmax(self.initial_belief)))

    def reconstructed_states(self, observations: np.ndarray) -> np.ndarray:
        """The state indices the policy acts on for these observation indices."""
        result: np.ndarray = self._table[np.asarray(observations)]
        return result

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`."""
        if observations is None:
            return np.full(len(states), self.mdp_policy.actions[self._first])
        return self.mdp_policy.actions[self.reconstructed_states(observations)]

    def action(self, belief_or_state) -> int:
        """The action after the observation index ``belief_or_state`` (``None``: the first
        decision's, at the initial belief's most probable state)."""
        if belief_or_state is None:
            return self.mdp_policy.action(self._first)
        return self.mdp_policy.action(int(self._table[int(belief_or_state)]))

    def policy_table(self) -> PolicyTable:
        """``actions[observation_states[o]]``, and the first decision's action."""
        actions = np.asarray(self.mdp_policy.actions, dtype=np.int64)
        return PolicyTable("observation", actions,
                           np.asarray(self._table, dtype=np.int64), int(actions[self._first]))
