"""The CMA POMDP: the CMA MDP plus the paper's observation model with accuracy ``P_o``.

Observations (paper, "Observation Space"): ``O = FS x MotorObs x RM`` with
``MotorObs = {MM0, MM1, JF}``, 18 in all, named ``FS|MotorObs|RM`` (``N|MM1|RM1``) in row-major
order (FS slowest, RM fastest). ``P(o | s', a)`` depends only on the state reached
(paper, "Observation Probabilities"):

- FS is observed exactly;
- RM is observed right with probability ``P_o``, flipped with ``1 - P_o``;
- a jam fault is observed exactly (``JF``, the IMM resolves it well under the decision epoch);
- in SF the true MM is observed with ``P_o``, the other with ``1 - P_o``;
- in NF ``MM1`` is observed with ``P_o`` and ``MM0`` with ``1 - P_o`` (a healthy motor has
  MM1 in simulation), so a false fault indication is possible;
- BH is never observed; the RM and motor parts are independent given the state.

Terminal-path states. ``C``, ``T``, ``FL`` and ``E`` emit each of the 18 observations with
probability 1/18: reaching an end state carries no information through the paper's observation
channel. For the POMDP's value the choice cannot matter: every action does the same thing in
those states with the same reward, so their components are equal in every alpha vector and in
every Q-function, and the action that maximises ``alpha . b`` depends only on the belief's mass on
transient states (``tests/test_cma_pomdp.py`` checks that the bounds at b0 do not depend on it).
It does matter for the belief itself: an end state that emitted a fixed in-flight observation
(say ``N|MM1|RM1``, the nominal reading) would explain that observation better than any flying
state does (likelihood 1 against ``P_o^2``), so the belief's mass on E would grow every second
of a nominal flight until the MAP state of a flying vehicle was E. The uniform emission makes
that mass shrink instead.

Unavailable actions are the MDP's (same transitions as NoOp, reward lower by a penalty); since
the observation model does not depend on the action and FS is observed exactly, every belief
reachable from b0 puts its transient mass on one flight status, where such an action is
strictly dominated by NoOp.

Initial belief: ``N|NF|MM1|<BH>|RM1`` for a known battery health, or the config's
``initial.battery_health_prior`` over the three when it is ``unknown``.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from uascma.errors import UascmaError
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.model.states import END_STATES, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp
from uascma.validate import check_p_obs

MOTOR_OBS: tuple[str, ...] = ("MM0", "MM1", "JF")

#: The 18 observation names in index order.
OBSERVATION_NAMES: tuple[str, ...] = tuple(
    f"{fs}|{motor}|{rm}"
    for fs, motor, rm in itertools.product(FEATURES["FS"], MOTOR_OBS, FEATURES["RM"])
)
OBSERVATION_INDEX: dict[str, int] = {name: i for i, name in enumerate(OBSERVATION_NAMES)}

#: What the terminal-path states emit unless told otherwise: nothing informative.
DEFAULT_TERMINAL_OBSERVATION = "uniform"

BATTERY_CHOICES: tuple[str, ...] = (*FEATURES["BH"], "unknown")


def observation_matrix(p_obs: float, terminal_observation: str | np.ndarray =
                       DEFAULT_TERMINAL_OBSERVATION) -> np.ndarray:
    """``P(o | s')`` as a dense ``(112, 18)`` array for observation accuracy ``p_obs``.

    Args:
        p_obs: probability of observing RM, and the motor margin in SF/NF, correctly, in
            ``(0.5, 1]`` (:data:`uascma.validate.P_OBS_RANGE`).
        terminal_observation: what C, T, FL and E emit: ``"uniform"`` (the default), one
            observation name, or a length-18 distribution.
    """
    check_p_obs(p_obs)
    obs = np.zeros((len(STATE_NAMES), len(OBSERVATION_NAMES)))
    flip = {"RM0": "RM1", "RM1": "RM0", "MM0": "MM1", "MM1": "MM0"}
    for s, name in enumerate(STATE_NAMES[: -len(END_STATES)]):
        fs, mh, mm, _bh, rm = name.split("|")
        if mh == "JF":
            motor = {"JF": 1.0}
        elif mh == "SF":
            motor = {mm: p_obs, flip[mm]: 1.0 - p_obs}
        else:  # NF: the healthy motor reads MM1 with P_o whatever the MM feature says
            motor = {"MM1": p_obs, "MM0": 1.0 - p_obs}
        for m, p_m in motor.items():
            obs[s, OBSERVATION_INDEX[f"{fs}|{m}|{rm}"]] += p_m * p_obs
            obs[s, OBSERVATION_INDEX[f"{fs}|{m}|{flip[rm]}"]] += p_m * (1.0 - p_obs)
    if isinstance(terminal_observation, str) and terminal_observation == "uniform":
        row = np.full(len(OBSERVATION_NAMES), 1.0 / len(OBSERVATION_NAMES))
    elif isinstance(terminal_observation, str):
        if terminal_observation not in OBSERVATION_INDEX:
            raise UascmaError(f"unknown observation {terminal_observation!r} "
                              "(expected 'uniform' or FS|MotorObs|RM, e.g. N|MM1|RM1)")
        row = np.zeros(len(OBSERVATION_NAMES))
        row[OBSERVATION_INDEX[terminal_observation]] = 1.0
    else:
        row = np.asarray(terminal_observation, dtype=float)
    for name in END_STATES:
        obs[STATE_INDEX[name]] = row
    return obs


def initial_belief(config: ModelConfig, battery: str) -> np.ndarray:
    """The initial belief over the 112 states for a battery health or ``"unknown"``."""
    if battery not in BATTERY_CHOICES:
        raise UascmaError(f"battery health must be one of {', '.join(BATTERY_CHOICES)}, "
                          f"not {battery!r}")
    pattern = config.initial.state
    b0 = np.zeros(len(STATE_NAMES))
    prior = ({battery: 1.0} if battery != "unknown" else config.initial.battery_health_prior)
    for bh, p in prior.items():
        b0[STATE_INDEX[pattern.replace("*", bh)]] += p
    return b0


def build_cma_pomdp(config: ModelConfig | None = None, *, p_obs: float, battery: str = "G",
                    terminal_observation: str | np.ndarray = DEFAULT_TERMINAL_OBSERVATION,
                    check: bool = True, observation_model: np.ndarray | None = None
                    ) -> TabularPOMDP:
    """Build the CMA POMDP (112 states, 4 actions, 18 observations).

    Args:
        config: the model config; the paper's when ``None``.
        p_obs: observation accuracy ``P_o`` in ``(0.5, 1]`` (:data:`uascma.validate.P_OBS_RANGE`;
            the paper sweeps 1.0 down to 0.6); checked also with ``observation_model``.
        battery: ``G``, ``M``, ``P`` (known battery health) or ``unknown`` (the config's prior).
        terminal_observation: what C, T, FL and E emit (see the module docstring).
        check: run :func:`~uascma.pomdp.tabular.check_pomdp` and raise on any problem.
        observation_model: a ``(112, 18)`` ``P(o | s')`` to use instead of the paper's model at
            ``p_obs`` (a learned one: :func:`uascma.model.observations.load_observation_model`;
            docs/observations.md).
    """
    from scipy import sparse  # here, not at module top: a flight's abstraction imports this module

    check_p_obs(p_obs)
    config = load_model_config() if config is None else config
    mdp = build_cma_mdp(config, check=check)
    obs = sparse.csr_array(observation_matrix(p_obs, terminal_observation)
                           if observation_model is None else np.asarray(observation_model,
                                                                        dtype=float))
    pomdp = TabularPOMDP(
        transitions=tuple(sparse.csr_array(t) for t in mdp.transitions),
        observations=tuple(obs.copy() for _ in mdp.actions),
        rewards=mdp.rewards,
        initial_belief=initial_belief(config, battery),
        discount=mdp.discount,
        states=mdp.states,
        actions=mdp.actions,
        observation_names=OBSERVATION_NAMES,
        available=mdp.available,
        terminal=mdp.terminal,
    )
    if check:
        check_pomdp(pomdp).raise_if_failed()
    return pomdp


def for_cassandra(pomdp: TabularPOMDP) -> TabularPOMDP:
    """A copy whose state and observation names fit the ``.pomdp`` grammar.

    The format's names may not contain ``|`` and ``T`` is one of its keywords:
    ``N|NF|MM1|G|RM1`` is written ``N_NF_MM1_G_RM1``, ``N|MM1|RM1`` is written ``N_MM1_RM1``, and
    C, T, FL, E are written Complete, Terminated, Failure, End. The arrays are unchanged.
    """
    ends = {"C": "Complete", "T": "Terminated", "FL": "Failure", "E": "End"}
    return replace(pomdp,
                   states=tuple(ends.get(s, s.replace("|", "_")) for s in pomdp.states),
                   observation_names=tuple(o.replace("|", "_") for o in pomdp.observation_names))
