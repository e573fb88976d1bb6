"""A delivery mission from a config: city, plan, wind, battery, and the flight.

``fly(cfg)`` is what ``uascma fly`` runs. :func:`build_flight` returns the :class:`FlightSim`
before it runs, so later layers (faults, IMM, contingency management) can add hooks.
Randomness: every consumer of a flight's randomness takes its named stream of the flight's
seed (:mod:`uascma.streams`, :func:`flight_stream`): ``wind`` (turbulence and gusts),
``faults`` (``uascma fly --random-faults``'s fault draw), ``monitor`` (the fault layer's sensors,
observations, estimators and bearing draw, :mod:`uascma.hifi.diagnosis.faults`) and ``policy``
(a randomised policy's choices, :mod:`uascma.cma.executive`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from uascma.hifi.config import HifiConfig, load_config
from uascma.hifi.mission_cache import cached_fence, cached_mission, cached_wind_filters
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.flight import FlightRecord, FlightSim, HeightMap, Hook, PeriodicHook
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.hifi.vehicle.wind import generate_wind
from uascma.hifi.world.city import City, LocalFrame, default_map_path
from uascma.hifi.world.planner import CityPlanner, PlannerSettings, plan_delivery
from uascma.streams import Stream, named

#: the named streams of a flight's seed (:func:`flight_stream`)
FLIGHT_STREAMS = ("wind", "faults", "monitor", "policy")


def flight_stream(seed: int, name: str) -> Stream:
    """The stream ``name`` (one of :data:`FLIGHT_STREAMS`) of the flight of ``seed``: the named
    stream ``(seed, "flight", name)``."""
    if name not in FLIGHT_STREAMS:
        raise ValueError(f"a flight's streams are {', '.join(FLIGHT_STREAMS)}, not {name!r}")
    return named(seed, "flight", name)


@dataclass(frozen=True)
class Mission:
    """The static part of a delivery: local frame, city, nominal plan, collision raster."""

    frame: LocalFrame
    city: City
    plan: Trajectory
    heightmap: HeightMap
    start_m: np.ndarray
    destination_m: np.ndarray
    planner: PlannerSettings
    #: the key of its entry in the mission cache (:mod:`uascma.hifi.mission_cache`), if cached
    cache_key: str | None = None

    @cached_property
    def city_planner(self) -> CityPlanner:
        """A :class:`CityPlanner` over the route's box plus 500 m, built on first use, for
        emergency trajectories from anywhere along the route. Its fence raster is kept in the
        mission cache (the city's geofences in the mission's entry); a query searches the
        lattice with the compiled search (:mod:`uascma.hifi.world.lattice_kernels`), or,
        interpreted, the graph of its own box of the lattice until the boxes add up to the whole
        lattice, whose graph is then built once (:meth:`CityPlanner.box_graph`)."""

        pos = self.plan.positions
        lo = pos[:, :2].min(axis=0) - 500.0
        hi = pos[:, :2].max(axis=0) + 500.0
        bbox = (lo[0], lo[1], hi[0], hi[1])
        m = self.planner.planning_margin_m
        fence = cached_fence(self, bbox, lambda: self.city.raster(
            bbox, self.planner.raster_m, self.planner.clearance_m + m,
            self.planner.vertical_clearance_m + m))
        return CityPlanner(self.city, self.planner, bbox, fence=fence)


@lru_cache(maxsize=16)
def _mission_cached(map_path: str, height_property: str, route: tuple, planner: PlannerSettings
                    ) -> Mission:
    """The mission of a map, route and planner: from the on-disk mission cache (built and
    stored the first time, seconds), then kept in this process."""

    path = Path(map_path) if map_path else default_map_path()
    if not path.is_file():  # let City.from_geojson say what is wrong with it
        return _plan_mission(map_path, height_property, route, planner)
    return cached_mission(path, height_property, route, planner,
                          lambda: _plan_mission(map_path, height_property, route, planner),
                          Mission)


def _plan_mission(map_path: str, height_property: str, route: tuple, planner: PlannerSettings
                  ) -> Mission:
    slon, slat, salt, dlon, dlat, dalt = route
    frame = LocalFrame(0.5 * (slat + dlat), 0.5 * (slon + dlon))
    sx, sy = frame.to_local(slon, slat)
    dx, dy = frame.to_local(dlon, dlat)
    half = 0.5 * float(np.hypot(dx - sx, dy - sy)) + 1000.0
    bbox = (-half, -half, half, half)
    city = City.from_geojson(map_path or None, frame, bbox, height_key=height_property)
    start = np.array([float(sx), float(sy), salt])
    dest = np.array([float(dx), float(dy), dalt])
    plan = plan_delivery(city, start, dest, planner)
    pos = plan.positions
    lo = pos[:, :2].min(axis=0) - 200.0
    hi = pos[:, :2].max(axis=0) + 200.0
    hm = city.raster((lo[0], lo[1], hi[0], hi[1]), 1.0)
    return Mission(frame, city, plan, hm, start, dest, planner)


def build_mission(cfg: HifiConfig) -> Mission:
    """City, local frame and the nominal delivery plan of a config (cached per route)."""
    r = cfg.route
    route = (r.start_lon_deg, r.start_lat_deg, r.start_altitude_m, r.destination_lon_deg,
             r.destination_lat_deg, r.destination_altitude_m)
    return _mission_cached(cfg.city_map, cfg.height_property, route, cfg.planner)


def build_flight(cfg: HifiConfig, mission: Mission | None = None, hooks: tuple[Hook, ...] = (),
                 compiled: bool | None = None,
                 decision: Callable[[FlightSim, float], None] | None = None) -> FlightSim:
    """A ready-to-run :class:`FlightSim` for a config (wind drawn from the config's seed).

    ``decision(sim, t_s)``, if given, runs at the config's ``decision_rate_hz`` (1 Hz: the CMA's
    slot), after the EOD update of the same instant and after ``hooks``. ``compiled``: the
    flight's kernels compiled or, ``False``, interpreted (:class:`FlightSim`).
    """
    m = mission or build_mission(cfg)
    if decision is not None:
        hooks = (*hooks, PeriodicHook(decision, 1.0 / cfg.settings.decision_rate_hz))
    duration = m.plan.duration_s + cfg.settings.time_limit_margin_s + 120.0
    cached_wind_filters(cfg.wind, cfg.wind_sample_dt_s)  # no SciPy when they are cached
    wind = generate_wind(cfg.wind, duration, cfg.wind_sample_dt_s,
                         flight_stream(cfg.seed, "wind").generator())
    battery = Battery(list(cfg.packs))
    return FlightSim(cfg.airframe, battery, m.plan, wind_m_s=wind, wind_dt_s=cfg.wind_sample_dt_s,
                     wind_mean_m_s=cfg.wind.mean_m_s, heightmap=m.heightmap,
                     settings=cfg.settings, gains=cfg.gains, hooks=hooks,
                     compiled=compiled)


def fly(config: str | Path | HifiConfig | None = None, *, battery: str | None = None,
        seed: int | None = None, wind_speed_m_s: float | None = None,
        out_dir: str | Path | None = None, hooks: tuple[Hook, ...] = (),
        compiled: bool | None = None,
        decision: Callable[[FlightSim, float], None] | None = None) -> FlightRecord:
    """Fly the delivery of a config; with ``out_dir`` write the time histories (``flight.json``,
    ``log.csv``, ``seconds.csv``; the figures are :func:`uascma.report.flight.write_figures`'s).

    ``battery`` G/M/P, ``seed`` and ``wind_speed_m_s`` override the config. Raises ConfigError
    (a UascmaError) on bad input.
    """
    cfg = config if isinstance(config, HifiConfig) else load_config(config)
    cfg = cfg.with_overrides(battery=battery, seed=seed, wind_speed_m_s=wind_speed_m_s)
    m = build_mission(cfg)
    sim = build_flight(cfg, m, hooks=hooks, compiled=compiled, decision=decision)
    rec = sim.run()
    rec.extra.update(battery_health=cfg.battery_health, seed=cfg.seed,
                     wind_speed_m_s=cfg.wind.speed_m_s)
    if out_dir is not None:
        rec.save(out_dir)
    return rec


def summary_json(rec: FlightRecord) -> dict[str, Any]:
    """The ``uascma fly --json`` document."""
    keys = ("exit_status", "flight_time_s", "distance_m", "energy_wh", "min_voltage_v",
            "max_tracking_error_m", "final_soc", "wall_s", "realtime_factor")
    s = rec.summary()
    return {k: s[k] for k in keys}
