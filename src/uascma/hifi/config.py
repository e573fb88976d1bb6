"""Loading and validating the high-fidelity simulator config (``configs/hifi.toml``).

The file is checked against :data:`SCHEMA` (:mod:`uascma.schema`, the one config layer): every
key required, unknown keys, wrong types, non-finite and out-of-range values are one
:class:`uascma.errors.ConfigError` naming the file and the dotted key. (Start inside a building
and unreachable destination are found by the planner.)

The GNC/diagnosis profiles (:data:`GNC_PROFILES`, :func:`apply_profile`) are named sets of the
controller's and the rotor-failure detector's settings that span this file and the fault config
(``configs/faults.toml``): ``paper`` flies the paper's choices, ``uascma`` this simulator's own
(what the packaged configs hold). docs/faults.md, "GNC/diagnosis profiles".
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from functools import cache, partial
from importlib import resources
from pathlib import Path
from typing import Any

from uascma import schema
from uascma.configio import packaged_config_path, read_checked
from uascma.errors import ConfigError
from uascma.hifi.diagnosis.faults import FaultConfig
from uascma.hifi.vehicle.airframe import Airframe, load_airframe
from uascma.hifi.vehicle.battery import PackParams
from uascma.hifi.vehicle.control import ControlGains
from uascma.hifi.vehicle.flight import FlightSettings
from uascma.hifi.vehicle.wind import WindParams
from uascma.hifi.world.planner import PlannerSettings
from uascma.names import GNC_PROFILE_NAMES

BATTERY_HEALTHS = ("G", "M", "P")


def default_config_path() -> Path:
    """Path of the packaged simulator config."""
    return packaged_config_path("hifi.toml")


@dataclass(frozen=True)
class Route:
    """Start and destination: lon/lat (degrees WGS84) and altitude above ground (m)."""

    start_lon_deg: float
    start_lat_deg: float
    start_altitude_m: float
    destination_lon_deg: float
    destination_lat_deg: float
    destination_altitude_m: float


@dataclass(frozen=True)
class FlightPlan:
    """A named delivery of the config's ``[plans]``: its own start and destination (the
    altitudes are ``[route]``'s), the package it carries (``payload_kg``, added to the
    airframe's mass, as a point mass at the centre of gravity) and the state of charge it takes
    off with (``soc_initial``, in place of ``[battery]``'s). ``description`` says where it goes
    and why (the streets, the landmarks, what its length is for)."""

    name: str
    description: str
    route: Route
    payload_kg: float
    soc_initial: float


@dataclass(frozen=True)
class HifiConfig:
    """A validated simulator config."""

    path: str
    seed: int
    settings: FlightSettings
    airframe: Airframe
    battery_health: str
    packs: tuple[PackParams, ...]
    fade: dict[str, Any]
    pack_base: dict[str, Any]
    wind: WindParams
    wind_sample_dt_s: float
    city_map: str
    height_property: str
    route: Route
    planner: PlannerSettings
    gains: ControlGains
    #: the named flight plans of ``[plans]`` (in the file's order; empty when it has none)
    plans: tuple[FlightPlan, ...] = ()
    #: the plan this config flies (:meth:`with_plan`), or None: ``[route]`` as the file says
    plan: str | None = None
    #: the GNC/diagnosis profile applied (:func:`apply_profile`); None: the file's own settings
    profile: str | None = None

    @property
    def plan_names(self) -> tuple[str, ...]:
        """The names of the config's flight plans, in the file's order."""
        return tuple(p.name for p in self.plans)

    def flight_plan(self, name: str) -> FlightPlan:
        """The plan called ``name``.

        Raises:
            ConfigError: naming the plan and the config's plans.
        """
        for p in self.plans:
            if p.name == name:
                return p
        known = ", ".join(self.plan_names) or "none: the config has no [plans]"
        raise ConfigError(f"unknown flight plan {name!r} (the config's plans: {known})",
                          key="plans", path=self.path)

    def with_plan(self, name: str | None) -> HifiConfig:
        """A copy that flies plan ``name`` (its route, payload and initial charge; the battery
        health and every other setting kept); ``None``: this config unchanged."""
        if name is None:
            return self
        p = self.flight_plan(name)
        if self.plan is not None:
            raise ValueError(f"the config already flies plan {self.plan!r}")
        base = dict(self.pack_base, soc_initial=p.soc_initial)
        airframe = dataclasses.replace(self.airframe,
                                       mass_kg=self.airframe.mass_kg + p.payload_kg)
        return dataclasses.replace(
            self, route=p.route, airframe=airframe, pack_base=base,
            packs=_packs(base, self.fade, self.battery_health, self.path), plan=p.name)

    def with_overrides(self, *, battery: str | None = None, seed: int | None = None,
                       wind_speed_m_s: float | None = None) -> HifiConfig:
        """A copy with the command-line overrides applied (and validated)."""
        cfg = self
        if battery is not None:
            if battery not in BATTERY_HEALTHS:
                raise ConfigError(f"unknown battery health {battery!r}; expected one of G, M, P",
                                  key="battery.health")
            cfg = dataclasses.replace(cfg, battery_health=battery,
                                      packs=_packs(cfg.pack_base, cfg.fade, battery, cfg.path))
        if seed is not None:
            if seed < 0:
                raise ConfigError(f"seed must be >= 0, got {seed}", key="simulation.seed")
            cfg = dataclasses.replace(cfg, seed=int(seed))
        if wind_speed_m_s is not None:
            wind = SCHEMA.fields["wind"]
            assert isinstance(wind, schema.Table)  # the [wind] section
            speed = wind.fields["speed_m_s"].check(wind_speed_m_s, "wind.speed_m_s", None)
            cfg = dataclasses.replace(cfg, wind=dataclasses.replace(cfg.wind, speed_m_s=speed))
        return cfg


def _table(fields: dict[str, schema.Field], doc: str = "") -> schema.Table:
    return schema.Table(doc=doc, fields=fields)


def _m(doc: str, lo: float, hi: float, *, unit: str = "m", lo_open: bool = False) -> schema.Num:
    return schema.Num(doc=doc, unit=unit, gt=lo if lo_open else None,
                      ge=None if lo_open else lo, le=hi)


def _plan_name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a flight plan, or None (a name is also a campaign spec's
    word for it: lowercase letters, digits and hyphens)."""
    if re.fullmatch(r"[a-z0-9][a-z0-9-]{0,63}", name) is None:
        return ("a plan's name is 1 to 64 lowercase letters, digits and hyphens, starting with "
                "a letter or digit")
    return None


#: The schema of ``hifi.toml`` (every key required; the sources of the numbers are the comments
#: of the packaged file).
SCHEMA = _table({
    "simulation": _table({
        "seed": schema.Int(doc="master seed of a flight", ge=0, le=2**63 - 1),
        "gnc_rate_hz": _m("GNC loop rate", 10.0, 2000.0, unit="Hz"),
        "eod_rate_hz": _m("EOD prediction rate (GNC rate / this is whole)", 0.01, 10.0,
                          unit="Hz"),
        "decision_rate_hz": _m("rate of the decision hook", 0.01, 10.0, unit="Hz"),
        "log_rate_hz": _m("rate of the logged time histories", 0.1, 2000.0, unit="Hz"),
        "unstable_error_m": _m("tracking error that counts as the 'unstable' failure", 0.1,
                               1000.0),
        "complete_tolerance_m": _m("distance to the plan's end at which it counts as flown",
                                   0.01, 100.0),
        "eod_step_s": _m("step of the EOD prediction", 0.001, 10.0, unit="s"),
        "eod_horizon_s": _m("cap of the EOD predictions", 1.0, 1e6, unit="s"),
        "time_limit_margin_s": _m("time after the plan's duration at which a flight fails", 0.0,
                                  1e5, unit="s"),
    }),
    "airframe": _table({
        "file": schema.Str(doc="airframe params file, relative to this file or packaged",
                           nonempty=True),
    }),
    "battery": _table({
        "health": schema.Str(doc="battery health BH: G no fade, M one fade, P both",
                             choices=BATTERY_HEALTHS),
        "packs": schema.Int(doc="packs in parallel", unit="-", ge=1, le=16),
        "cells_in_series": schema.Int(doc="cells in series per pack", unit="-", ge=1, le=24),
        "cell_capacity_ah": _m("capacity of a cell", 0.0, 1000.0, unit="A h", lo_open=True),
        "cell_r0_ohm": _m("series resistance of a cell", 0.0, 10.0, unit="ohm", lo_open=True),
        "cell_r1_ohm": _m("polarisation resistance of a cell", 0.0, 10.0, unit="ohm",
                          lo_open=True),
        "cell_rc_time_constant_s": _m("time constant of the polarisation RC pair", 0.0, 1e5,
                                      unit="s", lo_open=True),
        "cutoff_v_per_cell": _m("cut-off voltage of a cell under load", 2.5, 4.1, unit="V"),
        "soc_initial": _m("state of charge at take-off", 0.0, 1.0, unit="-", lo_open=True),
        "fade": _table({
            "capacity_fade_scale": _m("capacity after capacity fade, fraction of new", 0.0, 1.0,
                                      unit="-", lo_open=True),
            "power_fade_resistance_scale": _m("resistances after power fade, multiple of new",
                                              1.0, 100.0, unit="-"),
            "medium": schema.Str(doc="the single fade BH = M means",
                                 choices=("capacity", "power")),
        }),
    }),
    "wind": _table({
        "speed_m_s": _m("steady wind speed (also W20 of the Dryden intensity)", 0.0, 60.0,
                        unit="m/s"),
        "from_deg": _m("direction the wind blows from, clockwise from north", 0.0, 360.0,
                       unit="deg"),
        "turbulence": schema.Bool(doc="Dryden turbulence on"),
        "turbulence_altitude_m": _m("altitude of the Dryden scale lengths", 1.0, 300.0),
        "turbulence_airspeed_m_s": _m("airspeed of the Dryden time constants", 0.5, 100.0,
                                      unit="m/s"),
        "gust_rate_per_min": _m("Poisson rate of discrete gusts", 0.0, 60.0, unit="1/min"),
        "gust_amplitude_m_s": _m("peak gust speed", 0.0, 60.0, unit="m/s"),
        "gust_length_m": _m("gust half-length", 1.0, 1000.0),
        "sample_dt_s": _m("sampling step of the wind field", 0.001, 1.0, unit="s"),
    }),
    "city": _table({
        "map": schema.Str(doc="GeoJSON of building footprints; '' = the packaged Manhattan map"),
        "height_property": schema.Str(doc="feature property with the roof height (m)",
                                      nonempty=True),
    }),
    "route": _table({
        "start_lon_deg": _m("start longitude (WGS84)", -180.0, 180.0, unit="deg"),
        "start_lat_deg": _m("start latitude (WGS84)", -85.0, 85.0, unit="deg"),
        "start_altitude_m": _m("start altitude above ground", 0.0, 1000.0, lo_open=True),
        "destination_lon_deg": _m("destination longitude (WGS84)", -180.0, 180.0, unit="deg"),
        "destination_lat_deg": _m("destination latitude (WGS84)", -85.0, 85.0, unit="deg"),
        "destination_altitude_m": _m("destination altitude above ground", 0.0, 1000.0,
                                     lo_open=True),
    }),
    "plans": schema.Map(
        doc="named delivery flight plans (a campaign draws one per flight); absent: none",
        optional=True, keys=_plan_name_problem, value=_table({
            "description": schema.Str(doc="where it goes and why", nonempty=True),
            "start_lon_deg": _m("start longitude (WGS84)", -180.0, 180.0, unit="deg"),
            "start_lat_deg": _m("start latitude (WGS84)", -85.0, 85.0, unit="deg"),
            "destination_lon_deg": _m("destination longitude (WGS84)", -180.0, 180.0,
                                      unit="deg"),
            "destination_lat_deg": _m("destination latitude (WGS84)", -85.0, 85.0, unit="deg"),
            "payload_kg": _m("package mass added to the airframe's", 0.0, 100.0, unit="kg"),
            "soc_initial": _m("state of charge at take-off", 0.0, 1.0, unit="-", lo_open=True),
        })),
    "planner": _table({
        "grid_m": _m("lattice spacing", 0.0, 1e4, lo_open=True),
        "layer_m": _m("altitude layer spacing", 0.0, 1e4, lo_open=True),
        "min_altitude_m": _m("lowest cruise layer", 0.0, 1e4, lo_open=True),
        "ceiling_m": _m("highest cruise layer (>= min_altitude_m)", 0.0, 1e4, lo_open=True),
        "clearance_m": _m("horizontal geofence clearance around buildings", 0.0, 1e4),
        "vertical_clearance_m": _m("geofence height above roofs", 0.0, 1e4),
        "planning_margin_m": _m("extra inflation while planning", 0.0, 1e4),
        "climb_cost_factor": _m("cost of a metre of climb over one of level flight", 0.0, 1e4,
                                unit="-", lo_open=True),
        "cruise_speed_m_s": _m("cruise speed", 0.0, 1e4, unit="m/s", lo_open=True),
        "climb_speed_m_s": _m("climb speed", 0.0, 1e4, unit="m/s", lo_open=True),
        "descent_speed_m_s": _m("descent speed", 0.0, 1e4, unit="m/s", lo_open=True),
        "accel_m_s2": _m("along-path acceleration limit", 0.0, 1e4, unit="m/s^2", lo_open=True),
        "lateral_accel_m_s2": _m("turn acceleration limit", 0.0, 1e4, unit="m/s^2",
                                 lo_open=True),
        "smoothing_m": _m("corner smoothing kernel (Gaussian sigma)", 0.0, 1e4),
        "raster_m": _m("resolution of the geofence raster", 0.0, 1e4, lo_open=True),
    }),
    "control": _table({
        "kp_xy_per_s2": _m("horizontal position gain", 0.0, 1e5, unit="1/s^2"),
        "kp_z_per_s2": _m("vertical position gain", 0.0, 1e5, unit="1/s^2"),
        "kd_xy_per_s": _m("horizontal velocity gain", 0.0, 1e5, unit="1/s"),
        "kd_z_per_s": _m("vertical velocity gain", 0.0, 1e5, unit="1/s"),
        "ki_xy_per_s3": _m("horizontal integral gain", 0.0, 1e5, unit="1/s^3"),
        "ki_z_per_s3": _m("vertical integral gain", 0.0, 1e5, unit="1/s^3"),
        "integral_limit_m_s": _m("anti-windup limit of the integrators", 0.0, 1e5, unit="m/s"),
        "accel_limit_xy_m_s2": _m("horizontal acceleration command limit", 0.0, 1e5,
                                  unit="m/s^2"),
        "accel_limit_z_m_s2": _m("vertical acceleration command limit", 0.0, 1e5, unit="m/s^2"),
        "tilt_limit_deg": _m("tilt command limit", 0.0, 90.0, unit="deg"),
        "k_att_xy_per_s2": _m("roll/pitch attitude gain", 0.0, 1e5, unit="1/s^2"),
        "k_att_z_per_s2": _m("yaw attitude gain", 0.0, 1e5, unit="1/s^2"),
        "k_rate_xy_per_s": _m("roll/pitch rate gain", 0.0, 1e5, unit="1/s"),
        "k_rate_z_per_s": _m("yaw rate gain", 0.0, 1e5, unit="1/s"),
        "rotor_speed_feedback": schema.Bool(doc="INDI-type rotor-speed feedback"),
    }),
})


def _packs(base: dict[str, Any], fade: dict[str, Any], health: str, path: str
           ) -> tuple[PackParams, ...]:
    cap = 1.0
    res = 1.0
    if health == "M":
        if fade["medium"] == "capacity":
            cap = fade["capacity_fade_scale"]
        else:
            res = fade["power_fade_resistance_scale"]
    elif health == "P":
        cap = fade["capacity_fade_scale"]
        res = fade["power_fade_resistance_scale"]
    p = PackParams(capacity_scale=cap, resistance_scale=res, **base)
    return tuple(p for _ in range(fade["n_packs"]))


def load_config(path: str | Path | None = None) -> HifiConfig:
    """Load and validate a simulator config (default: the packaged ``configs/hifi.toml``).

    Raises:
        ConfigError: naming the file and the dotted key (:mod:`uascma.schema`).
    """
    p, data = read_checked(path, default_config_path(), partial(schema.check, SCHEMA))
    ps = str(p)
    sim = data["simulation"]
    seed = sim.pop("seed")
    settings = FlightSettings(**sim)
    _check_rates(settings, ps)
    # airframe
    af_file = data["airframe"]["file"]
    cand = p.parent / af_file
    if not cand.exists():
        cand = Path(str(resources.files("uascma") / "configs" / af_file))
    if not cand.exists():
        raise ConfigError(f"airframe file {af_file!r} not found next to the config or packaged",
                          key="airframe.file", path=ps)
    airframe = load_airframe(cand)
    # battery
    bat = data["battery"]
    health = bat["health"]
    base = {k: bat[k] for k in ("cells_in_series", "cell_capacity_ah", "cell_r0_ohm",
                                "cell_r1_ohm", "cell_rc_time_constant_s", "cutoff_v_per_cell",
                                "soc_initial")}
    fade = dict(bat["fade"], n_packs=bat["packs"])
    # wind
    wt = data["wind"]
    wdt = wt.pop("sample_dt_s")
    wind = WindParams(**wt)
    # city
    cmap = data["city"]["map"]
    if cmap:
        mp = Path(cmap)
        if not mp.is_absolute():
            mp = p.parent / mp
        if not mp.exists():
            raise ConfigError(f"map file {cmap!r} not found", key="city.map", path=ps)
        cmap = str(mp)
    route = Route(**data["route"])
    plans = tuple(
        FlightPlan(name, t["description"], Route(
            t["start_lon_deg"], t["start_lat_deg"], route.start_altitude_m,
            t["destination_lon_deg"], t["destination_lat_deg"], route.destination_altitude_m),
            t["payload_kg"], t["soc_initial"])
        for name, t in (data["plans"] or {}).items())
    planner = PlannerSettings(**data["planner"])
    if planner.ceiling_m < planner.min_altitude_m:
        raise ConfigError("ceiling_m must be at least min_altitude_m", key="planner.ceiling_m",
                          path=ps)
    ct = data["control"]
    ct["tilt_limit_rad"] = math.radians(ct.pop("tilt_limit_deg"))
    gains = ControlGains(**ct)
    return HifiConfig(
        path=ps, seed=seed, settings=settings, airframe=airframe, battery_health=health,
        packs=_packs(base, fade, health, ps), fade=fade, pack_base=base, wind=wind,
        wind_sample_dt_s=wdt, city_map=cmap, height_property=data["city"]["height_property"],
        route=route, planner=planner, gains=gains, plans=plans,
    )


def _check_rates(settings: FlightSettings, path: str) -> None:
    for key in ("eod_rate_hz", "decision_rate_hz", "log_rate_hz"):
        ratio = settings.gnc_rate_hz / getattr(settings, key)
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"gnc_rate_hz / {key} must be an integer", key=f"simulation.{key}",
                              path=path)


