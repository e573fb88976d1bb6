"""Loading and validating the emergency-landing config (``configs/landing.toml``).

Every user error is one :class:`uascma.errors.ConfigError` naming the file and the dotted key:
unknown keys, missing keys, wrong types, values out of range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uascma import validate
from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ConfigError


def default_landing_config_path() -> Path:
    """Path of the packaged landing config."""
    return packaged_config_path("landing.toml")


@dataclass(frozen=True)
class SiteSettings:
    """Which landing sites are usable (``[sites]``)."""

    max_risk: float = 0.6
    max_altitude_m: float = 100.0
    castagno_datum_offset_m: float = 11.7
    touchdown_height_m: float = 1.0


@dataclass(frozen=True)
class RoofSiteSettings:
    """The flat-roof extraction rule (``[roof_sites]``)."""

    min_height_m: float = 8.0
    min_pad_radius_m: float = 3.0
    max_pad_radius_m: float = 16.0
    risk_at_min_pad: float = 0.6


@dataclass(frozen=True)
class LandPractSettings:
    """Checkpoints and the pre-flight database (``[landpract]``)."""

    n_segments: int = 10
    max_site_distance_m: float = 500.0
    sites_per_checkpoint: int = 6


@dataclass(frozen=True)
class FootprintSettings:
    """Limits of the LandASAP reachable footprint (``[footprint]``)."""

    longitudinal_accel_m_s2: float = 2.0
    lateral_accel_m_s2: float = 3.0
    max_speed_m_s: float = 9.0
    descent_speed_m_s: float = 2.0
    climb_speed_m_s: float = 3.0
    n_directions: int = 72
    candidates_planned: int = 3


@dataclass(frozen=True)
class ParachuteSettings:
    """Terminate's parachute (``[parachute]``)."""

    canopy_diameter_m: float = 1.5
    canopy_drag_coefficient: float = 0.85
    deployment_delay_s: float = 1.0
    integration_step_s: float = 0.01


@dataclass(frozen=True)
class LandingConfig:
    """A validated landing config."""

    path: str
    sites: SiteSettings
    roof_sites: RoofSiteSettings
    landpract: LandPractSettings
    footprint: FootprintSettings
    parachute: ParachuteSettings


# (table, class, {key: (lo, hi, lo_open)}); integers are the int-typed fields
_RANGES: dict[str, tuple[type, dict[str, tuple[float, float, bool]]]] = {
    "sites": (SiteSettings, {
        "max_risk": (0.0, 1.0, False),
        "max_altitude_m": (0.0, 1000.0, True),
        "castagno_datum_offset_m": (-100.0, 500.0, False),
        "touchdown_height_m": (0.0, 10.0, False),
    }),
    "roof_sites": (RoofSiteSettings, {
        "min_height_m": (0.0, 1000.0, False),
        "min_pad_radius_m": (0.0, 100.0, True),
        "max_pad_radius_m": (0.0, 1000.0, True),
        "risk_at_min_pad": (0.0, 1.0, False),
    }),
    "landpract": (LandPractSettings, {
        "n_segments": (1, 1000, False),
        "max_site_distance_m": (0.0, 1e5, True),
        "sites_per_checkpoint": (1, 1000, False),
    }),
    "footprint": (FootprintSettings, {
        "longitudinal_accel_m_s2": (0.0, 100.0, True),
        "lateral_accel_m_s2": (0.0, 100.0, True),
        "max_speed_m_s": (0.0, 100.0, True),
        "descent_speed_m_s": (0.0, 50.0, True),
        "climb_speed_m_s": (0.0, 50.0, True),
        "n_directions": (8, 10000, False),
        "candidates_planned": (1, 1000, False),
    }),
    "parachute": (ParachuteSettings, {
        "canopy_diameter_m": (0.0, 100.0, True),
        "canopy_drag_coefficient": (0.0, 5.0, True),
        "deployment_delay_s": (0.0, 60.0, False),
        "integration_step_s": (0.0, 1.0, True),
    }),
}


def _table(data: dict[str, Any], name: str, path: str) -> Any:
    cls, ranges = _RANGES[name]
    tab = data.get(name, {})
    if not isinstance(tab, dict):
        raise ConfigError("must be a table", key=name, path=path)
    for k in tab:
        if k not in ranges:
            raise ConfigError(f"unknown key {k!r}", key=f"{name}.{k}", path=path)
    kw: dict[str, Any] = {}
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    for k, (lo, hi, lo_open) in ranges.items():
        if k not in tab:
            raise ConfigError("missing key", key=f"{name}.{k}", path=path)
        v = tab[k]
        if types[k] in (int, "int"):
            kw[k] = validate.integer(v, f"{name}.{k}", path=path, lo=int(lo) + int(lo_open),
                                     hi=int(hi))
        else:
            kw[k] = validate.number(v, f"{name}.{k}", path=path, lo=lo, hi=hi, lo_open=lo_open)
    return cls(**kw)


def load_landing_config(path: str | Path | None = None) -> LandingConfig:
    """Load and validate a landing config (default: the packaged ``configs/landing.toml``)."""
    p = Path(path) if path is not None else default_landing_config_path()
    ps = str(p)
    data = read_toml(p)
    for k in data:
        if k not in _RANGES:
            raise ConfigError(f"unknown key {k!r}", key=k, path=ps)
    cfg = LandingConfig(path=ps, **{name: _table(data, name, ps) for name in _RANGES})
    if cfg.roof_sites.max_pad_radius_m < cfg.roof_sites.min_pad_radius_m:
        raise ConfigError("must be at least min_pad_radius_m", key="roof_sites.max_pad_radius_m",
                          path=ps)
    return cfg
