"""The flight loop: multi-rate scheduling of GNC (200 Hz), EOD (1 Hz) and 1 Hz decision hooks.

:class:`FlightSim` owns the vehicle, battery, wind and plan, runs the compiled closed loop in
chunks between hook calls, and returns a :class:`FlightRecord`. The seams for the later issues
are methods a hook can call between chunks: :meth:`FlightSim.set_plan` (swap the flight plan,
e.g. an emergency landing trajectory), :meth:`FlightSim.set_working_rotors` (reconfigure the
allocation, e.g. rotors k and k+3 off), :meth:`FlightSim.set_rotor_health` (thrust scale, power
scale and jam per rotor), :attr:`FlightSim.battery` (:meth:`Battery.apply_fade`), and
:meth:`FlightSim.terminate`. The simulator knows nothing of MDPs or solvers.

A hook that offers ``compiled_layer(sim)`` (the fault monitor,
:class:`uascma.hifi.diagnosis.faults.FaultMonitor`) runs inside the compiled loop instead
(:mod:`uascma.hifi.diagnosis.loop`), which returns to Python only for the other hooks that are
due and for the events that need it; :meth:`FlightSim._steps_reference` is the loop that calls
every hook from Python, the reference path.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from uascma.compiled import use_compiled
from uascma.hifi.records import Gnc, Loop
from uascma.hifi.vehicle import kernel_paths
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.airframe import Airframe
from uascma.hifi.vehicle.battery import Battery, reachability_margin
from uascma.hifi.vehicle.control import ControlGains
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.io import atomic_write_json, save_csv
from uascma.validate import check_size


class ExitStatus(enum.Enum):
    """Why a flight ended."""

    RUNNING = "running"
    COMPLETED = "completed"  # delivery plan flown to its end
    LANDED = "landed"  # a non-delivery plan (emergency landing) flown to its end
    TERMINATED = "terminated"  # flight termination commanded
    FAILED_UNSTABLE = "failed-unstable"  # tracking error above the threshold, or non-finite state
    FAILED_BATTERY = "failed-battery"  # terminal voltage at cut-off or power not deliverable
    COLLISION = "collision"  # below a roof inside a building footprint, or below the ground
    ERROR_NON_FINITE = "error-non-finite"  # the physics produced a NaN or an infinity


def new_log(rows: int, columns: int) -> np.ndarray:
    """The zeroed time-history array of a flight (``rows`` x ``columns`` float64), checked
    against the memory budget first (:func:`uascma.validate.check_size`)."""
    check_size(f"flight log of {rows:,} rows x {columns} columns", rows * columns, 8)
    return np.zeros((rows, columns))


@dataclass(frozen=True)
class FlightSettings:
    """Rates and thresholds of the flight loop (units in the names).

    ``unstable_error_m``: the paper's "unstable" failure criterion, a tracking error (distance to
    the reference position) above this. ``complete_tolerance_m``: within this of the plan's end,
    slower than 0.5 m/s, after the plan's end time, the plan counts as flown.
    ``time_limit_margin_s``: a plan not flown by its duration plus this fails as unstable.
    """

    gnc_rate_hz: float
    eod_rate_hz: float
    decision_rate_hz: float
    log_rate_hz: float
    unstable_error_m: float
    complete_tolerance_m: float
    eod_step_s: float
    eod_horizon_s: float
    time_limit_margin_s: float


class Hook(Protocol):
    """A periodic callback between chunks: ``hook(sim, t_s)``; ``period_s`` a multiple of 1/GNC."""

    period_s: float

    def __call__(self, sim: FlightSim, t_s: float) -> None: ...


@dataclass
class PeriodicHook:
    """Wrap a plain function ``fn(sim, t_s)`` as a :class:`Hook` with period ``period_s``."""

    fn: Callable[[FlightSim, float], None]
    period_s: float = 1.0

    def __call__(self, sim: FlightSim, t_s: float) -> None:
        self.fn(sim, t_s)


@dataclass(frozen=True)
class HeightMap:
    """Roof heights (m) on a raster: cell (i, j) covers x0 + i res .. x0 + (i+1) res, same in y."""

    heights_m: np.ndarray
    x0_m: float
    y0_m: float
    res_m: float

    @staticmethod
    def empty() -> HeightMap:
        """No buildings."""
        return HeightMap(np.zeros((1, 1)), -1e9, -1e9, 1.0)

    def height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Roof height (m) under points (x, y); 0 outside the raster."""
        ix = np.floor((np.asarray(x_m) - self.x0_m) / self.res_m).astype(int)
        iy = np.floor((np.asarray(y_m) - self.y0_m) / self.res_m).astype(int)
        nx, ny = self.heights_m.shape
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.zeros(np.shape(ix))
        out[ok] = self.heights_m[ix[ok], iy[ok]]
        return out


