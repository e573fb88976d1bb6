"""A delivery flight with the fault layer, from a config: the composition of the mission
(:mod:`uascma.hifi.mission`), the simulator config and the fault monitor
(:class:`uascma.hifi.diagnosis.faults.FaultMonitor`).

:func:`fly_with_faults` is what ``uascma fly`` runs; :func:`prepare_fault_flight` builds the flight
without flying it, so that the CMA (:mod:`uascma.cma.executive`) can add its hook;
:func:`detection_trial` is the IMM's detection experiment (a hover or a delivery with a jam).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from uascma.errors import UascmaError
from uascma.hifi.config import HifiConfig, load_config
from uascma.hifi.diagnosis.faults import (
    FaultConfig,
    FaultMonitor,
    FaultPlan,
    check_vehicle,
    load_fault_config,
    low_voltage_event,
)
from uascma.hifi.mission import build_flight, build_mission, flight_stream
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.degradation import FADE_CHOICES, BatteryFade
from uascma.hifi.vehicle.flight import FlightSim
from uascma.hifi.vehicle.trajectory import time_parametrize
from uascma.hifi.vehicle.wind import generate_wind
from uascma.names import OBSERVATION_MODES  # ``[abstraction] observation``
from uascma.streams import named
from uascma.validate import check_p_obs


@dataclass(frozen=True)
class DetectionTrial:
    """The outcome of one IMM trial flight (rotors 1-based; ``None``: no jam / no declaration)."""

    seed: int
    jammed_rotor: int | None
    jam_time_s: float | None
    detected_rotor: int | None
    detected_s: float | None
    exit_status: str

    @property
    def delay_s(self) -> float | None:
        """Detection delay (s) when a jam was injected and declared."""
        if self.jam_time_s is None or self.detected_s is None:
            return None
        return self.detected_s - self.jam_time_s

    def correct_within(self, limit_s: float = 1.0) -> bool:
        """The jammed rotor was declared no later than ``limit_s`` after the jam."""
        d = self.delay_s
        return d is not None and self.detected_rotor == self.jammed_rotor and -1e-9 <= d <= limit_s


@dataclass
class _JamAt:
    """A hook that seizes a rotor at a given time (period = the injection resolution)."""

    rotor: int
    time_s: float
    period_s: float = 0.02
    done: bool = False

    def __call__(self, sim, t_s: float) -> None:
        if not self.done and t_s + 1e-9 >= self.time_s:
            jam = sim.jammed.copy()
            jam[self.rotor] = 1.0
            sim.set_rotor_health(jammed=jam)
            self.done = True
            self.time_s = t_s


def detection_trial(seed: int, jammed_rotor: int | None, *, hifi_cfg=None,
                    fault_cfg: FaultConfig | None = None, duration_s: float = 30.0,
                    after_jam_s: float = 2.0, wind_speed_m_s: float | None = None,
                    imm_input: str = "motor-model") -> DetectionTrial:
    """Fly one windy straight-line trial and report what the IMM declared.

    The vehicle climbs to 30 m and cruises at 9 m/s in a random direction through the config's
    wind (Dryden turbulence and gusts). ``jammed_rotor`` (1-based) seizes at a random time in
    8-20 s, at a random phase of the IMM step (a fifth of its period); the flight goes on for
    ``after_jam_s``. ``None``: a nominal flight of ``duration_s``.
    """

    hc = hifi_cfg or load_config()
    if wind_speed_m_s is not None:
        hc = hc.with_overrides(wind_speed_m_s=wind_speed_m_s)
    fc = fault_cfg or load_fault_config()
    trial = named(seed, "detection-trial")
    rr = trial.child("route").generator()
    heading = rr.uniform(0.0, 2.0 * math.pi)
    length = 9.0 * (duration_s + 10.0)
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 30.0],
                    [length * math.cos(heading), length * math.sin(heading), 30.0]])
    pl = hc.planner
    plan = time_parametrize(pts, pl.cruise_speed_m_s, pl.climb_speed_m_s, pl.descent_speed_m_s,
                            pl.accel_m_s2, pl.lateral_accel_m_s2, yaw_rad=heading)
    t_jam = float(rr.uniform(8.0, 20.0)) if jammed_rotor is not None else None
    t_end = (t_jam + after_jam_s) if t_jam is not None else duration_s
    wind = generate_wind(hc.wind, t_end + 5.0, hc.wind_sample_dt_s,
                         trial.child("wind").generator())
    mon = FaultMonitor(fc, FaultPlan(), hc.battery_health, seed=trial.child("monitor"),
                       imm_input=imm_input)
    hooks: list = [mon]
    jam_hook = None
    if jammed_rotor is not None and t_jam is not None:
        # the injection hook's period divides the IMM's, so that the flight loop's chunks
        # (its smallest hook period) still end on every IMM step
        jam_hook = _JamAt(jammed_rotor - 1, t_jam, period_s=fc.imm.dt_s / 5.0)
        hooks.insert(0, jam_hook)
    sim = FlightSim(hc.airframe, Battery(list(hc.packs)), plan, wind_m_s=wind,
                    wind_dt_s=hc.wind_sample_dt_s, wind_mean_m_s=hc.wind.mean_m_s,
                    settings=hc.settings, gains=hc.gains, hooks=hooks)
    rec = sim.run(max_time_s=t_end)
    return DetectionTrial(seed, jammed_rotor, None if jam_hook is None else jam_hook.time_s,
                          mon.detected_rotor, mon.jam_detected_s, rec.exit_status.value)


@dataclass
class FaultFlight:
    """A delivery flight with the fault layer, built and not yet flown.

    ``sim``: the :class:`uascma.hifi.vehicle.flight.FlightSim` (the monitor is its first hook);
    ``monitor``: its :class:`FaultMonitor`; ``mission``: the
    :class:`uascma.hifi.mission.Mission`; ``config``: the flight's
    :class:`uascma.hifi.config.HifiConfig` (overrides applied); ``fade``: the battery fade
    applied, or None. Fly it with ``sim.run()`` (or step it with ``sim.steps()``), then call
    :meth:`finish` on the record.
    """

    sim: Any
    monitor: FaultMonitor
    mission: Any
    config: Any
    fade: Any = None

    def finish(self, record) -> None:
        """Log the end state and add the fault layer's JSON additions to ``record.extra``."""
        extra = self.monitor.finish(record)
        record.extra.update(seed=self.config.seed, wind_speed_m_s=self.config.wind.speed_m_s,
                            battery_fade=self.fade.name if self.fade is not None else None,
                            **extra)