@dataclass(frozen=True)
class GncProfile:
    """A named set of GNC and rotor-failure-diagnosis settings: the keys of the simulator config
    (``hifi.toml``) and of the fault config (``faults.toml``) it sets. Every profile sets every
    one of them; the reasons are in docs/faults.md ("GNC/diagnosis profiles")."""

    #: ``hifi.toml [simulation] gnc_rate_hz``: the GNC loop rate (Hz)
    gnc_rate_hz: float
    #: ``hifi.toml [control] rotor_speed_feedback``: the INDI-type correction from the measured
    #: rotor speeds (docs/hifi.md, "Jam before detection")
    rotor_speed_feedback: bool
    #: ``faults.toml [imm] rate_hz``: the IMM's filter rate (Hz)
    imm_rate_hz: float
    #: ``faults.toml [imm] confirm_steps``: failure MAP steps that declare a jam (1: the MAP rule)
    imm_confirm_steps: int
    #: one line on what the profile is
    description: str

    def settings(self) -> dict[str, Any]:
        """The dotted config keys the profile sets and their values (``hifi.toml`` and
        ``faults.toml`` keys; the JSON of ``uascma fly --json``'s ``profile_settings``)."""
        return {"simulation.gnc_rate_hz": self.gnc_rate_hz,
                "control.rotor_speed_feedback": self.rotor_speed_feedback,
                "imm.rate_hz": self.imm_rate_hz, "imm.confirm_steps": self.imm_confirm_steps}


