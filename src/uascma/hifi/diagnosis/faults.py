"""Faults in a high-fidelity flight: config (``configs/faults.toml``) and the flight hook.

:func:`load_fault_config` validates the file (one :class:`uascma.errors.ConfigError` naming the
file and the dotted key). :class:`FaultMonitor` does, at the IMM rate (20 Hz), inside the
compiled flight loop (:mod:`uascma.hifi.diagnosis.loop`; on the reference path, as a
:class:`uascma.hifi.vehicle.flight.Hook` between chunks of the compiled loop):

1. grows the spall of the faulty motor at its actual load (:mod:`uascma.hifi.vehicle.motor`),
   raises its
   shaft power with the friction of the spall, and seizes it (``set_rotor_health(jammed=...)``)
   when the spall reaches the threshold;
2. steps the IMM (:mod:`uascma.hifi.diagnosis.imm`) on simulated GNSS / AHRS / gyro measurements
   and the
   rotor thrusts the GNC's motor model expects; on the first failure declaration it
   reconfigures the allocation to the quadrotor without the failed rotor and its opposite
   (``set_working_rotors``);
3. injects the optional sudden low-voltage event (:mod:`uascma.hifi.vehicle.degradation`);
4. every decision epoch (1 s) computes t_RUL under the predicted load of the plan being flown,
   the motor margin, and hands the epoch's physics (:class:`uascma.hifi.diagnosis.epochs.Epoch`)
   to its observer, if it has one (the decision layer's abstraction to the MDP state and
   observation, :class:`uascma.cma.abstraction.Abstraction`, attached by the caller); in the
   ``estimated`` observation mode (docs/observations.md) the epoch also carries what the
   flight's own estimators say (:class:`uascma.hifi.diagnosis.estimators.EpochEstimate`).

Randomness: the monitor takes named streams (:mod:`uascma.streams`) of its seed (a flight's
``monitor`` stream, :func:`uascma.hifi.mission.flight_stream`): ``sensors`` (the sensor noise),
``observations`` (the observer's, :attr:`FaultMonitor.observation_seed`), ``estimators`` (the
``estimated`` mode's readings) and ``bearing`` (:func:`bearing_seed`), so changing ``P_o`` or
the observation mode changes no physics. With the random spall process (``[spall] process =
"random"``) the monitor draws its bearing (:func:`draw_bearing`: Paris C and seizure size) from
its ``bearing`` stream: the same flight seed gives the same bearing whatever else is drawn
(common random numbers across the policies of a campaign run), and the prognosis never reads the
drawn numbers (:func:`prognosis_of`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np

from uascma import schema
from uascma.configio import packaged_config_path, read_checked
from uascma.errors import ConfigError
from uascma.hifi.diagnosis import prognosis as PG
from uascma.hifi.diagnosis.epochs import Epoch, EpochObserver
from uascma.hifi.diagnosis.estimators import FlightEstimators, SensorParams
from uascma.hifi.diagnosis.imm import (
    IMM,
    ImmParams,
    RotorFailureModel,
    SensorNoise,
    measure,
)
from uascma.hifi.diagnosis.imm import initial_state as imm_initial_state
from uascma.hifi.diagnosis.loop import CompiledFaultLayer
from uascma.hifi.vehicle import kernel_paths
from uascma.hifi.vehicle.degradation import LowVoltageEvent
from uascma.hifi.vehicle.motor import BearingParams, BearingSpallModel, SpallFault, motor_margin
from uascma.io import save_csv
from uascma.names import (
    OBSERVATION_MODES,  # ``[abstraction] observation``
    SPALL_PROCESSES,  # ``[spall] process``
)
from uascma.streams import Stream


def default_fault_config_path() -> Path:
    """Path of the packaged fault config."""
    return packaged_config_path("faults.toml")


@dataclass(frozen=True)
class SpallSettings:
    """``[spall]``: probability of a spall in a flight, onset window, friction of the spall, and
    how it grows to the jam (the numbers live in ``configs/faults.toml``).

    ``process``: ``deterministic`` (``[bearing]``'s Paris C to its fixed threshold) or
    ``random`` (per bearing, C ~ log-normal with median ``random_paris_c_median`` and ln-sigma
    ``[bearing] paris_c_log_sigma``; seizure size ``initial_spall_m`` + Weibull(shape
    ``seizure_weibull_shape``) with median ``seizure_median_spall_m``; the prognosis takes the
    ``prognosis_quantile`` of the seizure size given the present size, at the median C)."""

    probability_per_flight: float
    onset_min_fraction: float
    onset_max_fraction: float
    friction_power_at_threshold: float
    process: str
    random_paris_c_median: float
    seizure_median_spall_m: float
    seizure_weibull_shape: float
    prognosis_quantile: float


@dataclass(frozen=True)
class LowVoltageSettings:
    """``[low_voltage_event]`` (the numbers live in ``configs/faults.toml``)."""

    enabled: bool
    time_s: float
    pack: int
    resistance_scale: float
    onset_min_fraction: float
    onset_max_fraction: float


@dataclass(frozen=True)
class FaultConfig:
    """A validated fault config."""

    path: str
    spall: SpallSettings
    bearing: BearingParams
    imm: ImmParams
    low_voltage: LowVoltageSettings
    abstraction_rate_hz: float
    p_obs: float
    sensors: SensorParams
    observation: str


def _n(doc: str, unit: str, lo: float, hi: float) -> schema.Num:
    return schema.Num(doc=doc, unit=unit, ge=lo, le=hi)


def _p(doc: str) -> schema.Num:
    return schema.Prob(doc=doc)


#: Measurement noise keys of ``[imm]`` (fields of :class:`SensorNoise`).
NOISE_FIELDS: dict[str, schema.Field] = {
    "position_xy_m": _n("GNSS horizontal white noise (standard deviation)", "m", 1e-6, 100.0),
    "position_z_m": _n("GNSS vertical white noise", "m", 1e-6, 100.0),
    "attitude_rp_rad": _n("AHRS roll/pitch noise", "rad", 1e-6, 1.0),
    "attitude_yaw_rad": _n("AHRS heading noise", "rad", 1e-6, 3.0),
    "gyro_rad_s": _n("gyroscope noise", "rad/s", 1e-7, 10.0),
}

#: ``[sensors]`` keys (fields of :class:`uascma.hifi.diagnosis.estimators.SensorParams`).
SENSOR_FIELDS: dict[str, schema.Field] = {
    "current_noise_a": _n("bus current sensor noise (standard deviation)", "A", 0.0, 100.0),
    "voltage_noise_v": _n("bus voltage sensor noise", "V", 0.0, 10.0),
    "accel_noise_density_ug_rthz": _n("accelerometer noise density", "ug/sqrt(Hz)", 0.0, 1e5),
    "vibration_band_hz": _n("band around the bearing defect frequency", "Hz", 1e-3, 1e5),
    "vibration_background_m_s2": _n("frame vibration inside that band (rms)", "m/s^2", 0.0,
                                    1e3),
    "defect_accel_m_s2_per_mm": _n("defect-band amplitude per mm of spall", "m/s^2/mm", 1e-6,
                                   1e6),
    "spall_false_alarm_rate": _n("false-alarm probability of the spall indicator per epoch",
                                 "-", 1e-9, 0.5),
    "soc_initial_sigma": _n("spread of the SoC filter's initial estimate", "-", 1e-6, 0.5),
    "soc_model_sigma_per_s": _n("SoC filter process noise", "1/sqrt(s)", 0.0, 1.0),
    "rul_samples": schema.Int(doc="Paris-law RUL samples per epoch once a spall is detected",
                              unit="-", ge=1, le=100000),
    "rul_quantile": _n("quantile of the RUL samples taken as the estimate", "-", 0.0, 1.0),
    "sensor_quality": _n("divides every noise level above", "-", 1e-3, 1e3),
}

#: The schema of ``faults.toml`` (every key required; sources in the packaged file's comments).
SCHEMA = schema.Table(fields={
    "spall": schema.Table(fields={
        "probability_per_flight": _p("P(a bearing spall occurs in a flight)"),
        "onset_min_fraction": _n("earliest onset, fraction of the plan's duration", "-", 0.0,
                                 1.0),
        "onset_max_fraction": _n("latest onset (>= onset_min_fraction)", "-", 0.0, 1.0),
        "friction_power_at_threshold": _n("shaft power added by the spall at the jam size, "
                                          "fraction", "-", 0.0, 10.0),
        "process": schema.Str(doc="how the spall grows to the jam: deterministic ([bearing]'s "
                              "C to its threshold) or random (C and seizure size drawn per "
                              "bearing)", choices=SPALL_PROCESSES),
        "random_paris_c_median": _n("random process: median Paris C of the bearings",
                                    "(m/cycle)/(MPa sqrt m)^m", 1e-30, 1.0),
        "seizure_median_spall_m": _n("random process: median spall size at which a bearing "
                                     "seizes (> bearing.initial_spall_m)", "m", 1e-9, 1.0),
        "seizure_weibull_shape": _n("random process: Weibull shape of the seizure size beyond "
                                    "the onset size", "-", 0.1, 20.0),
        "prognosis_quantile": schema.Num(doc="random process: quantile of the seizure size "
                                         "(given the present size) the prognosis predicts",
                                         unit="-", gt=0.0, lt=1.0),
    }),
    "bearing": schema.Table(fields={
        "paris_c": _n("Paris' C", "(m/cycle)/(MPa sqrt m)^m", 1e-30, 1.0),
        "paris_m": _n("Paris' exponent m", "-", 0.5, 10.0),
        "paris_c_log_sigma": _n("standard deviation of ln C", "-", 0.0, 5.0),
        "geometry_factor": _n("Y of the surface defect", "-", 1e-3, 10.0),
        "stress_ref_mpa": _n("contact-stress range at load_ref_n", "MPa", 1.0, 1e5),
        "load_ref_n": _n("rotor thrust of the reference stress", "N", 1e-6, 1e5),
        "n_balls": schema.Int(doc="balls of the bearing", unit="-", ge=1, le=100),
        "ball_to_pitch_ratio": _n("ball to pitch diameter d/D", "-", 0.0, 0.99),
        "contact_angle_deg": _n("contact angle", "deg", 0.0, 90.0),
        "initial_spall_m": _n("spall size at onset", "m", 1e-9, 1.0),
        "threshold_spall_m": _n("spall size at which the motor seizes (> initial_spall_m)", "m",
                                1e-9, 1.0),
        "healthy_rul_s": _n("t_RUL of a healthy motor", "s", 1.0, 1e12),
    }),
    "imm": schema.Table(fields={
        "rate_hz": _n("filter rate", "Hz", 0.5, 200.0),
        "p_nominal_stay": _p("mode transition nominal -> nominal"),
        "p_nominal_to_failure": _p("mode transition nominal -> each failure"),
        "p_failure_stay": _p("mode transition failure -> same failure"),
        "p_failure_to_failure": _p("mode transition failure -> each other failure"),
        "accel_noise_m_s2": _n("process noise, white acceleration", "m/s^2", 1e-6, 1e3),
        "angular_accel_noise_rad_s2": _n("process noise, white angular acceleration",
                                         "rad/s^2", 1e-6, 1e4),
        "euler_noise_rad_s": _n("process noise on the attitude kinematics", "rad/s", 0.0, 10.0),
        "confirm_steps": schema.Int(doc="consecutive failure MAP steps that declare a jam",
                                    unit="-", ge=1, le=100),
        **NOISE_FIELDS,
    }),
    "low_voltage_event": schema.Table(fields={
        "enabled": schema.Bool(doc="inject the sudden low-voltage event"),
        "time_s": _n("when it happens", "s", 0.0, 1e6),
        "pack": schema.Int(doc="which pack (1-based)", unit="-", ge=1, le=16),
        "resistance_scale": _n("factor on the pack's internal resistance", "-", 1.0, 1e4),
        "onset_min_fraction": _n("earliest sampled event, fraction of the plan's duration", "-",
                                 0.0, 1.0),
        "onset_max_fraction": _n("latest sampled event (>= onset_min_fraction)", "-", 0.0, 1.0),
    }),
    "abstraction": schema.Table(fields={
        "rate_hz": _n("rate of the MDP abstraction (the decision epoch)", "Hz", 0.01, 10.0),
        "p_obs": schema.PObs(doc="observation accuracy P_o of the logged observations"),
        "observation": schema.Str(doc="what the CMA observes: synthetic (the paper's flips at "
                                  "P_o) or estimated (the flight's estimators, [sensors])",
                                  choices=OBSERVATION_MODES),
    }),
    "sensors": schema.Table(doc="the estimated observation mode's sensors and estimators "
                            "(uascma.hifi.diagnosis.estimators)", fields=SENSOR_FIELDS),
})


def load_fault_config(path: str | Path | None = None) -> FaultConfig:
    """Load and validate a fault config (default: the packaged ``configs/faults.toml``).

    Raises:
        ConfigError: naming the file and the dotted key (:mod:`uascma.schema`).
    """
    p, data = read_checked(path, default_fault_config_path(), partial(schema.check, SCHEMA))
    ps = str(p)
    spall = SpallSettings(**data["spall"])
    if spall.onset_max_fraction < spall.onset_min_fraction:
        raise ConfigError("must be at least onset_min_fraction", key="spall.onset_max_fraction",
                          path=ps)
    be = data["bearing"]
    be["contact_angle_rad"] = math.radians(be.pop("contact_angle_deg"))
    bearing = BearingParams(**be)
    if bearing.threshold_spall_m <= bearing.initial_spall_m:
        raise ConfigError("must exceed initial_spall_m", key="bearing.threshold_spall_m", path=ps)
    if spall.seizure_median_spall_m <= bearing.initial_spall_m:
        raise ConfigError("must exceed bearing.initial_spall_m", key="spall.seizure_median_spall_m",
                          path=ps)
    im = data["imm"]
    noise = SensorNoise(**{k: im.pop(k) for k in NOISE_FIELDS})
    imm = ImmParams(noise=noise, **im)
    if imm.p_nominal_stay + imm.p_nominal_to_failure <= 0.0:
        raise ConfigError("the nominal row of the mode-transition matrix is all zero",
                          key="imm.p_nominal_stay", path=ps)
    low = LowVoltageSettings(**data["low_voltage_event"])
    if low.onset_max_fraction < low.onset_min_fraction:
        raise ConfigError("must be at least onset_min_fraction",
                          key="low_voltage_event.onset_max_fraction", path=ps)
    at = data["abstraction"]
    return FaultConfig(path=ps, spall=spall, bearing=bearing, imm=imm, low_voltage=low,
                       abstraction_rate_hz=at["rate_hz"], p_obs=at["p_obs"],
                       sensors=SensorParams(**data["sensors"]), observation=at["observation"])


def with_spall_process(cfg: FaultConfig, process: str | None) -> FaultConfig:
    """``cfg`` with ``[spall] process`` set to ``process`` (None: ``cfg`` as it is); a campaign
    spec's ``[hifi] spall_process`` goes through here."""
    if process is None or process == cfg.spall.process:
        return cfg
    if process not in SPALL_PROCESSES:
        raise ValueError(f"spall process must be one of {', '.join(SPALL_PROCESSES)}, not "
                         f"{process!r}")
    return replace(cfg, spall=replace(cfg.spall, process=process))


@dataclass(frozen=True)
class BearingDraw:
    """The bearing of one flight's spalled motor under the random spall process: its Paris C
    and the spall size (m) at which it seizes (:func:`draw_bearing`)."""

    paris_c: float
    seizure_spall_m: float


def seizure_scale_m(cfg: FaultConfig) -> float:
    """Weibull scale (m) of the seizure size beyond the onset size that puts its median at
    ``[spall] seizure_median_spall_m``: ``(median - a0) / ln(2)^(1/k)``."""
    sp = cfg.spall
    return ((sp.seizure_median_spall_m - cfg.bearing.initial_spall_m)
            / math.log(2.0) ** (1.0 / sp.seizure_weibull_shape))


def draw_bearing(cfg: FaultConfig, rng: np.random.Generator) -> BearingDraw:
    """A bearing of the random spall process from ``rng``: ``ln C ~ N(ln
    random_paris_c_median, paris_c_log_sigma^2)`` (``rng.standard_normal()``), then the seizure
    size ``a0 + scale (-ln(1 - U))^(1/k)``, U uniform (``rng.random()``): two draws, in this
    order."""
    sp = cfg.spall
    z = float(rng.standard_normal())
    u = float(rng.random())
    c = sp.random_paris_c_median * math.exp(cfg.bearing.paris_c_log_sigma * z)
    size = cfg.bearing.initial_spall_m + seizure_scale_m(cfg) * (-math.log1p(-u)) ** (
        1.0 / sp.seizure_weibull_shape)
    return BearingDraw(c, size)


def monitor_stream(seed: int | Stream) -> Stream:
    """The stream a monitor of ``seed`` names its streams under: ``seed`` itself when it is a
    :class:`~uascma.streams.Stream`, the root stream of an int."""
    return seed if isinstance(seed, Stream) else Stream(int(seed))


def bearing_seed(seed: int | Stream) -> Stream:
    """The stream of the bearing draw of a flight whose monitor has ``seed``: its ``bearing``
    stream."""
    return monitor_stream(seed).child("bearing")


def motor_bearing(cfg: FaultConfig, draw: BearingDraw | None) -> BearingParams:
    """The bearing in the motor: ``[bearing]`` (the deterministic process, ``draw`` None) or
    ``[bearing]`` with the drawn Paris C and seizure size (its ``threshold_spall_m``)."""
    if draw is None:
        return cfg.bearing
    return replace(cfg.bearing, paris_c=draw.paris_c, threshold_spall_m=draw.seizure_spall_m)


def prognosis_of(cfg: FaultConfig) -> tuple[float, float, float, float] | None:
    """What the random process's prognosis knows, ``(median C, seizure scale, shape,
    quantile)`` (the ``prognosis`` of :func:`uascma.hifi.diagnosis.prognosis.bearing_vector`),
    or None for the deterministic process (the prognosis knows the bearing)."""
    sp = cfg.spall
    if sp.process != "random":
        return None
    return (sp.random_paris_c_median, seizure_scale_m(cfg), sp.seizure_weibull_shape,
            sp.prognosis_quantile)


def prognosis_bearing(cfg: FaultConfig, spall_m: float | None = None) -> BearingParams:
    """The bearing the prognosis believes in when the spall has size ``spall_m``: ``[bearing]``
    (deterministic process), or the random process's median C with the seizure size at
    ``prognosis_quantile`` given ``spall_m`` (None: at onset, the unconditional quantile)."""
    pg = prognosis_of(cfg)
    if pg is None:
        return cfg.bearing
    c, scale, shape, q = pg
    a0 = cfg.bearing.initial_spall_m
    a = a0 if spall_m is None else spall_m
    size = PG.seizure_size_quantile.py_func(a, a0, scale, shape, -math.log1p(-q))
    return replace(cfg.bearing, paris_c=c, threshold_spall_m=size)


def hover_rotor_load(airframe) -> tuple[np.ndarray, np.ndarray]:
    """One rotor's (speed rad/s, thrust N) in hover on all rotors, as a one-second load profile
    (the last value holds): thrust ``m g / n``, speed ``sqrt(thrust / kt)``."""
    f = airframe.mass_kg * airframe.gravity_m_s2 / airframe.n_rotors
    return np.array([math.sqrt(f / airframe.kt)]), np.array([f])


def spall_to_jam_s(cfg: FaultConfig, draw: BearingDraw | None, speed_rad_s: np.ndarray,
                   thrust_n: np.ndarray, dt_s: float = 1.0) -> float:
    """Time (s) from the spall's onset to the jam of the bearing ``draw`` (None: the
    deterministic bearing) under a rotor load given every ``dt_s`` (the last value holds),
    without flying: the motor's Paris law from ``initial_spall_m`` to its seizure size
    (:meth:`uascma.hifi.vehicle.motor.BearingSpallModel.time_of_event`, no horizon)."""
    p = motor_bearing(cfg, draw)
    return BearingSpallModel(p).time_of_event(p.initial_spall_m, speed_rad_s, thrust_n, dt_s,
                                              horizon_s=math.inf)


@cache
def default_fault_config() -> FaultConfig:
    """The packaged ``configs/faults.toml``, loaded once: the defaults of code that is given no
    fault, bearing or filter settings (the numbers live only in that file)."""
    return load_fault_config()


@dataclass(frozen=True)
class FaultPlan:
    """What happens in one flight: a spall (0-based rotor, onset time) or none, and whether a
    sudden low-voltage event is injected. ``bearing``: the spalled bearing under the random
    spall process (None: the monitor draws it from its seed, :func:`bearing_seed`)."""

    spall_rotor: int | None = None
    spall_onset_s: float | None = None
    low_voltage: LowVoltageEvent | None = None
    bearing: BearingDraw | None = None

    @staticmethod
    def draw(cfg: FaultConfig, plan_duration_s: float, n_rotors: int,
             rng: np.random.Generator, *, probability: float | None = None,
             onset_fraction: tuple[float, float] | None = None) -> FaultPlan:
        """The random fault draw, the one of ``uascma fly --random-faults`` and of a campaign's
        scenarios (:func:`uascma.cma.scenarios.draw_scenario`): a spall with ``probability``, at
        a time uniform in ``onset_fraction`` of the plan's duration, on a uniformly chosen rotor
        (0-based). Both default to the fault config's ``[spall]`` (``probability_per_flight``,
        ``onset_min_fraction``, ``onset_max_fraction``); a campaign spec overrides them.

        Three draws in this order whether or not a spall occurs (``rng.random()``,
        ``rng.uniform``, ``rng.integers``), so that what the caller draws next does not depend
        on the outcome."""
        sp = cfg.spall
        p = sp.probability_per_flight if probability is None else probability
        lo, hi = ((sp.onset_min_fraction, sp.onset_max_fraction) if onset_fraction is None
                  else onset_fraction)
        occurs = rng.random() < p
        t = plan_duration_s * rng.uniform(lo, hi)
        rotor = int(rng.integers(n_rotors))
        low = low_voltage_event(cfg)
        if not occurs:
            return FaultPlan(low_voltage=low)
        return FaultPlan(rotor, float(t), low)


def check_vehicle(cfg: FaultConfig, n_packs: int, vehicle: str = "the simulator config") -> None:
    """The keys of a fault config that name a part of the vehicle: ``[low_voltage_event] pack``
    must be one of its ``n_packs`` battery packs (``packs`` of the simulator config
    ``vehicle``); the schema bounds it only by the most packs any config may have.

    Raises:
        ConfigError: naming the key and the allowed range.
    """
    pack = cfg.low_voltage.pack
    if not 1 <= pack <= n_packs:
        raise ConfigError(f"must be an integer in [1, {n_packs}] (the packs of {vehicle}), got "
                          f"{pack}", key="low_voltage_event.pack", path=cfg.path)


def low_voltage_event(cfg: FaultConfig) -> LowVoltageEvent | None:
    """The sudden low-voltage event the config's ``[low_voltage_event]`` injects, or None."""
    lv = cfg.low_voltage
    if not lv.enabled:
        return None
    return LowVoltageEvent(lv.time_s, lv.pack - 1, lv.resistance_scale)


def opposite_rotor(k: int, n_rotors: int) -> int:
    """The rotor opposite rotor ``k`` (0-based) on an even rotor count."""
    return (k + n_rotors // 2) % n_rotors


IMM_COLUMNS_PREFIX = ("t_s", "map_mode")
#: what ``uascma fly --json`` adds to the flight summary (docs/faults.md)
FAULT_SUMMARY_KEYS = ("spall_time_s", "jam_time_s", "jam_detected_s", "detected_rotor")
#: what it adds in the estimated observation mode (docs/observations.md): the mode and sensor
#: quality (the monitor's) and the per-factor accuracy (the observer's, ``EpochObserver.summary``)
ESTIMATED_SUMMARY_KEYS = ("observation", "observation_accuracy", "sensor_quality")
SECOND_FAULT_COLUMNS = ("t_s", "spall_m", "t_rul_s", "motor_margin", "reachability_margin",
                        "t_eod_s")


@dataclass
class FaultMonitor:
    """The fault hook of a flight (see the module docstring). Call :meth:`finish` at the end.

    ``battery_health``: BH of the flight; ``p_obs``: observation accuracy of the flight
    (default the config's; the monitor only carries it for its observer and the summary);
    ``seed``: the flight's ``monitor`` stream (a :class:`~uascma.streams.Stream`) or an int
    (the root stream of that seed), under which the monitor names its streams (the module
    docstring; :attr:`observation_seed` is the observer's); ``observer``: an
    :class:`uascma.hifi.diagnosis.epochs.EpochObserver` that receives every epoch and the end
    (None: nobody; may be set until the flight starts); ``reconfigure``: switch to the
    quadrotor allocation on a declared jam;
    ``imm_input``: the IMM's input, ``motor-model`` (default: the mean over the filter step of
    the thrust each rotor gives if it follows the GNC's motor model, accumulated by the compiled
    loop) or ``command`` (the thrusts commanded at the start of the step, held over it).

    ``monitor_as_hook`` (default False): the monitor runs inside the compiled flight loop
    (:mod:`uascma.hifi.diagnosis.loop`; :meth:`compiled_layer`), which leaves compiled code only
    when Python must act. ``monitor_as_hook=True`` is the **reference path**: the monitor is a
    Python hook the flight calls between 0.05 s compiled chunks (:meth:`__call__`), as before
    the compiled layer; the benchmark times the two and the tests check they agree flight for
    flight. This is a choice of loop structure, not of compiled or interpreted kernels (the
    chunks between the hook's calls run the flight's kernels, compiled unless the flight says
    otherwise: ``FlightSim(compiled=False)``, :mod:`uascma.compiled`). The reference path is
    also what runs with the plain-Python flight kernels and with ``imm_input="command"``.

    ``observation`` (default: the config's ``[abstraction] observation``): ``synthetic``, the
    paper's observations (the observer flips the true state with ``1 - P_o``), or
    ``estimated``: the monitor also runs the flight's estimators
    (:mod:`uascma.hifi.diagnosis.estimators`, docs/observations.md) on their own random stream
    and puts their :class:`~uascma.hifi.diagnosis.estimators.EpochEstimate` in every
    :class:`~uascma.hifi.diagnosis.epochs.Epoch` (``Epoch.estimate``), from which the observer
    reads the observation (:class:`uascma.cma.estimated.EstimatedObservation`). The estimators
    run on the reference path only (``monitor_as_hook`` is forced to True).
    """

    cfg: FaultConfig
    faults: FaultPlan
    battery_health: str = "G"
    p_obs: float | None = None
    seed: int | Stream = 0
    reconfigure: bool = True
    imm_input: str = "motor-model"
    monitor_as_hook: bool = False
    observer: EpochObserver | None = None
    observation: str | None = None
    period_s: float = field(init=False)
    observation_seed: Stream = field(init=False)
    spall: SpallFault | None = field(init=False, default=None)
    bearing_draw: BearingDraw | None = field(init=False, default=None)
    imm: IMM | None = field(init=False, default=None)
    jam_detected_s: float | None = field(init=False, default=None)
    detected_rotor: int | None = field(init=False, default=None)  # 1-based
    imm_log: list[list[float]] = field(init=False, default_factory=list)
    second_log: list[list[float]] = field(init=False, default_factory=list)
    motor_current_log: list[list[float]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.period_s = 1.0 / self.cfg.imm.rate_hz
        ss = monitor_stream(self.seed)
        self.observation_seed = ss.child("observations")
        self._rng_sensor = ss.child("sensors").generator()
        if self.p_obs is None:
            self.p_obs = self.cfg.p_obs
        if self.observation is None:
            self.observation = self.cfg.observation
        if self.observation not in OBSERVATION_MODES:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATION_MODES)}, not "
                             f"{self.observation!r}")
        self.estimators: FlightEstimators | None = None
        if self.observation == "estimated":
            # the estimators know what the prognosis knows (the population's median bearing
            # under the random process), never the drawn one
            self.estimators = FlightEstimators(self.cfg.sensors, prognosis_bearing(self.cfg),
                                               ss.child("estimators").generator())
            self.monitor_as_hook = True  # the estimators run on the reference path only
        if self.faults.spall_rotor is not None:
            assert self.faults.spall_onset_s is not None  # a spalled rotor has its onset
            if self.cfg.spall.process == "random":
                self.bearing_draw = self.faults.bearing or draw_bearing(
                    self.cfg, bearing_seed(ss).generator())
            self.spall = SpallFault(self.faults.spall_rotor, float(self.faults.spall_onset_s),
                                    BearingSpallModel(motor_bearing(self.cfg,
                                                                    self.bearing_draw)))
        self._lv_done = False
        self._u: np.ndarray | None = None
        self._steps_per_epoch = max(round(self.cfg.imm.rate_hz
                                              / self.cfg.abstraction_rate_hz), 1)
        self._n = 0
        self._load_key: tuple | None = None
        self._load: tuple[np.ndarray, np.ndarray] = (np.zeros(1), np.zeros(1))
        self.t_rul_s = self.cfg.bearing.healthy_rul_s
        self.motor_margin = 1.0
        self._layer: CompiledFaultLayer | None = None

    # ---- the hook ----
    def __call__(self, sim, t_s: float) -> None:
        t_s = round(t_s, 9)
        if self.imm is None:
            self._start(sim)
        af = sim.airframe
        dt = self.period_s
        # 1. the spall grows at the faulty rotor's load over the step that just ended
        if self.spall is not None:
            k = self.spall.rotor
            w = float(sim.x[13 + k])
            if self.spall.advance(t_s, dt, w, af.kt * w * w):
                jam = sim.jammed.copy()
                jam[k] = 1.0
                sim.set_rotor_health(jammed=jam)
                sim.events.append((t_s, f"motor {k + 1} seized (spall at threshold)"))
            elif self.spall.active and self.spall.jam_time_s is None:
                ps = sim.power_scale.copy()
                frac = self.spall.spall_m / self.spall.model.params.threshold_spall_m
                ps[k] = 1.0 + self.cfg.spall.friction_power_at_threshold * frac
                sim.set_rotor_health(power_scale=ps)
        # 2. the IMM on this step's measurements and the thrusts commanded over it
        z = measure(sim.x, self.cfg.imm.noise, self._rng_sensor)
        imm = self.imm
        acc = getattr(sim, "thrust_model_acc", None)
        if self._use_model and acc is not None and acc[-1] > 0.0:
            u = acc[:-1] / acc[-1]
        else:
            u = self._u
        assert imm is not None and u is not None
        imm.step(u, z, sim.wind_mean_m_s)
        if acc is not None:
            acc[:] = 0.0
        self.imm_log.append([t_s, float(imm.map_mode), *imm.mu.tolist()])
        if imm.declared_mode and self.jam_detected_s is None:
            self.declare_failure(sim, t_s)
        if self.estimators is not None:
            self.estimators.step(sim.battery, dt)
        # 3. sudden low-voltage event
        lv = self.faults.low_voltage
        if lv is not None and not self._lv_done and t_s + 1e-9 >= lv.time_s:
            self.apply_low_voltage(sim, t_s)
        # 4. the MDP epoch
        self._n += 1
        if self._n % self._steps_per_epoch == 0:
            self._epoch(sim, t_s)
        if not self._use_model:
            self._u = sim.commanded_thrusts_n()

    def declare_failure(self, sim, t_s: float) -> None:
        """The IMM has declared a failure at ``t_s``: log it and reconfigure to the quadrotor
        without the failed rotor and its opposite."""
        assert self.imm is not None  # only the IMM declares
        k = self.imm.declared_mode
        self.jam_detected_s = t_s
        self.detected_rotor = k
        sim.events.append((t_s, f"IMM declares rotor {k} failed"))
        if self.reconfigure:
            wk = sim.working.copy()
            j = k - 1
            wk[j] = False
            wk[opposite_rotor(j, sim.airframe.n_rotors)] = False
            sim.set_working_rotors(wk)

    def apply_low_voltage(self, sim, t_s: float) -> None:
        """The fault plan's sudden low-voltage event happens at ``t_s``: apply it to the
        flight's battery (once) and log it."""
        lv = self.faults.low_voltage
        assert lv is not None  # called when the fault plan has one
        lv.apply(sim.battery)
        self._lv_done = True
        sim.events.append((t_s, f"sudden low-voltage event on pack {lv.pack + 1}"))

    @property
    def sensor_rng(self) -> np.random.Generator:
        """The random stream of the IMM's measurement noise (it serves nothing else)."""
        return self._rng_sensor

    @property
    def steps_per_epoch(self) -> int:
        """Filter steps per MDP epoch (the abstraction's period over the filter's)."""
        return self._steps_per_epoch

    def _check(self, sim) -> None:
        if self.imm_input not in ("motor-model", "command"):
            raise ValueError(f"imm_input must be 'motor-model' or 'command', not "
                             f"{self.imm_input!r}")
        if self.cfg.bearing.healthy_rul_s < 10.0 * sim.plan.duration_s:
            raise ConfigError("a healthy motor must have t_RUL >= 10 x the flight time (paper)",
                              key="bearing.healthy_rul_s", path=self.cfg.path)

    def _start(self, sim) -> None:
        mdl = RotorFailureModel.from_airframe(sim.airframe, self.period_s)
        self.imm = IMM(mdl, self.cfg.imm, imm_initial_state(sim.x))
        self._use_model = (self.imm_input == "motor-model"
                           and getattr(sim, "thrust_model_acc", None) is not None)
        self._u = sim.commanded_thrusts_n()
        self._check(sim)

    def compiled_layer(self, sim):
        """The :class:`uascma.hifi.diagnosis.loop.CompiledFaultLayer` that flies ``sim`` with
        this monitor inside the compiled loop, or None when the reference path must run
        (``monitor_as_hook``, plain-Python kernels, ``imm_input="command"``, or a monitor that has
        already run)."""
        if (self.monitor_as_hook or self.imm_input != "motor-model"
                or not sim.compiled):
            return None
        layer = self._layer
        if layer is not None and layer.sim is sim and not layer.used:
            return layer
        if self.imm is not None:
            return None  # this monitor has flown already

        self._check(sim)
        self._layer = CompiledFaultLayer(self, sim)
        return self._layer

    def load_kernels(self, sim) -> None:
        """Build the compiled layer of ``sim`` and have numba load its kernels now (see
        :meth:`uascma.hifi.diagnosis.loop.CompiledFaultLayer.load_kernels`); nothing when the
        reference path will run."""
        layer = self.compiled_layer(sim)
        if layer is not None:
            layer.load_kernels()

    # ---- prognosis at the epoch ----
    def bearing_vector(self) -> np.ndarray:
        """The compiled loop's bearing array
        (:func:`uascma.hifi.diagnosis.prognosis.bearing_vector`): the bearing in the motor and
        what the prognosis knows (:func:`prognosis_of`)."""
        return PG.bearing_vector(motor_bearing(self.cfg, self.bearing_draw),
                                 prognosis_of(self.cfg))

    def rul_s(self, speed_rad_s: np.ndarray, thrust_n: np.ndarray) -> float:
        """t_RUL (s) now under a predicted load per second: the healthy RUL before the onset, 0
        after the jam, else the prognosis's time to the jam of the bearing it believes in
        (:func:`prognosis_bearing`; under the deterministic process the motor's own)."""
        sp = self.spall
        if sp is None or not sp.active:
            return self.cfg.bearing.healthy_rul_s
        if sp.jam_time_s is not None:
            return 0.0
        if self.bearing_draw is None:
            return sp.rul_s(speed_rad_s, thrust_n)
        return BearingSpallModel(prognosis_bearing(self.cfg, sp.spall_m)).time_of_event(
            sp.spall_m, speed_rad_s, thrust_n, 1.0)

    def predicted_rotor_load(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """Per-second (speed rad/s, thrust N) of one working rotor for the rest of the plan."""
        w, f = self.plan_rotor_load(sim)
        k = int(max(sim.plan_time_s, 0.0))
        k = min(k, len(w) - 1)
        return w[k:], f[k:]

    def plan_rotor_load(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """Per-second (speed rad/s, thrust N) of one working rotor over the whole current plan
        (cached per plan and number of working rotors)."""
        af = sim.airframe
        nw = int(sim.working.sum())
        key = (id(sim.plan), nw)
        if key != self._load_key:
            th = sim.plan.rotor_thrust_profile_n(af.mass_kg, af.gravity_m_s2,
                                                 af.drag_coefficient_kg_per_m, sim.wind_mean_m_s)
            per_s = max(round(1.0 / sim.plan.dt_s), 1)
            m = math.ceil(len(th) / per_s)
            pad = np.full(m * per_s, th[-1])
            pad[: len(th)] = th
            f = pad.reshape(m, per_s).mean(axis=1) / nw
            self._load = (np.sqrt(f / af.kt), f)
            self._load_key = key
        return self._load

    def _epoch(self, sim, t_s: float) -> None:
        sp = self.spall
        if sp is None or not sp.active:
            t_rul = self.cfg.bearing.healthy_rul_s
            mh = "NF"
            spall_m = 0.0
        else:
            w, f = self.predicted_rotor_load(sim)
            t_rul = self.rul_s(w, f)
            mh = "SF"
            spall_m = sp.spall_m
        if self.jam_detected_s is not None:
            mh = "JF"
            t_rul = 0.0
        t_rem = sim.t_remaining_s if math.isfinite(sim.t_remaining_s) else sim.plan.duration_s
        mm = motor_margin(t_rem, t_rul)
        self.t_rul_s, self.motor_margin = t_rul, mm
        rm = sim.reachability_margin
        rm = rm if math.isfinite(rm) or rm == float("-inf") else 1.0
        if self.observer is not None:
            est = None
            if self.estimators is not None:
                w, f = self.predicted_rotor_load(sim)
                st = sim.settings
                est = self.estimators.epoch(
                    battery=sim.battery, kernels=kernel_paths.get(sim.compiled),
                    load_w=sim.predicted_load_w(), eod_step_s=st.eod_step_s,
                    eod_horizon_s=st.eod_horizon_s, t_remaining_s=t_rem, spall_m=spall_m,
                    rotor_speed_rad_s=w, rotor_thrust_n=f,
                    jam_declared=self.jam_detected_s is not None)
            self.observer.on_epoch(Epoch(t_s, sim.plan.kind, mh, float(mm), float(rm),
                                         float(t_rul), float(sim.t_eod_s), float(t_rem),
                                         self.battery_health, est))
        self.second_log.append([t_s, spall_m, t_rul, mm, rm, sim.t_eod_s])
        self.motor_current_log.append([t_s, *sim.motor_currents_a().tolist()])

    def finish(self, record) -> dict[str, Any]:
        """Tell the observer how the flight ended; return the JSON additions of ``uascma
        fly``."""
        out: dict[str, Any] = {}
        if self.observer is not None:
            self.observer.on_end(record.flight_time_s, record.exit_status.value)
        if self.observation == "estimated":
            out = {"observation": self.observation, "sensor_quality":
                   self.cfg.sensors.sensor_quality}
        if self.observer is not None:
            out.update(self.observer.summary())
        sp = self.spall
        if self.bearing_draw is not None:  # the random spall process's drawn bearing
            out["bearing_paris_c"] = self.bearing_draw.paris_c
            out["seizure_spall_m"] = self.bearing_draw.seizure_spall_m
        return out | {
            "spall_time_s": None if sp is None or not sp.active else round(sp.onset_s, 3),
            "spall_rotor": None if sp is None else sp.rotor + 1,
            "jam_time_s": None if sp is None or sp.jam_time_s is None else round(sp.jam_time_s, 3),
            "jam_detected_s": None if self.jam_detected_s is None else round(
                self.jam_detected_s, 3),
            "detected_rotor": self.detected_rotor,
            "battery_health": self.battery_health,
            "p_obs": self.p_obs,
        }

    def save(self, out_dir) -> list[Path]:
        """Write ``faults_1hz.csv`` (spall, t_RUL, MM, RM, EOD, motor currents), ``imm.csv``
        (mode probabilities at the IMM rate) and the observer's files (the abstraction's
        ``abstract.csv``: state and observation); returns their paths."""
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        n = len(self.motor_current_log[0]) - 1 if self.motor_current_log else 0
        sec = np.hstack([np.asarray(self.second_log), np.asarray(self.motor_current_log)[:, 1:]])
        cols = list(SECOND_FAULT_COLUMNS) + [f"motor_current_{k + 1}_a" for k in range(n)]
        p1 = save_csv(d / "faults_1hz.csv", sec, cols)  # atomically, as every flight file
        nm = len(self.imm_log[0]) - 2 if self.imm_log else 0
        icols = ["t_s", "map_mode", "p_nominal"] + [f"p_rotor_{k}_out" for k in range(1, nm)]
        p2 = save_csv(d / "imm.csv", np.asarray(self.imm_log).reshape(-1, nm + 2), icols)
        return [p1, p2, *(self.observer.save(d) if self.observer is not None else [])]