def prepare_fault_flight(config=None, *, battery: str | None = None, seed: int | None = None,
                         wind_speed_m_s: float | None = None, spall_time_s: float | None = None,
                         spall_rotor: int | None = None, random_faults: bool = False,
                         battery_fade: str | None = None, p_obs: float | None = None,
                         fault_config=None, compiled: bool | None = None,
                         monitor_as_hook: bool = False, observation: str | None = None,
                         sensor_quality: float | None = None) -> FaultFlight:
    """Build the flight :func:`fly_with_faults` flies, without flying it (same arguments).

    Returns a :class:`FaultFlight`; bad arguments raise :class:`uascma.errors.UascmaError`.
    ``compiled``: the flight's kernels compiled or, ``False``, interpreted (``None``: the
    ``UASCMA_KERNELS`` switch; interpreted kernels imply the monitor as a hook).
    ``monitor_as_hook``: run the fault monitor as a Python hook between 0.05 s compiled chunks,
    the loop before the compiled fault layer and its reference (:class:`FaultMonitor`).
    ``observation``: ``synthetic`` or ``estimated`` (default: the fault config's);
    ``sensor_quality``: overrides ``[sensors] sensor_quality``.
    """

    cfg = config if isinstance(config, HifiConfig) else load_config(config)
    fc = fault_config if isinstance(fault_config, FaultConfig) else load_fault_config(
        fault_config)
    check_vehicle(fc, len(cfg.packs), cfg.path)
    if battery_fade is not None:
        if battery is not None:
            raise UascmaError("give either --battery or --battery-fade, not both")
        if battery_fade not in FADE_CHOICES:
            raise UascmaError(f"--battery-fade must be one of {', '.join(FADE_CHOICES)}, "
                              f"not {battery_fade!r}")
    if spall_time_s is not None and random_faults:
        raise UascmaError("give either --spall-time or --random-faults, not both")
    if spall_rotor is not None and spall_time_s is None:
        raise UascmaError("--spall-rotor needs --spall-time")
    if p_obs is not None:
        check_p_obs(p_obs, "--p-obs")
    if observation is not None and observation not in OBSERVATION_MODES:
        raise UascmaError(f"--observation must be one of {', '.join(OBSERVATION_MODES)}, not "
                          f"{observation!r}")
    if sensor_quality is not None:
        if not 1e-3 <= sensor_quality <= 1e3:
            raise UascmaError(f"--sensor-quality {sensor_quality}: must be in [0.001, 1000]")
        fc = replace(fc, sensors=replace(fc.sensors, sensor_quality=float(sensor_quality)))
    n_rotors = cfg.airframe.n_rotors
    if spall_time_s is not None:
        if not spall_time_s >= 0.0:
            raise UascmaError(f"--spall-time {spall_time_s}: must be >= 0 s")
        rotor = 1 if spall_rotor is None else spall_rotor
        if not 1 <= rotor <= n_rotors:
            raise UascmaError(f"--spall-rotor {rotor}: rotors are numbered 1 to {n_rotors}")
    fade = None
    if battery_fade is not None:
        fade = BatteryFade.from_name(battery_fade, cfg.fade["power_fade_resistance_scale"],
                                     cfg.fade["capacity_fade_scale"])
        cfg = cfg.with_overrides(battery="G", seed=seed, wind_speed_m_s=wind_speed_m_s)
    else:
        cfg = cfg.with_overrides(battery=battery, seed=seed, wind_speed_m_s=wind_speed_m_s)
    health = fade.battery_health if fade is not None else cfg.battery_health
    mission = build_mission(cfg)
    if spall_time_s is not None:
        plan = FaultPlan(rotor - 1, float(spall_time_s), low_voltage_event(fc))
    elif random_faults:
        plan = FaultPlan.draw(fc, mission.plan.duration_s, n_rotors,
                              flight_stream(cfg.seed, "faults").generator())
    else:
        plan = FaultPlan(low_voltage=low_voltage_event(fc))
    mon = FaultMonitor(fc, plan, health, p_obs, seed=flight_stream(cfg.seed, "monitor"),
                       monitor_as_hook=monitor_as_hook, observation=observation)
    sim = build_flight(cfg, mission, hooks=(mon,), compiled=compiled)
    if fade is not None:
        fade.apply(sim.battery)
    mon.load_kernels(sim)
    return FaultFlight(sim, mon, mission, cfg, fade)


