"""The high-fidelity delivery flight as a Gymnasium environment, at the CMA's 1 Hz decision rate.

One step is one decision of the CMA executive (:mod:`uascma.cma.executive`) in a whole simulated
flight: the hexacopter delivery over Midtown Manhattan with the fault layer (200 Hz GNC, battery
and EOD, wind, bearing spall and jam, the 7-mode IMM and the quadrotor reconfiguration). Each
second the fault layer maps the flight to the CMA state and draws the paper's observation
(accuracy ``p_obs``); the agent picks one of the four actions and the executive carries it out
exactly as it does for a policy (NoOp keeps the plan; LandPract flies the stored trajectory from
the nearest checkpoint ahead; LandASAP the footprint planner's landing; Terminate the parachute).
The flight then runs for one more second (:meth:`uascma.hifi.vehicle.flight.FlightSim.steps`).

- **Actions**: ``Discrete(4)`` in the order of ``uascma.model.states.ACTIONS`` (NoOp,
  Terminate, LandASAP, LandPract). ``info["action_mask"]`` (``int8``) marks the actions of the
  current flight status (N: all; ELPract: no LandPract; ELASAP: NoOp, Terminate); another one
  raises ``ValueError`` naming it. A landing action the planners cannot carry out (no site in
  the footprint, no stored trajectory) is executed as NoOp and not retried for 10 s, as for any
  policy: ``info["executed_action"]`` and ``info["note"]`` say so.
- **Observations**: as :class:`uascma.envs.tmat_env.CMATransitionMatrixEnv`: ``Discrete(18)``
  (the observation index, names in ``env.observation_names``), ``Discrete(112)`` with
  ``observe_state=True`` (the true abstract state), and with ``dict_observation=True`` a
  ``Dict`` that adds ``flight_status`` (``Discrete(3)``: N, ELASAP, ELPract), ``step`` and the
  continuous telemetry of the same instant (``float32`` boxes): ``position_m`` (3, ENU, m),
  ``velocity_m_s`` (3, m/s), ``soc`` (state of charge, 0-1), ``t_eod_s`` (predicted time to end
  of discharge under the plan being flown, s), ``t_rul_s`` (predicted remaining useful life of
  the spalled motor, s; the healthy motor's 3.6e6 s without a spall, 0 once a jam is declared),
  ``t_flight_remaining_s`` (rest of the plan, s), ``reachability_margin`` and ``motor_margin``
  (RM = 1 - t_flight / t_EOD, MM = 1 - t_flight / t_RUL, clipped to [-10, 1]: only their sign
  enters the abstract state). Every value is clipped to its box in ``TELEMETRY`` (a NaN, which
  a flight does not produce, becomes the top of its box).
- **Reward**: the model's ``R(s, a)`` for the true abstract state and the executed action, plus
  the end state's own reward on the step that ends the flight (as
  :mod:`uascma.tmat.simulator` counts it).
- **Episode end**: *terminated* when the flight ends (completed or landed: C; terminated: T;
  failed, unstable, battery or collision: FL; ``info["outcome"]`` and ``info["exit_status"]``),
  *truncated* after ``max_steps`` decisions.

Randomness: ``reset(seed=...)`` seeds the env's generator, which draws the flight's seed (or
``reset(options={"flight_seed": n})`` flies seed ``n``); the flight's seed drives the wind, the
random spall (``random_faults``: with the fault config's probability 0.5, a random rotor and
onset), the sensor noise and the observations (:mod:`uascma.hifi.diagnosis.faults`). Same seed, same
episode. The LandPract database is built once (about 16 s) and kept in ``cache_dir``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uascma.cma.executive import prepare_cma_flight
from uascma.envs.tmat_env import cma_spaces
from uascma.hifi.config import HifiConfig, load_config
from uascma.hifi.contingency.config import LandingConfig, load_landing_config
from uascma.hifi.diagnosis.faults import FaultConfig, load_fault_config
from uascma.hifi.vehicle.degradation import BatteryFade
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.pomdp import OBSERVATION_NAMES, build_cma_pomdp
from uascma.model.states import ACTION_INDEX, ACTIONS, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.policies.build import default_cache_dir
from uascma.validate import check_p_obs

if TYPE_CHECKING:
    from uascma.hifi.config import HifiConfig
    from uascma.hifi.contingency.config import LandingConfig
    from uascma.hifi.diagnosis.faults import FaultConfig

_FS_INDEX = {fs: i for i, fs in enumerate(FEATURES["FS"])}
_MARGIN_RANGE = (-10.0, 1.0)
#: the continuous telemetry of the ``Dict`` observation: name -> (shape, low, high); values are
#: clipped to the range (a flight stays far inside it, the margins excepted)
TELEMETRY = {
    "position_m": ((3,), -1e4, 1e4),
    "velocity_m_s": ((3,), -100.0, 100.0),
    "soc": ((1,), 0.0, 1.0),
    "t_eod_s": ((1,), 0.0, 1e4),
    "t_rul_s": ((1,), 0.0, 1e8),
    "t_flight_remaining_s": ((1,), 0.0, 1e4),
    "reachability_margin": ((1,), *_MARGIN_RANGE),
    "motor_margin": ((1,), *_MARGIN_RANGE),
}


class CMAHighFidelityEnv(gym.Env):
    """The high-fidelity flight with the CMA's decision each second (see the module docstring).

    Args:
        p_obs: observation accuracy in (0.5, 1] (:data:`uascma.validate.P_OBS_RANGE`).
        battery: battery health ``G``, ``M`` or ``P`` (the hifi config's fades).
        battery_fade: ``none | power | capacity | both`` instead of ``battery``.
        random_faults: draw a spall per flight from the fault config (default: True unless
            ``spall_time_s`` is given).
        spall_time_s: a spall at that time (s) of every flight.
        spall_rotor: the spalled rotor (1-based, default 1) with ``spall_time_s``.
        wind_speed_m_s: mean wind speed override (m/s).
        max_steps: decisions (seconds) before truncation.
        observe_state: observe the true abstract state instead of the observation.
        dict_observation: a ``Dict`` observation with flight status, step and telemetry.
        cache_dir: where the LandPract database is kept (default
            :func:`uascma.policies.build.default_cache_dir`).
        hifi_config: the simulator's config (a path or a loaded
            :class:`uascma.hifi.config.HifiConfig`; the packaged one by default).
        fault_config: the fault layer's config (path or loaded; the packaged one by default).
        landing_config: the landing config (path or loaded; the packaged one by default).
        model_config: the CMA model config (rewards and the executive's belief filter).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"]}  # type: ignore[misc]  # Env declares it per instance

    def __init__(self, p_obs: float = 0.8, battery: str | None = "G",
                 battery_fade: str | None = None, *, random_faults: bool | None = None,
                 spall_time_s: float | None = None, spall_rotor: int | None = None,
                 wind_speed_m_s: float | None = None, max_steps: int = 600,
                 observe_state: bool = False, dict_observation: bool = False,
                 cache_dir: str | Path | None = None,
                 hifi_config: str | Path | HifiConfig | None = None,
                 fault_config: str | Path | FaultConfig | None = None,
                 landing_config: str | Path | LandingConfig | None = None,
                 model_config: ModelConfig | None = None,
                 render_mode: str | None = None):
        check_p_obs(p_obs, "p_obs =", error=ValueError)
        if max_steps <= 0:
            raise ValueError(f"max_steps must be > 0, got {max_steps}")
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi', not {render_mode!r}")
        if battery_fade is not None:
            battery = None  # the fade sets the battery health
        if random_faults is None:
            random_faults = spall_time_s is None
        hc = hifi_config if isinstance(hifi_config, HifiConfig) else load_config(hifi_config)
        hc = hc.with_overrides(battery=battery, wind_speed_m_s=wind_speed_m_s)  # validates
        if battery_fade is not None:
            health = BatteryFade.from_name(battery_fade, hc.fade["power_fade_resistance_scale"],
                                           hc.fade["capacity_fade_scale"]).battery_health
        else:
            health = hc.battery_health
        self.hifi_config = hc
        self.fault_config = (fault_config if isinstance(fault_config, FaultConfig)
                             else load_fault_config(fault_config))
        self.landing_config = (landing_config if isinstance(landing_config, LandingConfig)
                               else load_landing_config(landing_config))
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self._fault_kwargs: dict[str, Any] = dict(battery=battery, battery_fade=battery_fade,
                                  random_faults=bool(random_faults), spall_time_s=spall_time_s,
                                  spall_rotor=spall_rotor, p_obs=p_obs,
                                  fault_config=self.fault_config)
        config = load_model_config() if model_config is None else model_config
        self.pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=health)
        self.p_obs, self.battery, self.max_steps = p_obs, health, max_steps
        self.observe_state, self.dict_observation = observe_state, dict_observation
        self.render_mode = render_mode
        self.state_names, self.action_names = STATE_NAMES, ACTIONS
        self.observation_names = OBSERVATION_NAMES
        self.action_space, self.observation_space = cma_spaces(
            observe_state, dict_observation, max_steps,
            {k: spaces.Box(lo, hi, shape, dtype=np.float32)
             for k, (shape, lo, hi) in TELEMETRY.items()})
        #: the flight being flown (:class:`uascma.cma.executive.CMAFlight`) and, once it has
        #: ended, its :class:`uascma.hifi.vehicle.flight.FlightRecord`
        self.flight: Any = None
        self.record: Any = None
        self._steps_gen: Any = None
        self._state = 0
        self._obs = 0
        self._fs = 0
        self._t_s = 0.0
        self._steps = 0
        self._done = True

    # -- the flight ------------------------------------------------------------------------

    def _advance(self) -> bool:
        """Fly to the next decision instant; False when the flight ended before it."""
        ex = self.flight.executive
        while ex.pending is None:
            try:
                next(self._steps_gen)
            except StopIteration as stop:
                self.record = stop.value
                self.flight.finish(self.record)
                return False
        p = ex.pending
        self._state, self._obs, self._fs = p.state, p.observation, _FS_INDEX[p.flight_status]
        self._t_s = p.t_s
        return True

    def _end(self) -> None:
        row = self.flight.abstraction.latest()  # the end state the abstraction logged
        assert row is not None and row.terminal
        self._state = STATE_INDEX[row.state]
        self._obs = OBSERVATION_NAMES.index(row.observation)
        self._t_s = float(self.record.flight_time_s)
        self._done = True

    def _telemetry(self) -> dict[str, np.ndarray]:
        sim, mon = self.flight.sim, self.flight.monitor
        vals = {"position_m": sim.position_m, "velocity_m_s": sim.velocity_m_s,
                "soc": sim.battery.soc, "t_eod_s": sim.t_eod_s, "t_rul_s": mon.t_rul_s,
                "t_flight_remaining_s": sim.t_remaining_s,
                "reachability_margin": sim.reachability_margin,
                "motor_margin": mon.motor_margin}
        out = {}
        for k, (shape, lo, hi) in TELEMETRY.items():
            v = np.nan_to_num(np.asarray(vals[k], dtype=float).reshape(shape), nan=hi,
                              posinf=hi, neginf=lo)
            out[k] = np.clip(v, lo, hi).astype(np.float32)
        return out

    def _observe(self) -> Any:
        inner = self._state if self.observe_state else self._obs
        if not self.dict_observation:
            return int(inner)
        return {"observation": int(inner), "flight_status": int(self._fs),
                "step": int(self._steps), **self._telemetry()}

    def action_mask(self) -> np.ndarray:
        """``int8`` mask of the actions available in the current flight status."""
        return self.pomdp.available[self._state].astype(np.int8)

    def _info(self) -> dict[str, Any]:
        return {"action_mask": self.action_mask(), "step": self._steps, "t_s": self._t_s,
                "observation_name": OBSERVATION_NAMES[self._obs]}

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Take off on a new flight and fly to its first decision (t = 1 s).

        ``options={"flight_seed": n}`` flies the flight of seed ``n`` (otherwise drawn from the
        env's generator). Returns ``(observation, info)``.
        """

        super().reset(seed=seed)
        self.close()
        options = options or {}
        unknown = set(options) - {"flight_seed"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: flight_seed")
        flight_seed = options.get("flight_seed")
        if flight_seed is None:
            flight_seed = int(self.np_random.integers(2**31 - 1))
        self.flight = prepare_cma_flight(None, self.pomdp, cache_dir=self.cache_dir,
                                         config=self.hifi_config,
                                         landing_config=self.landing_config,
                                         seed=int(flight_seed), **self._fault_kwargs)
        self.record = None
        self._steps_gen = self.flight.sim.steps()
        self._steps = 0
        self._done = False
        if not self._advance():
            raise RuntimeError(f"the flight of seed {flight_seed} ended before its first "
                               f"decision ({self.record.exit_status.value}: {self.record.reason})")
        info = self._info()
        info["flight_seed"] = int(flight_seed)
        return self._observe(), info

    def step(self, action):
        """One decision and one second of flight: ``(obs, reward, terminated, truncated,
        info)``."""
        a = int(action)
        if not 0 <= a < len(ACTIONS):
            raise ValueError(f"action {action!r} is not one of 0..{len(ACTIONS) - 1} "
                             f"({', '.join(ACTIONS)})")
        if self._done:
            raise RuntimeError("the episode is over: call reset()")
        if not self.pomdp.available[self._state, a]:
            raise ValueError(f"action {ACTIONS[a]} is not available in "
                             f"{STATE_NAMES[self._state]} (info['action_mask'] shows the "
                             "available ones)")
        state = self._state
        decision = self.flight.executive.act(self.flight.sim, a)
        executed = ACTION_INDEX[decision.executed]
        reward = float(self.pomdp.rewards[state, executed])
        self._steps += 1
        terminated = not self._advance()
        if terminated:
            self._end()
            reward += float(self.pomdp.rewards[self._state, 0])
        truncated = not terminated and self._steps >= self.max_steps
        if truncated:
            self._done = True
        info = self._info()
        info.update(executed_action=decision.executed, note=decision.note,
                    outcome=STATE_NAMES[self._state] if terminated else None,
                    exit_status=self.record.exit_status.value if terminated else None)
        return self._observe(), reward, terminated, truncated, info

    def render(self):
        """A one-line text view: time, true state, observation, position (``ansi``)."""
        if self.render_mode != "ansi" or self.flight is None:
            return None
        p = self.flight.sim.position_m
        return (f"t={self._t_s:g} s state={STATE_NAMES[self._state]} "
                f"observation={OBSERVATION_NAMES[self._obs]} "
                f"position=({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) m")

    def close(self):
        """Abandon the flight being flown, if any."""
        if self._steps_gen is not None:
            self._steps_gen.close()
            self._steps_gen = None
