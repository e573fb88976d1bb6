"""The policy classes; see the package docstring for the definitions."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from uascma.model.pomdp import OBSERVATION_NAMES
from uascma.model.states import ACTION_INDEX, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.pomdp.mdpsolvers import MDPPolicy
from uascma.pomdp.policy import AlphaVectorPolicy


class Policy(Protocol):
    """What the simulators call: one action index per run."""

    @property
    def name(self) -> str: ...

    @property
    def uses_belief(self) -> bool:
        """Whether the policy reads the belief (the simulator may skip belief updates
        otherwise)."""
        ...

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)`` for ``N`` runs.

        ``map_states`` (optional) is ``argmax(beliefs, axis=1)`` when the caller already has it.
        """
        ...


@dataclass(frozen=True, eq=False)
class TrueMDPPolicy:
    """The MDP policy on the true state."""

    mdp_policy: MDPPolicy
    name: str = "true-mdp"
    uses_belief: bool = False

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`Policy`."""
        return self.mdp_policy.actions[np.asarray(states)]


@dataclass(frozen=True, eq=False)
class MAPMDPPolicy:
    """The MDP policy on the belief's most probable state (ties: lowest state index)."""

    mdp_policy: MDPPolicy
    name: str = "map-mdp"
    uses_belief: bool = True

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`Policy`."""
        if map_states is None:
            map_states = np.argmax(beliefs, axis=1)
        return self.mdp_policy.actions[map_states]


@dataclass(frozen=True, eq=False)
class NoOpPolicy:
    """NoOp at every step, whatever happens (the paper's Baseline NoOp)."""

    name: str = "noop"
    uses_belief: bool = False

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`Policy`."""
        return np.full(len(states), ACTION_INDEX["NoOp"], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class AlphaVectorBeliefPolicy:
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

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`Policy`."""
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
            return np.where(np.isneginf(scores).all(axis=1), ACTION_INDEX["NoOp"], chosen)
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
class ObsMDPPolicy:
    """The MDP policy on the state rebuilt from the last observation (paper's Obs MDP).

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
                observations: np.ndarray | None, map_states: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)``; see :class:`Policy`."""
        if observations is None:
            return np.full(len(states), self.mdp_policy.actions[self._first])
        return self.mdp_policy.actions[self.reconstructed_states(observations)]