def fly_with_faults(config=None, *, battery: str | None = None, seed: int | None = None,
                    wind_speed_m_s: float | None = None, out_dir=None,
                    spall_time_s: float | None = None, spall_rotor: int | None = None,
                    random_faults: bool = False, battery_fade: str | None = None,
                    p_obs: float | None = None, fault_config=None,
                    compiled: bool | None = None, setup=None, monitor_as_hook: bool = False,
                    observation: str | None = None,
                    sensor_quality: float | None = None):
    """Fly the config's delivery with the fault layer: what ``uascma fly`` runs.

    ``spall_time_s`` / ``spall_rotor`` (1-based, default 1): a spall at that time on that rotor;
    ``random_faults``: draw the spall from the fault config (probability, rotor, onset window;
    not with ``spall_time_s``); ``battery_fade``: ``none | power | capacity | both`` (sets BH;
    not with ``battery``); ``p_obs``: observation accuracy of the logged observations.
    Randomness: the flight's named streams ``faults`` (the fault draw) and ``monitor``
    (sensors, observations), beside ``wind`` (:func:`uascma.hifi.mission.flight_stream`).
    Returns ``(record, monitor)``; the record's ``extra`` holds the JSON additions.
    ``out_dir`` gets the flight's files (``flight.json``, ``log.csv``, ``seconds.csv``),
    ``faults_1hz.csv``, ``imm.csv`` and the files of the
    monitor's observer (``abstract.csv`` when ``setup`` attached the abstraction,
    :func:`uascma.cma.abstraction.attach_abstraction`); no figures:
    :func:`uascma.report.flight.write_figures` draws those of ``uascma fly --out``. Bad
    arguments raise :class:`uascma.errors.UascmaError`.
    ``setup(sim, monitor, mission)``, if given, runs after the flight is built and before it
    flies (the CMA executive of :mod:`uascma.cma.executive` adds its 1 Hz hook there).
    ``observation`` / ``sensor_quality``: see :func:`prepare_fault_flight`.
    """
    flight = prepare_fault_flight(config, battery=battery, seed=seed,
                                  wind_speed_m_s=wind_speed_m_s, spall_time_s=spall_time_s,
                                  spall_rotor=spall_rotor, random_faults=random_faults,
                                  battery_fade=battery_fade, p_obs=p_obs,
                                  fault_config=fault_config, compiled=compiled,
                                  monitor_as_hook=monitor_as_hook, observation=observation,
                                  sensor_quality=sensor_quality)
    sim, mon, mission = flight.sim, flight.monitor, flight.mission
    if setup is not None:
        setup(sim, mon, mission)
    rec = sim.run()
    flight.finish(rec)
    if out_dir is not None:
        rec.save(out_dir)
        mon.save(out_dir)
    return rec, mon