#: The GNC/diagnosis profiles, by name (the names: :data:`uascma.names.GNC_PROFILE_NAMES`).
#: ``uascma`` is what the packaged configs hold (a test checks it), so selecting it with them
#: changes nothing; ``paper`` is the paper's simulator: GNC at 200 Hz ("System Architecture"),
#: the 7-mode IMM's MAP estimate declares the failure (``confirm_steps = 1``), the IMM at 10 Hz
#: (the paper gives no rate; PMPC_IMM, the co-author's public hexacopter IMM, steps at 0.1 s) and
#: no rotor-speed feedback (the paper's controller reacts to a failed rotor only through the
#: reconfiguration the IMM's diagnosis triggers; it describes no other correction).
GNC_PROFILES: dict[str, GncProfile] = {
    "uascma": GncProfile(gnc_rate_hz=200.0, rotor_speed_feedback=True, imm_rate_hz=20.0,
                         imm_confirm_steps=1,
                         description="this simulator's own: INDI-type rotor-speed feedback, "
                                     "IMM at 20 Hz"),
    "paper": GncProfile(gnc_rate_hz=200.0, rotor_speed_feedback=False, imm_rate_hz=10.0,
                        imm_confirm_steps=1,
                        description="the paper's: no rotor-speed feedback, IMM at 10 Hz"),
}