LOG_COLUMNS = ["t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy", "qz",
               "xref_m", "yref_m", "zref_m", "tracking_error_m", "voltage_v", "current_a", "soc",
               "power_w", "wind_x_m_s", "wind_y_m_s", "wind_z_m_s"]
SECOND_COLUMNS = ["t_s", "t_eod_s", "t_remaining_s", "reachability_margin", "voltage_v",
                  "current_a", "soc", "n_working_rotors"]


@dataclass
class FlightRecord:
    """What a flight produced: summary numbers, exit status, and time histories.

    ``log`` (N, len(LOG_COLUMNS) + n_rotors) at the log rate, rotor speeds (rad/s) in the last
    columns; ``seconds`` (M, len(SECOND_COLUMNS)) at the EOD rate; ``events``: (t_s, text).
    """

    exit_status: ExitStatus
    reason: str
    flight_time_s: float
    distance_m: float
    energy_wh: float
    min_voltage_v: float
    max_tracking_error_m: float
    final_soc: float
    wall_s: float
    n_rotors: int
    log: np.ndarray
    seconds: np.ndarray
    events: list[tuple[float, str]] = field(default_factory=list)
    plans: list[Trajectory] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.flight_time_s / self.wall_s if self.wall_s > 0 else float("inf")

    def column(self, name: str) -> np.ndarray:
        """A log column by name (``LOG_COLUMNS``, or ``rotor_speed_k_rad_s`` with k = 1..n)."""
        if name.startswith("rotor_speed_"):
            k = int(name.split("_")[2])
            return self.log[:, len(LOG_COLUMNS) + k - 1]
        return self.log[:, LOG_COLUMNS.index(name)]

    def second(self, name: str) -> np.ndarray:
        """A 1 Hz column by name (``SECOND_COLUMNS``)."""
        return self.seconds[:, SECOND_COLUMNS.index(name)]

    def summary(self) -> dict[str, Any]:
        """The JSON summary of ``uascma fly --json``."""
        return {
            "exit_status": self.exit_status.value,
            "flight_time_s": round(self.flight_time_s, 3),
            "distance_m": round(self.distance_m, 2),
            "energy_wh": round(self.energy_wh, 4),
            "min_voltage_v": round(self.min_voltage_v, 4),
            "max_tracking_error_m": round(self.max_tracking_error_m, 4),
            "final_soc": round(self.final_soc, 5),
            "wall_s": round(self.wall_s, 4),
            "realtime_factor": (round(self.realtime_factor, 2)
                                if math.isfinite(self.realtime_factor) else None),
            **self.extra,
        }

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write ``flight.json`` (summary, reason, events), ``log.csv`` and ``seconds.csv``, each
        atomically (:func:`uascma.io.atomic_open`: a failed write, a full disk, leaves no
        truncated file under its name)."""
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        cols = LOG_COLUMNS + [f"rotor_speed_{k + 1}_rad_s" for k in range(self.n_rotors)]
        paths = [d / "flight.json", d / "log.csv", d / "seconds.csv"]
        doc = dict(self.summary(), reason=self.reason, events=[[t, e] for t, e in self.events])
        atomic_write_json(paths[0], doc)
        save_csv(paths[1], self.log, cols)
        save_csv(paths[2], self.seconds, SECOND_COLUMNS)
        return paths


_STATUS = {
    K.ST_UNSTABLE: (ExitStatus.FAILED_UNSTABLE, "tracking error above the instability threshold"),
    K.ST_NAN: (ExitStatus.FAILED_UNSTABLE, "non-finite vehicle state"),
    K.ST_BATTERY: (ExitStatus.FAILED_BATTERY,
                   "terminal voltage (1 s filtered) at cut-off, or power not deliverable"),
    K.ST_COLLISION: (ExitStatus.COLLISION, "hit a building or the ground"),
}


def _non_finite(sim: FlightSim, stats: np.ndarray) -> str | None:
    """Which of the state arrays a chunk left holds a NaN or infinity (``None``: all finite)."""
    for name, arr in (("vehicle state", sim.x), ("battery state", sim.battery.state),
                      ("battery output", sim.battery.out), ("flight statistics", stats[[0, 4]])):
        if not np.isfinite(arr).all():
            return name
    return None


class FlightLoopArrays(NamedTuple):
    """The arrays of a :class:`FlightSim` that the compiled flight loop reads and advances
    (:meth:`FlightSim.loop_arrays`): the position-error integral and modelled rotor speeds,
    the vehicle parameters, the control gains, the rotor geometry, the allocation, the plan's
    samples, the height map and the predicted battery power of each second."""

    integ: np.ndarray
    vehicle_params: np.ndarray
    gains: np.ndarray
    rotor_xy: np.ndarray
    rotor_yaw: np.ndarray
    mixer: np.ndarray
    reference: np.ndarray
    heights: np.ndarray
    load_1hz: np.ndarray


class FlightSim:
    """One high-fidelity flight: vehicle + GNC + battery + wind over a city, with hooks.

    ``wind_m_s`` (W, 3) ENU samples every ``wind_dt_s`` from t = 0 (see
    :func:`uascma.hifi.vehicle.wind.generate_wind`); ``wind_mean_m_s`` is what the EOD predictor
    assumes
    (the forecast); ``hooks`` run between chunks at their periods (after the EOD update of the
    same instant). ``compiled=False`` runs the plain-Python kernels (slow; for tests and
    benchmarks; ``None``: the ``UASCMA_KERNELS`` switch, :func:`uascma.compiled.use_compiled`).
    """

    def __init__(self, airframe: Airframe, battery: Battery, plan: Trajectory, *,
                 wind_m_s: np.ndarray | None = None, wind_dt_s: float = 0.05,
                 wind_mean_m_s: np.ndarray | None = None, heightmap: HeightMap | None = None,
                 settings: FlightSettings, gains: ControlGains,
                 hooks: Sequence[Hook] = (), compiled: bool | None = None):
        self.airframe = airframe
        self.battery = battery
        self.settings = settings
        self.gains = gains
        self.hooks = list(hooks)
        self._compiled = use_compiled(compiled)
        self._k = kernel_paths.get(self._compiled)
        n = airframe.n_rotors
        self.dt_s = 1.0 / self.settings.gnc_rate_hz
        self._vp = airframe.vehicle_params()
        self._rotor_xy = np.ascontiguousarray(airframe.rotor_xy_m)
        self._rotor_yaw = np.ascontiguousarray(airframe.rotor_yaw_sign)
        self.working = np.ones(n, dtype=bool)
        self.thrust_scale = np.ones(n)
        self.power_scale = np.ones(n)
        self.jammed = np.zeros(n)
        # sum over GNC steps of each rotor's thrust under the GNC's motor model (N), step count
        # last: the fault detector's input (uascma.hifi.diagnosis.faults resets it every filter
        # step)
        self.thrust_model_acc = np.zeros(n + 1)
        self._mixer, yaw_free = airframe.mixer(self.working)
        self._cg = self.gains.vector(yaw_free)
        self.wind = (np.zeros((2, 3)) if wind_m_s is None else np.ascontiguousarray(wind_m_s,
                                                                                      dtype=float))
        self.wind_dt_s = wind_dt_s
        self.wind_mean_m_s = (np.zeros(3) if wind_mean_m_s is None
                              else np.asarray(wind_mean_m_s, dtype=float))
        hm = heightmap or HeightMap.empty()
        self.heightmap = hm
        self._hmap = np.ascontiguousarray(hm.heights_m, dtype=float)
        self.t_s = 0.0
        self._step = 0  # GNC steps since take-off; t_s = _step / gnc_rate_hz
        self.x = np.zeros(13 + n)
        p0 = plan.samples[0]
        self.x[0:3] = p0[0:3]
        yaw = p0[9]
        self.x[6] = math.cos(yaw / 2)
        self.x[9] = math.sin(yaw / 2)
        self.x[13:] = airframe.hover_rotor_speed()
        self._integ = np.zeros(3 + n)  # position-error integral, modelled rotor speeds
        self._integ[3:] = self.x[13:]
        self.plans: list[Trajectory] = []
        self.events: list[tuple[float, str]] = []
        self._terminated = False
        self.t_eod_s = float("nan")
        self.t_remaining_s = float("nan")
        self.reachability_margin = float("nan")
        self.set_plan(plan)

    # ---- seams for faults, reconfiguration and contingency management ----
    def set_plan(self, plan: Trajectory) -> None:
        """Fly ``plan`` from now on (plan time 0 = the current time).

        The position loop's integral (steady drag and wind) is kept across the swap.
        """
        if plan.samples.ndim != 2 or plan.samples.shape[1] != 10 or plan.samples.shape[0] < 2:
            raise ValueError("plan samples must have shape (K >= 2, 10)")
        self.plan = plan
        self.plan_t0_s = self.t_s
        self._ref = np.ascontiguousarray(plan.samples, dtype=float)
        self.plans.append(plan)
        self._update_predicted_load()
        if len(self.plans) > 1:
            self.events.append((self.t_s, f"plan switched to {plan.kind}"))

    def set_working_rotors(self, working: np.ndarray) -> None:
        """Reconfigure the allocation to the rotors with ``working[i]`` True (others get 0)."""
        w = np.asarray(working, dtype=bool).copy()
        self._mixer, yaw_free = self.airframe.mixer(w)
        self.working = w
        self._cg = self.gains.vector(yaw_free)
        self._update_predicted_load()
        off = [i + 1 for i in range(len(w)) if not w[i]]
        self.events.append((self.t_s, f"allocation over working rotors; off: {off}"))

    def set_rotor_health(self, thrust_scale: np.ndarray | None = None,
                         jammed: np.ndarray | None = None,
                         power_scale: np.ndarray | None = None) -> None:
        """Per-rotor health: thrust scale (0..1), jam (True: rotor seized, no thrust), power scale
        (>= 1: extra shaft power for the same speed, e.g. bearing friction)."""
        n = self.airframe.n_rotors

        def per_rotor(a: np.ndarray, name: str) -> np.ndarray:
            out = np.asarray(a, dtype=float).copy()
            if out.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {out.shape}")
            return out

        if thrust_scale is not None:
            self.thrust_scale = per_rotor(thrust_scale, "thrust_scale")
        if jammed is not None:
            self.jammed = per_rotor(jammed, "jammed")
        if power_scale is not None:
            self.power_scale = per_rotor(power_scale, "power_scale")

    def terminate(self, reason: str = "flight termination commanded") -> None:
        """End the flight at the next chunk boundary with status TERMINATED."""
        self._terminated = True
        self.events.append((self.t_s, reason))

    # ---- queries ----
    @property
    def position_m(self) -> np.ndarray:
        """Position (3,) m ENU."""
        return self.x[0:3].copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Velocity (3,) m/s ENU."""
        return self.x[3:6].copy()

    @property
    def rotor_speeds_rad_s(self) -> np.ndarray:
        """Rotor speeds (n,) rad/s."""
        return self.x[13:].copy()

    @property
    def plan_time_s(self) -> float:
        """Time since the current plan started (s)."""
        return self.t_s - self.plan_t0_s

    @property
    def compiled(self) -> bool:
        """True when the flight runs the compiled kernels, False for the plain-Python ones
        (``FlightSim(compiled=False)``)."""
        return self._compiled

    @property
    def gnc_step(self) -> int:
        """GNC steps flown since take-off (``t_s = gnc_step * dt_s``)."""
        return self._step

    def set_gnc_step(self, step: int) -> None:
        """Set the GNC step count and the time after a loop outside this class (the compiled
        fault layer, :mod:`uascma.hifi.diagnosis.loop`) flew the vehicle to ``step``."""
        self._step = int(step)
        self.t_s = self._step * self.dt_s

    @property
    def terminated(self) -> bool:
        """True once :meth:`terminate` was called."""
        return self._terminated

    def loop_arrays(self) -> FlightLoopArrays:
        """The controller's and the world's arrays the compiled flight loop works on, as they
        are now (a plan switch or a reconfiguration replaces some: ask again after one). The
        arrays are the flight's own, not copies: the loop advances ``integ`` in place."""
        return FlightLoopArrays(self._integ, self._vp, self._cg, self._rotor_xy,
                                self._rotor_yaw, self._mixer, self._ref, self._hmap,
                                self._load_1hz)

    def motor_currents_a(self) -> np.ndarray:
        """Per-motor current (n,) A drawn from the battery bus: shaft power / efficiency /
        voltage."""
        vp = self._vp
        w = self.x[13:]
        p = self.power_scale * vp[K.VP_KP] * w**3 / vp[K.VP_ETA]
        v = max(float(self.battery.out[K.BO_V]), 1e-6)
        return p / v

    def commanded_thrusts_n(self) -> np.ndarray:
        """The rotor thrusts (n,) N the GNC commands at the current state: the control law,
        rotor-speed feedback and allocation of the flight loop, evaluated on a copy of the
        controller state (nothing of the flight changes)."""
        f = np.zeros(self.airframe.n_rotors)
        gnc = Gnc(vp=self._vp, cg=self._cg, mixer=self._mixer, working=self.working.astype(float),
                  rotor_xy=self._rotor_xy, rotor_yaw=self._rotor_yaw)
        self._k.commanded_thrusts(self.x, self._integ, self._ref, self.plan.dt_s,
                                  self.plan_time_s, self.dt_s, gnc, f)
        return f

    def predicted_load_w(self) -> np.ndarray:
        """Predicted battery power (W) each second for the rest of the current plan."""
        k = int(max(self.plan_time_s, 0.0))
        rest = self._load_1hz[min(k, len(self._load_1hz) - 1):]
        return rest

    def _update_predicted_load(self) -> None:
        af = self.airframe
        nw = int(self.working.sum())
        thrust = self.plan.rotor_thrust_profile_n(af.mass_kg, af.gravity_m_s2,
                                                  af.drag_coefficient_kg_per_m, self.wind_mean_m_s)
        p = af.rotor_power_w(thrust / nw) * nw / af.motor_esc_efficiency + af.avionics_power_w
        per_s = max(round(1.0 / self.plan.dt_s), 1)
        m = math.ceil(len(p) / per_s)
        pad = np.full(m * per_s, p[-1])
        pad[: len(p)] = p
        self._load_1hz = pad.reshape(m, per_s).mean(axis=1)

    def update_eod(self) -> None:
        """Recompute t_EOD, the remaining plan time and RM = 1 - t_remaining / t_EOD (Eq. 2)."""
        st = self.settings
        self.t_eod_s = self.battery.time_to_eod_s(self.predicted_load_w(), 1.0, st.eod_step_s,
                                                  st.eod_horizon_s, kernels=self._k)
        self.t_remaining_s = max(self.plan.duration_s - self.plan_time_s, 0.0)
        self.reachability_margin = reachability_margin(self.t_remaining_s, self.t_eod_s)

    # ---- the loop ----
    def run(self, max_time_s: float | None = None) -> FlightRecord:
        """Fly until the plan is flown, a failure, termination, or ``max_time_s``."""
        flight = self.steps(max_time_s)
        while True:
            try:
                next(flight)
            except StopIteration as done:
                return done.value

    def steps(self, max_time_s: float | None = None) -> Generator[float, None, FlightRecord]:
        """The flight of :meth:`run` as a generator that pauses at every chunk boundary.

        It yields the time ``t_s`` (s) after the EOD update and the hooks of that instant, before
        the next chunk is flown, so a caller can act on the sim between two chunks the way a hook
        does (the 1 Hz CMA of :class:`uascma.envs.CMAHighFidelityEnv` takes its action there);
        a :meth:`terminate` then ends the flight before the next chunk, as from a hook. The
        generator's return value (``StopIteration.value``) is the :class:`FlightRecord`;
        ``run`` is this generator driven to its end with nothing done at the pauses. The
        record's ``wall_s`` includes the time the caller spends between pauses.
        """
        wall0 = time.perf_counter()
        layer = None
        for h in self.hooks:
            make = getattr(h, "compiled_layer", None)
            if make is not None:
                layer = make(self)
                break
        if layer is not None:
            # the fault monitor inside the compiled loop (uascma.hifi.diagnosis.loop)
            status, exit_status, reason, log, stats, seconds = yield from layer.steps(max_time_s)
            return self._finish(wall0, status, exit_status, reason, log, stats, seconds,
                                max_time_s)
        return (yield from self._steps_reference(wall0, max_time_s))

    def _steps_reference(self, wall0: float, max_time_s: float | None
                         ) -> Generator[float, None, FlightRecord]:
        """The loop of :meth:`steps` with every hook called from Python between chunks: the
        reference path of the compiled fault layer, and the only path for the plain-Python
        kernels and for flights without a compiled-capable monitor."""
        st = self.settings
        n = self.airframe.n_rotors
        steps_per_log = max(round(st.gnc_rate_hz / st.log_rate_hz), 1)
        eod_steps = max(round(st.gnc_rate_hz / st.eod_rate_hz), 1)
        hook_steps = [max(round(h.period_s * st.gnc_rate_hz), 1) for h in self.hooks]
        # chunks end at every instant some hook or the EOD update is due
        chunk_steps = math.gcd(eod_steps, *hook_steps)
        limit = max_time_s if max_time_s is not None else (
            self.plan.duration_s + st.time_limit_margin_s)
        cap_rows = int((limit + 10.0) * st.log_rate_hz * 3) + 16
        log = new_log(cap_rows, K.LG_W + n)
        seconds: list[list[float]] = []
        stats = np.zeros(6)
        stats[3] = np.inf
        status = K.ST_RUNNING
        exit_status = ExitStatus.RUNNING
        reason = ""
        self.update_eod()
        seconds.append(self.second_row())
        while True:
            t_limit = (max_time_s if max_time_s is not None
                       else self.plan_t0_s + self.plan.duration_s + st.time_limit_margin_s)
            if self.t_s >= t_limit - 1e-9:
                if max_time_s is not None:
                    exit_status, reason = ExitStatus.RUNNING, "time limit of the run reached"
                else:
                    exit_status = ExitStatus.FAILED_UNSTABLE
                    reason = "plan not flown to its end within its duration plus margin"
                break
            if int(stats[1]) + chunk_steps // steps_per_log + 2 >= log.shape[0]:
                log = np.vstack([log, np.zeros_like(log)])
            status = self._k.run_chunk(
                self.loop_record(log, steps_per_log, stats), self._step, chunk_steps,
                int(stats[1]))
            self._step = int(stats[2])
            step = self._step
            self.t_s = step * self.dt_s
            end = self._kernel_exit(status, stats)
            if end is not None:
                exit_status, reason = end
                self.events.append((self.t_s, reason))
                break
            if step % eod_steps == 0:
                self.update_eod()
                seconds.append(self.second_row())
            for h, hs in zip(self.hooks, hook_steps, strict=True):
                if step % hs == 0:
                    h(self, self.t_s)
            yield self.t_s
            if self._terminated:
                exit_status, reason = ExitStatus.TERMINATED, "flight termination commanded"
                break
        wall = time.perf_counter() - wall0
        if len(seconds) == 0 or seconds[-1][0] != self.t_s:
            seconds.append(self.second_row())
        return self._record(wall, exit_status, reason, log, stats, np.asarray(seconds,
                                                                               dtype=float))

    def loop_record(self, log: np.ndarray, log_every: int, stats: np.ndarray) -> Loop:
        """The closed loop's arrays and settings as the kernels take them (a
        :class:`uascma.hifi.records.Loop`): this flight's own arrays, updated in place by the
        kernel, with the log ``log`` (a row every ``log_every`` steps) and ``stats``."""
        st = self.settings
        return Loop(
            x=self.x, integ=self._integ, dt=self.dt_s, vp=self._vp, cg=self._cg,
            rotor_xy=self._rotor_xy, rotor_yaw=self._rotor_yaw, mixer=self._mixer,
            working=self.working.astype(float), thrust_scale=self.thrust_scale,
            power_scale=self.power_scale, jammed=self.jammed, ref=self._ref,
            ref_dt=self.plan.dt_s, ref_t0=self.plan_t0_s, wind=self.wind,
            wind_dt=self.wind_dt_s, bp=self.battery.params, bs=self.battery.state,
            bo=self.battery.out, hmap=self._hmap, hmap_x0=self.heightmap.x0_m,
            hmap_y0=self.heightmap.y0_m, hmap_res=self.heightmap.res_m,
            err_max_m=st.unstable_error_m, done_tol_m=st.complete_tolerance_m, log=log,
            log_every=log_every, stats=stats, thrust_acc=self.thrust_model_acc)

    def _kernel_exit(self, status: int, stats: np.ndarray) -> tuple[ExitStatus, str] | None:
        """How the flight ends after the kernel returned ``status`` (``None``: it flies on).

        The kernel ends a flight whose vehicle state diverged (ST_NAN: failed-unstable); any
        other non-finite number is an error, never a flight flown or completed.
        """
        bad = _non_finite(self, stats) if status in (K.ST_RUNNING, K.ST_COMPLETED) else None
        if bad is not None:
            return ExitStatus.ERROR_NON_FINITE, f"non-finite value in the simulation ({bad})"
        if status == K.ST_RUNNING:
            return None
        if status == K.ST_COMPLETED:
            return ((ExitStatus.COMPLETED if self.plan.kind == "delivery" else ExitStatus.LANDED),
                    f"{self.plan.kind} plan flown to its end")
        return _STATUS[status]

    def _finish(self, wall0: float, status: int, exit_status: str | None, reason: str | None,
                log: np.ndarray, stats: np.ndarray, seconds: np.ndarray,
                max_time_s: float | None) -> FlightRecord:
        """The record of a flight the compiled fault layer flew (the same exits as
        :meth:`_steps_reference`)."""
        # as in the reference path (the compiled loop carries a NaN to the end of the flight)
        end = self._kernel_exit(status, stats) if exit_status != "terminated" else None
        if end is not None:
            es, why = end
            self.events.append((self.t_s, why))
        elif exit_status == "terminated":
            es, why = ExitStatus.TERMINATED, reason or ""
        elif max_time_s is not None:
            es, why = ExitStatus.RUNNING, "time limit of the run reached"
        else:
            es = ExitStatus.FAILED_UNSTABLE
            why = "plan not flown to its end within its duration plus margin"
        wall = time.perf_counter() - wall0
        if seconds[-1, 0] != self.t_s:
            seconds = np.vstack([seconds, np.asarray([self.second_row()], dtype=float)])
        return self._record(wall, es, why, log, stats, seconds)

    def _record(self, wall: float, exit_status: ExitStatus, reason: str, log: np.ndarray,
                stats: np.ndarray, seconds: np.ndarray) -> FlightRecord:
        n = self.airframe.n_rotors
        return FlightRecord(
            exit_status=exit_status,
            reason=reason,
            flight_time_s=self.t_s,
            distance_m=float(stats[4]),
            energy_wh=self.battery.energy_drawn_j / 3600.0,
            min_voltage_v=(float(stats[3]) if np.isfinite(stats[3])
                           else float(self.battery.out[K.BO_VF])),
            max_tracking_error_m=float(stats[0]),
            final_soc=self.battery.soc,
            wall_s=wall,
            n_rotors=n,
            log=log[: int(stats[1])].copy(),
            seconds=seconds,
            events=list(self.events),
            plans=list(self.plans),
        )

    def second_row(self) -> list[float]:
        """The row of :attr:`FlightRecord.seconds` for the current instant."""
        bo = self.battery.out
        return [self.t_s, self.t_eod_s, self.t_remaining_s, self.reachability_margin,
                float(bo[K.BO_V]), float(bo[K.BO_I]), self.battery.soc, float(self.working.sum())]
