"""LandASAP from the bridge: the nearest usable landing site within reach of the vehicle.

:class:`LandingSites` holds the landing-site database of a map (the usable sites the in-process
LandASAP chooses from, :func:`uascma.hifi.mission_cache.mission_sites`: the Castagno rooftop
pads, from the packaged file or ``--landing-sites F``, and the map's flat roofs, that pass the
landing config's rules) in the map's local frame (:class:`uascma.hifi.world.city.LocalFrame`,
the one of the hifi config's mission, ``--config F``), with the landing config's ``[footprint]``
limits and touchdown height (``configs/landing.toml``).

:meth:`LandingSites.choose` takes the vehicle's latest ``GLOBAL_POSITION_INT`` (latitude,
longitude, altitude above home, north and east velocity) and the freshest T_EOD and runs the
in-process LandASAP's site choice
(:func:`uascma.hifi.contingency.footprint.plan_landasap` with the mission's city planner): the
sites inside the reachable footprint at T_EOD (double integrator at the footprint's
accelerations, its speed limit ``max_speed_m_s``: never farther than ``max_speed_m_s`` x T_EOD),
the best candidates' paths planned around the buildings, ranked by RM = 1 - t / T_EOD with ``t``
the planned time to rest above the pad, descend to it and hold there 3 s (the end hold of every
plan), the lowest risk on a tie. The vehicle's altitude is taken above a flat ground at the home
level; the bridge commands the site, not the planned path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class SiteChoice:
    """The site LandASAP commands: id, latitude and longitude (deg), pad altitude above the
    ground (m), radius (m), risk; the horizontal straight-line distance from the vehicle (m),
    the reachable range (the footprint's farthest point from the vehicle, m, at most
    ``max_speed_m_s`` x T_EOD), the obstacle-free landing time (s, end hold included), its RM,
    the T_EOD it was chosen for (s), how many usable sites were within reach, and the altitude
    (m above home) to fly to it at when the vehicle is repositioned first."""

    site_id: str
    lat_deg: float
    lon_deg: float
    altitude_m: float
    radius_m: float
    risk: float
    distance_m: float
    reach_m: float
    flight_time_s: float
    reachability_margin: float
    t_eod_s: float
    sites_in_reach: int
    cruise_altitude_m: float

    def record(self) -> dict[str, Any]:
        """The decision log's ``landing_site``."""
        return {"id": self.site_id, "lat_deg": round(self.lat_deg, 7),
                "lon_deg": round(self.lon_deg, 7), "altitude_m": round(self.altitude_m, 2),
                "radius_m": round(self.radius_m, 2), "risk": self.risk,
                "distance_m": round(self.distance_m, 2), "reach_m": round(self.reach_m, 2),
                "flight_time_s": round(self.flight_time_s, 2),
                "rm": round(self.reachability_margin, 4), "t_eod_s": round(self.t_eod_s, 2),
                "sites_in_reach": self.sites_in_reach}


