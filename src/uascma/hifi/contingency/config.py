"""Loading and validating the emergency-landing config (``configs/landing.toml``).

The file is checked against :data:`SCHEMA` (:mod:`uascma.schema`): unknown keys, missing keys,
wrong types, non-finite and out-of-range values are one :class:`uascma.errors.ConfigError`
naming the file and the dotted key.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, partial
from pathlib import Path

from uascma import schema
from uascma.configio import packaged_config_path, read_checked
from uascma.errors import ConfigError
from uascma.hifi.world.landing_sites import RoofSiteSettings, SiteSettings


def default_landing_config_path() -> Path:
    """Path of the packaged landing config."""
    return packaged_config_path("landing.toml")


@dataclass(frozen=True)
class LandPractSettings:
    """Checkpoints and the pre-flight database (``[landpract]``)."""

    n_segments: int
    max_site_distance_m: float
    sites_per_checkpoint: int


@dataclass(frozen=True)
class FootprintSettings:
    """Limits of the LandASAP reachable footprint (``[footprint]``)."""

    longitudinal_accel_m_s2: float
    lateral_accel_m_s2: float
    max_speed_m_s: float
    descent_speed_m_s: float
    climb_speed_m_s: float
    n_directions: int
    candidates_planned: int


@dataclass(frozen=True)
class ParachuteSettings:
    """Terminate's parachute (``[parachute]``)."""

    canopy_diameter_m: float
    canopy_drag_coefficient: float
    deployment_delay_s: float
    integration_step_s: float


@dataclass(frozen=True)
class LandingConfig:
    """A validated landing config."""

    path: str
    sites: SiteSettings
    roof_sites: RoofSiteSettings
    landpract: LandPractSettings
    footprint: FootprintSettings
    parachute: ParachuteSettings


def _n(doc: str, unit: str, lo: float, hi: float, lo_open: bool = False) -> schema.Num:
    return schema.Num(doc=doc, unit=unit, ge=None if lo_open else lo, gt=lo if lo_open else None,
                      le=hi)


#: The schema of ``landing.toml`` (every key required; sources in the packaged file's comments).
SCHEMA = schema.Table(fields={
    "sites": schema.Table(fields={
        "max_risk": schema.Prob(doc="highest risk of a usable landing site"),
        "max_altitude_m": _n("highest usable site above ground", "m", 0.0, 1000.0, True),
        "castagno_datum_offset_m": _n("Castagno gps.alt minus the roof height below it", "m",
                                      -100.0, 500.0),
        "touchdown_height_m": _n("height above the roof where a landing plan ends", "m", 0.0,
                                 10.0),
    }),
    "roof_sites": schema.Table(fields={
        "min_height_m": _n("lowest roof used", "m", 0.0, 1000.0),
        "min_pad_radius_m": _n("smallest pad radius", "m", 0.0, 100.0, True),
        "max_pad_radius_m": _n("largest pad radius (>= min_pad_radius_m)", "m", 0.0, 1000.0,
                               True),
        "risk_at_min_pad": schema.Prob(doc="risk of a pad of the minimum radius"),
    }),
    "landpract": schema.Table(fields={
        "n_segments": schema.Int(doc="equal-length segments (checkpoints) of the nominal plan",
                                 unit="-", ge=1, le=1000),
        "max_site_distance_m": _n("horizontal distance from a checkpoint to a candidate", "m",
                                  0.0, 1e5, True),
        "sites_per_checkpoint": schema.Int(doc="nearest candidates planned per checkpoint",
                                           unit="-", ge=1, le=1000),
    }),
    "footprint": schema.Table(fields={
        "longitudinal_accel_m_s2": _n("along-velocity acceleration limit", "m/s^2", 0.0, 100.0,
                                      True),
        "lateral_accel_m_s2": _n("across-velocity acceleration limit", "m/s^2", 0.0, 100.0,
                                 True),
        "max_speed_m_s": _n("speed limit", "m/s", 0.0, 100.0, True),
        "descent_speed_m_s": _n("descent speed", "m/s", 0.0, 50.0, True),
        "climb_speed_m_s": _n("climb speed", "m/s", 0.0, 50.0, True),
        "n_directions": schema.Int(doc="boundary points of the footprint polygon", unit="-",
                                   ge=8, le=10000),
        "candidates_planned": schema.Int(doc="best sites re-planned around the buildings",
                                         unit="-", ge=1, le=1000),
    }),
    "parachute": schema.Table(fields={
        "canopy_diameter_m": _n("nominal canopy diameter", "m", 0.0, 100.0, True),
        "canopy_drag_coefficient": _n("canopy drag coefficient Cd", "-", 0.0, 5.0, True),
        "deployment_delay_s": _n("trigger to full inflation", "s", 0.0, 60.0),
        "integration_step_s": _n("RK4 step of the descent", "s", 0.0, 1.0, True),
    }),
})

_CLASSES: dict[str, type] = {"sites": SiteSettings, "roof_sites": RoofSiteSettings,
                             "landpract": LandPractSettings, "footprint": FootprintSettings,
                             "parachute": ParachuteSettings}


def load_landing_config(path: str | Path | None = None) -> LandingConfig:
    """Load and validate a landing config (default: the packaged ``configs/landing.toml``).

    Raises:
        ConfigError: naming the file and the dotted key (:mod:`uascma.schema`).
    """
    p, data = read_checked(path, default_landing_config_path(), partial(schema.check, SCHEMA))
    ps = str(p)
    cfg = LandingConfig(path=ps, **{name: cls(**data[name]) for name, cls in _CLASSES.items()})
    if cfg.roof_sites.max_pad_radius_m < cfg.roof_sites.min_pad_radius_m:
        raise ConfigError("must be at least min_pad_radius_m", key="roof_sites.max_pad_radius_m",
                          path=ps)
    return cfg


@cache
def default_landing_config() -> LandingConfig:
    """The packaged ``configs/landing.toml``, loaded once: the defaults of code that is given
    no landing settings (the numbers live only in that file)."""
    return load_landing_config()