def gnc_profile(name: str, *, key: str = "profile", path: str | None = None) -> GncProfile:
    """The profile called ``name``.

    Raises:
        ConfigError: an unknown name, naming it, the valid ones, and ``key`` (in ``path``).
    """
    prof = GNC_PROFILES.get(name) if isinstance(name, str) else None
    if prof is None:
        raise ConfigError(f"unknown GNC/diagnosis profile {name!r}; expected one of "
                          f"{', '.join(GNC_PROFILE_NAMES)}", key=key, path=path)
    return prof


def apply_profile(name: str | None, config: HifiConfig, fault_config: FaultConfig, *,
                  key: str = "profile", path: str | None = None
                  ) -> tuple[HifiConfig, FaultConfig]:
    """The simulator and fault configs with the GNC/diagnosis profile ``name`` applied (the keys
    of :meth:`GncProfile.settings` replaced); ``None``: both unchanged (the files' own settings).

    Raises:
        ConfigError: an unknown profile (:func:`gnc_profile`, naming ``key`` in ``path``),
            or a GNC rate the config's other rates do not divide.
    """
    if name is None:
        return config, fault_config
    prof = gnc_profile(name, key=key, path=path)
    settings = dataclasses.replace(config.settings, gnc_rate_hz=prof.gnc_rate_hz)
    _check_rates(settings, config.path)
    gains = dataclasses.replace(config.gains, rotor_speed_feedback=prof.rotor_speed_feedback)
    imm = dataclasses.replace(fault_config.imm, rate_hz=prof.imm_rate_hz,
                              confirm_steps=prof.imm_confirm_steps)
    return (dataclasses.replace(config, settings=settings, gains=gains, profile=name),
            dataclasses.replace(fault_config, imm=imm))


@cache
def default_config() -> HifiConfig:
    """The packaged ``configs/hifi.toml``, loaded once (shared: do not mutate its ``fade`` or
    ``pack_base``): the defaults of code that is given no settings, gains or wind (the numbers
    live only in that file)."""
    return load_config()
