"""The transition-matrix CMA POMDP as a Gymnasium environment.

One step is one decision epoch (1 s) of the CMA: the agent picks one of the four actions, the
true state moves by the model's transition matrix, and the agent observes one of the paper's 18
observations (``FS|MotorObs|RM``, accuracy ``p_obs``). The episode *terminates* when the flight
ends (C, T or FL) and is *truncated* after ``max_steps`` decisions. The reward is the model's
``R(s, a)``, plus the end state's own reward on the step that reaches it (as
:mod:`uascma.tmat.simulator` counts it).

Observation spaces:

- default: ``Discrete(18)``, the observation index (names in ``env.observation_names``);
- ``observe_state=True``: ``Discrete(112)``, the true state (the fully observed MDP);
- ``dict_observation=True``: a ``Dict`` with ``observation`` (as above), ``flight_status``
  (``Discrete(3)``: N, ELASAP, ELPract) and ``step`` (``Discrete(max_steps + 1)``).

At ``reset`` the agent receives the observation the initial state emits. ``info["action_mask"]``
(``int8``, length 4) marks the actions available in the current flight status; an unavailable
action raises ``ValueError`` naming it. All randomness comes from the generator seeded by
``reset(seed=...)``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uascma.model.config import ModelConfig, load_model_config
from uascma.model.pomdp import OBSERVATION_NAMES, build_cma_pomdp
from uascma.model.states import ACTIONS, END_STATES, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.validate import check_p_obs

_ENDS = frozenset(STATE_INDEX[n] for n in ("C", "T", "FL", "E"))
_FS_INDEX = {fs: i for i, fs in enumerate(FEATURES["FS"])}



def cma_spaces(observe_state: bool, dict_observation: bool, max_steps: int,
               extra: dict | None = None) -> tuple[spaces.Discrete, spaces.Space]:
    """The CMA envs' action space (the four actions) and observation space: the 18 observations
    (the 112 states with ``observe_state``), or with ``dict_observation`` a ``Dict`` that adds
    the flight status, the step and the ``extra`` spaces."""
    inner = spaces.Discrete(len(STATE_NAMES) if observe_state else len(OBSERVATION_NAMES))
    if not dict_observation:
        return spaces.Discrete(len(ACTIONS)), inner
    return spaces.Discrete(len(ACTIONS)), spaces.Dict({
        "observation": inner,
        "flight_status": spaces.Discrete(len(FEATURES["FS"])),
        "step": spaces.Discrete(max_steps + 1),
        **(extra or {}),
    })

class CMATransitionMatrixEnv(gym.Env):
    """The CMA POMDP of the paper as an environment (see the module docstring).

    Args:
        p_obs: observation accuracy in (0.5, 1] (:data:`uascma.validate.P_OBS_RANGE`).
        battery: ``G``, ``M``, ``P`` (the run's battery health) or ``unknown`` (drawn from the
            config's prior at each reset).
        max_steps: decisions before truncation (the paper's simulations use 100).
        observe_state: observe the true state (fully observed MDP) instead of the observation.
        dict_observation: wrap the observation in a ``Dict`` with flight status and step.
        config: the model config (the paper's by default).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"]}  # type: ignore[misc]  # Env declares it per instance

    def __init__(self, p_obs: float = 0.8, battery: str = "G", max_steps: int = 100,
                 observe_state: bool = False, dict_observation: bool = False,
                 config: ModelConfig | None = None, render_mode: str | None = None):
        check_p_obs(p_obs, "p_obs =", error=ValueError)
        if max_steps <= 0:
            raise ValueError(f"max_steps must be > 0, got {max_steps}")
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi', not {render_mode!r}")
        config = load_model_config() if config is None else config
        self.pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery)
        self._t = self.pomdp.dense_transitions()
        self._o = self.pomdp.dense_observations()
        self.p_obs, self.battery, self.max_steps = p_obs, battery, max_steps
        self.observe_state, self.dict_observation = observe_state, dict_observation
        self.render_mode = render_mode
        self.state_names, self.action_names = STATE_NAMES, ACTIONS
        self.observation_names = OBSERVATION_NAMES
        self.action_space, self.observation_space = cma_spaces(observe_state, dict_observation,
                                                               max_steps)
        self._state = 0
        self._steps = 0
        self._last_obs = 0

    # -- helpers ---------------------------------------------------------------------------

    def _flight_status(self) -> int:
        name = STATE_NAMES[self._state]
        return _FS_INDEX.get(name.split("|")[0], 0) if name not in END_STATES else 0

    def action_mask(self) -> np.ndarray:
        """``int8`` mask of the actions available in the current state."""
        return self.pomdp.available[self._state].astype(np.int8)

    def _observe(self) -> Any:
        inner = self._state if self.observe_state else self._last_obs
        if not self.dict_observation:
            return int(inner)
        return {"observation": int(inner), "flight_status": self._flight_status(),
                "step": int(self._steps)}

    def _info(self) -> dict[str, Any]:
        return {"action_mask": self.action_mask(), "step": self._steps,
                "observation_name": OBSERVATION_NAMES[self._last_obs]}

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a flight from the initial belief; returns ``(observation, info)``."""
        super().reset(seed=seed)
        b0 = self.pomdp.initial_belief
        self._state = int(self.np_random.choice(len(b0), p=b0))
        self._steps = 0
        noop = ACTIONS.index("NoOp")
        self._last_obs = int(self.np_random.choice(len(OBSERVATION_NAMES),
                                                   p=self._o[noop, self._state]))
        return self._observe(), self._info()

    def step(self, action):
        """One decision: ``(observation, reward, terminated, truncated, info)``."""
        a = int(action)
        if not 0 <= a < len(ACTIONS):
            raise ValueError(f"action {action!r} is not one of 0..{len(ACTIONS) - 1} "
                             f"({', '.join(ACTIONS)})")
        if self._state in _ENDS:
            raise RuntimeError("the episode is over: call reset()")
        if not self.pomdp.available[self._state, a]:
            raise ValueError(f"action {ACTIONS[a]} is not available in "
                             f"{STATE_NAMES[self._state]} (info['action_mask'] shows the "
                             "available ones)")
        reward = float(self.pomdp.rewards[self._state, a])
        self._state = int(self.np_random.choice(len(STATE_NAMES), p=self._t[a, self._state]))
        self._last_obs = int(self.np_random.choice(len(OBSERVATION_NAMES),
                                                   p=self._o[a, self._state]))
        self._steps += 1
        terminated = self._state in _ENDS
        if terminated:
            reward += float(self.pomdp.rewards[self._state, 0])
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info()
        info["outcome"] = STATE_NAMES[self._state] if terminated else None
        return self._observe(), reward, terminated, truncated, info

    def render(self):
        """A one-line text view of the true state and the last observation (``ansi``)."""
        if self.render_mode == "ansi":
            return (f"t={self._steps} state={STATE_NAMES[self._state]} "
                    f"observation={OBSERVATION_NAMES[self._last_obs]}")
        return None