class LandingSites:
    """A landing-site database in a local frame, and the choice of LandASAP's site (module
    docstring). ``sites``: :class:`uascma.hifi.world.landing_sites.LandingSite` (usable ones);
    ``footprint``: a :class:`uascma.hifi.contingency.config.FootprintSettings`;
    ``touchdown_height_m``: how far above the pad a landing plan ends (``[sites]``)."""

    def __init__(self, frame, sites: list, footprint, touchdown_height_m: float,
                 source: str = "", planner: Any = None) -> None:
        self.frame, self.sites, self.footprint = frame, list(sites), footprint
        self.touchdown_height_m = float(touchdown_height_m)
        self.source = source
        #: the map's city planner (the in-process LandASAP's): the candidates' paths are
        #: planned around the buildings, as there; None: the straight obstacle-free path
        self.planner = planner

    @classmethod
    def load(cls, config: str | Path | None = None,
             landing_sites: str | Path | None = None) -> LandingSites:
        """The usable sites of the hifi config's map and mission frame (``config``: a hifi
        config file, None for the packaged one) with the Castagno pads of ``landing_sites`` (a
        CSV in the packaged file's format, None for the packaged Midtown file), under the
        packaged landing config. Errors are :class:`uascma.errors.UascmaError`."""
        from uascma.hifi.config import load_config
        from uascma.hifi.contingency.config import load_landing_config
        from uascma.hifi.mission import build_mission
        from uascma.hifi.mission_cache import mission_sites

        cfg = load_config(config)
        mission = build_mission(cfg)
        lc = load_landing_config(None)
        if landing_sites is not None:
            from uascma.configio import read_regular_file
            from uascma.hifi.world.landing_sites import MAX_SITES_BYTES

            read_regular_file(landing_sites, MAX_SITES_BYTES, what="landing-site file")
        sites = mission_sites(mission, lc, cfg.planner.clearance_m,
                              cfg.planner.vertical_clearance_m, landing_sites)
        src = str(landing_sites) if landing_sites is not None else "the packaged sites"
        return cls(mission.frame, sites, lc.footprint, lc.sites.touchdown_height_m,
                   f"{src} on {cfg.city_map or 'the packaged map'}",
                   planner=mission.city_planner)

    def choose(self, position: dict[str, float] | None, t_eod_s: float | None
               ) -> tuple[SiteChoice | None, str]:
        """The site for a LandASAP from the vehicle's position (the telemetry's
        ``GLOBAL_POSITION_INT``: ``lat_deg``, ``lon_deg``, ``relative_alt_m``, ``vn_m_s``,
        ``ve_m_s``) and T_EOD (s): ``(choice, "")``, or ``(None, why)`` when there is none to
        command (no position, no T_EOD, no usable site within reach)."""
        import numpy as np

        from uascma.hifi.contingency.footprint import ReachLimits, footprint, plan_landasap

        if not position:
            return None, "no position from the vehicle"
        if t_eod_s is None or not math.isfinite(t_eod_s) or t_eod_s <= 0.0:
            return None, "no T_EOD"
        x, y = self.frame.to_local(position["lon_deg"], position["lat_deg"])
        p = np.array([float(x), float(y), float(position["relative_alt_m"])])
        v = np.array([position.get("ve_m_s", 0.0), position.get("vn_m_s", 0.0), 0.0])
        st = self.footprint
        ch = plan_landasap(p, v, float(t_eod_s), self.sites, st, planner=self.planner,
                           touchdown_height_m=self.touchdown_height_m)
        fp = ch.footprint if ch is not None else footprint(
            p, v, float(t_eod_s), ReachLimits.from_settings(st), st.n_directions)
        ring = np.asarray(fp.polygon.exterior.coords)
        reach = float(np.max(np.hypot(ring[:, 0] - p[0], ring[:, 1] - p[1])))
        if ch is None:
            return None, (f"no usable landing site within reach (reach {reach:.0f} m at T_EOD "
                          f"{t_eod_s:.0f} s, {len(self.sites)} sites)")
        s = ch.site
        lon, lat = self.frame.to_lonlat(s.x_m, s.y_m)
        return SiteChoice(s.id, float(lat), float(lon), float(s.altitude_m), float(s.radius_m),
                          float(s.risk), float(math.hypot(s.x_m - p[0], s.y_m - p[1])), reach,
                          float(ch.flight_time_s), float(ch.reachability_margin),
                          float(t_eod_s), len(ch.candidates),
                          max(float(p[2]), float(s.altitude_m) + self.touchdown_height_m)), ""


def horizontal_distance_m(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float
                          ) -> float:
    """Horizontal distance (m) of (``lat_deg``, ``lon_deg``) from (``lat0_deg``, ``lon0_deg``)
    in the local ENU frame at the latter."""
    from uascma.hifi.world.city import LocalFrame

    x, y = LocalFrame(lat0_deg, lon0_deg).to_local(lon_deg, lat_deg)
    return float(math.hypot(float(x), float(y)))


__all__ = ["LandingSites", "SiteChoice", "horizontal_distance_m"]
