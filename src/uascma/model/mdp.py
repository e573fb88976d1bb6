"""The CMA MDP built from the dynamic decision network, factor by factor.

For a transient state ``s = (FS, MH, MM, BH, RM)`` and an action ``a``:

- ``Terminate`` ends the flight under the parachute: ``T`` with probability 1.
- Any other action (available in ``FS``) flies one decision epoch (1 s) on the plan
  ``FS' = NEXT_FLIGHT_STATUS[a][FS]`` and then

  - fails with ``p_FL = 1 - (1 - control_failure[FS, MH]) (1 - energy_failure[FS, RM])``;
  - otherwise completes that plan with ``p_C = completion[FS']``;
  - otherwise continues in ``(FS', MH', MM', BH, RM')`` with probability
    ``motor_health[MH -> MH'] * motor_margin[a, MH, MM -> MM'] * reachability_margin[a, MH, BH,
    RM -> RM']`` (BH is constant in a flight, paper "Battery Health").

- ``C``, ``T`` and ``FL`` go to ``E`` under every action; ``E`` is absorbing.

Rewards ``R(s, a) = R(S) + R(A)`` (paper Eq. 3): ``w_S . f_S(s) + w_A(a) f_A(a)`` for a transient
state; ``w_E(s) f_E(s)`` for ``C``, ``T``, ``FL`` (the flight is over, no action is executed, so no
action reward); ``0`` in ``E`` under every action (E is absorbing; read literally the paper's
formula would pay ``R(NoOp)`` in E forever and swamp every decision).

Unavailable actions (``LandPract`` in ELPract; ``LandASAP`` and ``LandPract`` in ELASAP) are
masked in ``available``; their rows hold what the autopilot would do if asked (keep flying the
current plan: NoOp's transitions) and their reward is NoOp's minus ``unavailable_action_penalty``,
so even a solver that ignores the mask can never find them optimal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uascma.model.config import ModelConfig, load_model_config
from uascma.model.states import (
    ACTION_INDEX,
    ACTIONS,
    AVAILABLE_ACTIONS,
    END_STATES,
    FEATURES,
    NEXT_FLIGHT_STATUS,
    STATE_INDEX,
    STATE_NAMES,
    TRANSIENT_STATES,
    CMAState,
)
from uascma.pomdp.tabular import TabularMDP, check_mdp

C, T, FL, E = (STATE_INDEX[name] for name in END_STATES)
NOOP = ACTION_INDEX["NoOp"]


def state_reward(config: ModelConfig, state: CMAState) -> float:
    """``R(S) = w_S . f_S(S)`` for a transient state (paper Eq. 4)."""
    r = config.reward
    return sum(r.w_S[feature] * r.f_S[feature][getattr(state, feature)] for feature in FEATURES)


def action_reward(config: ModelConfig, action: str) -> float:
    """``R(A) = w_A(A) f_A(A)`` (paper Eq. 4)."""
    return config.reward.w_A[action] * config.reward.f_A[action]


def end_state_reward(config: ModelConfig, name: str) -> float:
    """``R(S) = w_E(S) f_E(S)`` for ``C``, ``T``, ``FL``, ``E``."""
    return config.reward.w_E[name] * config.reward.f_E[name]


def _flight_step(config: ModelConfig, state: CMAState, action: str) -> np.ndarray:
    """Distribution over the 112 next states for a flight action available in ``state``."""
    f = config.factors
    fs_next = NEXT_FLIGHT_STATUS[action][state.FS]
    p_control = f["control_failure"].lookup(FS=state.FS, MH=state.MH)
    p_energy = f["energy_failure"].lookup(FS=state.FS, RM=state.RM)
    p_fail = 1.0 - (1.0 - p_control) * (1.0 - p_energy)
    p_complete = (1.0 - p_fail) * f["completion"].lookup(FS_next=fs_next)
    p_continue = 1.0 - p_fail - p_complete

    # distribution factors: their rows are arrays
    mh_next = np.asarray(f["motor_health"].lookup(MH=state.MH))
    mm_next = np.asarray(f["motor_margin"].lookup(A=action, MH=state.MH, MM=state.MM))
    rm_next = np.asarray(f["reachability_margin"].lookup(A=action, MH=state.MH, BH=state.BH,
                                                         RM=state.RM))

    row = np.zeros(len(STATE_NAMES))
    row[FL] = p_fail
    row[C] = p_complete
    for i, mh in enumerate(FEATURES["MH"]):
        for j, mm in enumerate(FEATURES["MM"]):
            for k, rm in enumerate(FEATURES["RM"]):
                p = mh_next[i] * mm_next[j] * rm_next[k]
                if p:
                    row[STATE_INDEX[f"{fs_next}|{mh}|{mm}|{state.BH}|{rm}"]] += p_continue * p
    return row


def build_cma_mdp(config: ModelConfig | None = None, *, check: bool = True) -> TabularMDP:
    """Build the paper's CMA MDP (112 states, 4 actions) from a validated config.

    Args:
        config: the model config; the paper's default when ``None``.
        check: run :func:`~uascma.pomdp.tabular.check_mdp` and raise on any problem.

    Returns:
        The MDP with ``T`` of shape ``(4, 112, 112)`` and ``R`` of shape ``(112, 4)``.
    """
    config = load_model_config() if config is None else config
    n_s, n_a = len(STATE_NAMES), len(ACTIONS)
    transitions = np.zeros((n_a, n_s, n_s))
    rewards = np.zeros((n_s, n_a))
    available = np.zeros((n_s, n_a), dtype=bool)
    penalty = config.reward.unavailable_action_penalty

    for s, state in enumerate(TRANSIENT_STATES):
        r_state = state_reward(config, state)
        for a, action in enumerate(ACTIONS):
            if action not in AVAILABLE_ACTIONS[state.FS]:
                continue
            available[s, a] = True
            rewards[s, a] = r_state + action_reward(config, action)
            if action == "Terminate":
                transitions[a, s, T] = 1.0
            else:
                transitions[a, s] = _flight_step(config, state, action)
        for a in np.flatnonzero(~available[s]).tolist():
            transitions[a, s] = transitions[NOOP, s]
            rewards[s, a] = rewards[s, NOOP] - penalty

    for name in ("C", "T", "FL"):
        s = STATE_INDEX[name]
        transitions[:, s, E] = 1.0
        rewards[s, :] = end_state_reward(config, name)
        available[s, :] = True
    transitions[:, E, E] = 1.0
    available[E, :] = True

    mdp = TabularMDP(transitions, rewards, config.discount, available, STATE_NAMES, ACTIONS,
                     terminal=(E,))
    if check:
        check_mdp(mdp).raise_if_failed()
    return mdp


def load_cma_mdp(path: str | Path | None = None) -> TabularMDP:
    """Load a config (the paper's when ``None``) and build its MDP."""
    return build_cma_mdp(load_model_config(path))

