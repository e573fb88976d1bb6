"""Loading and validating the high-fidelity simulator config (``configs/hifi.toml``).

Every user error becomes one :class:`uascma.errors.ConfigError` naming the file and the dotted
key: unknown keys, wrong types, out-of-range values, an unknown battery health, a negative wind
speed. (Start inside a building and unreachable destination are found by the planner.)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from uascma import validate
from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ConfigError
from uascma.hifi.vehicle.airframe import Airframe, load_airframe
from uascma.hifi.vehicle.battery import PackParams
from uascma.hifi.vehicle.control import ControlGains
from uascma.hifi.vehicle.flight import FlightSettings
from uascma.hifi.vehicle.wind import WindParams
from uascma.hifi.world.planner import PlannerSettings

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
            try:
                validate.number(wind_speed_m_s, "wind.speed_m_s", lo=0.0, hi=60.0)
            except ConfigError as exc:
                raise ConfigError(f"wind speed must be a number in [0, 60] m/s, got "
                                  f"{wind_speed_m_s!r}", key="wind.speed_m_s") from exc
            cfg = dataclasses.replace(cfg, wind=dataclasses.replace(cfg.wind,
                                                                    speed_m_s=float(wind_speed_m_s)))
        return cfg


_SIM_KEYS = {f.name for f in dataclasses.fields(FlightSettings)} | {"seed"}
_BAT_KEYS = {"health", "packs", "cells_in_series", "cell_capacity_ah", "cell_r0_ohm",
             "cell_r1_ohm", "cell_rc_time_constant_s", "cutoff_v_per_cell", "soc_initial", "fade"}
_FADE_KEYS = {"capacity_fade_scale", "power_fade_resistance_scale", "medium"}
_WIND_KEYS = {f.name for f in dataclasses.fields(WindParams)} | {"sample_dt_s"}
_CITY_KEYS = {"map", "height_property"}
_ROUTE_KEYS = {f.name for f in dataclasses.fields(Route)}
_PLANNER_KEYS = {f.name for f in dataclasses.fields(PlannerSettings)}
_CONTROL_KEYS = {f.name for f in dataclasses.fields(ControlGains)}
_TOP = {"simulation", "airframe", "battery", "wind", "city", "route", "planner", "control"}


def _check_keys(tab: Any, allowed: set[str], prefix: str, path: str) -> dict:
    if not isinstance(tab, dict):
        raise ConfigError("must be a table", key=prefix, path=path)
    for k in tab:
        if k not in allowed:
            raise ConfigError(f"unknown key {k!r}", key=f"{prefix}.{k}" if prefix else k, path=path)
    return tab


def _number(tab: dict, key: str, prefix: str, path: str, lo: float = -float("inf"),
            hi: float = float("inf"), *, required: bool = True, default: float | None = None,
            lo_open: bool = False) -> float:
    if key not in tab:
        if required:
            raise ConfigError("missing key", key=f"{prefix}.{key}", path=path)
        assert default is not None
        return default
    return validate.number(tab[key], f"{prefix}.{key}", path=path, lo=lo, hi=hi, lo_open=lo_open)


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
    """Load and validate a simulator config (default: the packaged ``configs/hifi.toml``)."""
    p = Path(path) if path is not None else default_config_path()
    ps = str(p)
    data = read_toml(p)
    _check_keys(data, _TOP, "", ps)
    for t in _TOP:
        if t not in data:
            data[t] = {}
    sim = _check_keys(data["simulation"], _SIM_KEYS, "simulation", ps)
    seed = validate.integer(sim.get("seed", 0), "simulation.seed", path=ps, lo=0, hi=2**63 - 1)
    d = FlightSettings()
    settings = FlightSettings(
        gnc_rate_hz=_number(sim, "gnc_rate_hz", "simulation", ps, 10.0, 2000.0, required=False,
                            default=d.gnc_rate_hz),
        eod_rate_hz=_number(sim, "eod_rate_hz", "simulation", ps, 0.01, 10.0, required=False,
                            default=d.eod_rate_hz),
        decision_rate_hz=_number(sim, "decision_rate_hz", "simulation", ps, 0.01, 10.0,
                                 required=False, default=d.decision_rate_hz),
        log_rate_hz=_number(sim, "log_rate_hz", "simulation", ps, 0.1, 2000.0, required=False,
                            default=d.log_rate_hz),
        unstable_error_m=_number(sim, "unstable_error_m", "simulation", ps, 0.1, 1000.0,
                                 required=False, default=d.unstable_error_m),
        complete_tolerance_m=_number(sim, "complete_tolerance_m", "simulation", ps, 0.01, 100.0,
                                     required=False, default=d.complete_tolerance_m),
        eod_step_s=_number(sim, "eod_step_s", "simulation", ps, 0.001, 10.0, required=False,
                           default=d.eod_step_s),
        eod_horizon_s=_number(sim, "eod_horizon_s", "simulation", ps, 1.0, 1e6, required=False,
                              default=d.eod_horizon_s),
        time_limit_margin_s=_number(sim, "time_limit_margin_s", "simulation", ps, 0.0, 1e5,
                                    required=False, default=d.time_limit_margin_s),
    )
    for key, hz in (("eod_rate_hz", settings.eod_rate_hz),
                    ("decision_rate_hz", settings.decision_rate_hz),
                    ("log_rate_hz", settings.log_rate_hz)):
        ratio = settings.gnc_rate_hz / hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"gnc_rate_hz / {key} must be an integer", key=f"simulation.{key}",
                              path=ps)
    # airframe
    af_tab = _check_keys(data["airframe"], {"file"}, "airframe", ps)
    af_file = af_tab.get("file", "hexacopter.toml")
    if not isinstance(af_file, str):
        raise ConfigError("must be a file name", key="airframe.file", path=ps)
    cand = p.parent / af_file
    if not cand.exists():
        cand = Path(str(resources.files("uascma") / "configs" / af_file))
    if not cand.exists():
        raise ConfigError(f"airframe file {af_file!r} not found next to the config or packaged",
                          key="airframe.file", path=ps)
    airframe = load_airframe(cand)
    # battery
    bat = _check_keys(data["battery"], _BAT_KEYS, "battery", ps)
    health = bat.get("health", "G")
    if health not in BATTERY_HEALTHS:
        raise ConfigError(f"unknown battery health {health!r}; expected one of G, M, P",
                          key="battery.health", path=ps)
    n_packs = validate.integer(bat.get("packs", 2), "battery.packs", path=ps, lo=1, hi=16)
    ns = validate.integer(bat.get("cells_in_series", 4), "battery.cells_in_series", path=ps,
                          lo=1, hi=24)
    base = dict(
        cells_in_series=ns,
        cell_capacity_ah=_number(bat, "cell_capacity_ah", "battery", ps, 0.0, 1000.0, lo_open=True),
        cell_r0_ohm=_number(bat, "cell_r0_ohm", "battery", ps, 0.0, 10.0, lo_open=True),
        cell_r1_ohm=_number(bat, "cell_r1_ohm", "battery", ps, 0.0, 10.0, lo_open=True),
        cell_rc_time_constant_s=_number(bat, "cell_rc_time_constant_s", "battery", ps, 0.0, 1e5,
                                        lo_open=True),
        cutoff_v_per_cell=_number(bat, "cutoff_v_per_cell", "battery", ps, 2.5, 4.1),
        soc_initial=_number(bat, "soc_initial", "battery", ps, 0.0, 1.0, lo_open=True,
                            required=False, default=1.0),
    )
    fade_tab = _check_keys(bat.get("fade", {}), _FADE_KEYS, "battery.fade", ps)
    medium = fade_tab.get("medium", "capacity")
    if medium not in ("capacity", "power"):
        raise ConfigError(f"must be 'capacity' or 'power', got {medium!r}",
                          key="battery.fade.medium", path=ps)
    fade = dict(
        capacity_fade_scale=_number(fade_tab, "capacity_fade_scale", "battery.fade", ps, 0.0, 1.0,
                                    lo_open=True, required=False, default=0.75),
        power_fade_resistance_scale=_number(fade_tab, "power_fade_resistance_scale",
                                            "battery.fade", ps, 1.0, 100.0, required=False,
                                            default=2.0),
        medium=medium,
        n_packs=n_packs,
    )
    # wind
    wt = _check_keys(data["wind"], _WIND_KEYS, "wind", ps)
    wd = WindParams()
    turb = wt.get("turbulence", wd.turbulence)
    if not isinstance(turb, bool):
        raise ConfigError(f"must be true or false, got {turb!r}", key="wind.turbulence", path=ps)
    if "speed_m_s" in wt and isinstance(wt["speed_m_s"], int | float) and wt["speed_m_s"] < 0:
        raise ConfigError(f"wind speed must be >= 0 m/s, got {wt['speed_m_s']}",
                          key="wind.speed_m_s", path=ps)
    wind = WindParams(
        speed_m_s=_number(wt, "speed_m_s", "wind", ps, 0.0, 60.0, required=False, default=0.0),
        from_deg=_number(wt, "from_deg", "wind", ps, 0.0, 360.0, required=False,
                         default=wd.from_deg),
        turbulence=turb,
        turbulence_altitude_m=_number(wt, "turbulence_altitude_m", "wind", ps, 1.0, 300.0,
                                      required=False, default=wd.turbulence_altitude_m),
        turbulence_airspeed_m_s=_number(wt, "turbulence_airspeed_m_s", "wind", ps, 0.5, 100.0,
                                        required=False, default=wd.turbulence_airspeed_m_s),
        gust_rate_per_min=_number(wt, "gust_rate_per_min", "wind", ps, 0.0, 60.0, required=False,
                                  default=0.0),
        gust_amplitude_m_s=_number(wt, "gust_amplitude_m_s", "wind", ps, 0.0, 60.0,
                                   required=False, default=0.0),
        gust_length_m=_number(wt, "gust_length_m", "wind", ps, 1.0, 1000.0, required=False,
                              default=wd.gust_length_m),
    )
    wdt = _number(wt, "sample_dt_s", "wind", ps, 0.001, 1.0, required=False, default=0.05)
    # city
    ct = _check_keys(data["city"], _CITY_KEYS, "city", ps)
    cmap = ct.get("map", "")
    if not isinstance(cmap, str):
        raise ConfigError("must be a path string", key="city.map", path=ps)
    if cmap:
        mp = Path(cmap)
        if not mp.is_absolute():
            mp = p.parent / mp
        if not mp.exists():
            raise ConfigError(f"map file {cmap!r} not found", key="city.map", path=ps)
        cmap = str(mp)
    hprop = ct.get("height_property", "height_m")
    if not isinstance(hprop, str):
        raise ConfigError("must be a string", key="city.height_property", path=ps)
    # route
    rt = _check_keys(data["route"], _ROUTE_KEYS, "route", ps)
    route = Route(
        start_lon_deg=_number(rt, "start_lon_deg", "route", ps, -180.0, 180.0),
        start_lat_deg=_number(rt, "start_lat_deg", "route", ps, -85.0, 85.0),
        start_altitude_m=_number(rt, "start_altitude_m", "route", ps, 0.0, 1000.0, lo_open=True),
        destination_lon_deg=_number(rt, "destination_lon_deg", "route", ps, -180.0, 180.0),
        destination_lat_deg=_number(rt, "destination_lat_deg", "route", ps, -85.0, 85.0),
        destination_altitude_m=_number(rt, "destination_altitude_m", "route", ps, 0.0, 1000.0,
                                       lo_open=True),
    )
    # planner
    pt = _check_keys(data["planner"], _PLANNER_KEYS, "planner", ps)
    pd = PlannerSettings()
    pk = {}
    for f in dataclasses.fields(PlannerSettings):
        pk[f.name] = _number(pt, f.name, "planner", ps, 0.0, 1e4, required=False,
                             default=getattr(pd, f.name),
                             lo_open=f.name not in ("planning_margin_m", "smoothing_m",
                                                    "clearance_m", "vertical_clearance_m"))
    planner = PlannerSettings(**pk)
    if planner.ceiling_m < planner.min_altitude_m:
        raise ConfigError("ceiling_m must be at least min_altitude_m", key="planner.ceiling_m",
                          path=ps)
    # control
    cgt = _check_keys(data["control"], _CONTROL_KEYS, "control", ps)
    cd = ControlGains()
    gk: dict[str, Any] = {}
    for f in dataclasses.fields(ControlGains):
        if isinstance(getattr(cd, f.name), bool):
            v = cgt.get(f.name, getattr(cd, f.name))
            if not isinstance(v, bool):
                raise ConfigError(f"must be true or false, got {v!r}", key=f"control.{f.name}",
                                  path=ps)
            gk[f.name] = v
        else:
            gk[f.name] = _number(cgt, f.name, "control", ps, 0.0, 1e5, required=False,
                                 default=getattr(cd, f.name))
    gains = ControlGains(**gk)
    return HifiConfig(
        path=ps, seed=seed, settings=settings, airframe=airframe, battery_health=health,
        packs=_packs(base, fade, health, ps), fade=fade, pack_base=base, wind=wind,
        wind_sample_dt_s=wdt, city_map=cmap, height_property=hprop, route=route,
        planner=planner, gains=gains,
    )
