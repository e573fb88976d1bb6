"""Figures of a flight: 3-D path over the buildings, top-down map, time series.

Every map figure carries the OpenStreetMap attribution (ODbL) of the default map. Figures are
drawn on :class:`matplotlib.figure.Figure` objects (no global figure state, no backend switch).
"""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from uascma.hifi.vehicle.flight import FlightRecord
from uascma.hifi.world.city import OSM_ATTRIBUTION, City
from uascma.io import save_figure
from uascma.report.faults import figure_faults

if TYPE_CHECKING:
    from uascma.hifi.diagnosis.faults import FaultMonitor
    from uascma.hifi.mission import Mission


def _near_route(mission: Mission, route_xy: np.ndarray, dist_m: float) -> list[int]:
    line = shapely.LineString(route_xy)
    zone = line.buffer(dist_m)
    idx = mission.city.intersecting(zone)
    return sorted(int(i) for i in idx)


def add_map_attribution(fig: Figure, city: City) -> None:
    """Write the OpenStreetMap (ODbL) notice on a figure of ``city`` when its map is OSM's."""
    source = city.source.lower()
    if "osm" in source or "openstreetmap" in source:
        fig.text(0.99, 0.005, f"Map data {OSM_ATTRIBUTION}", ha="right", va="bottom", fontsize=7,
                 color="0.3")


def add_buildings_3d(ax, city, indices, *, wall_alpha: float = 0.25,
                     roof_alpha: float = 0.4) -> None:
    """Draw the buildings ``indices`` of ``city`` as walls and roofs (capped at 200 m).

    The axes' limits must be set before: the collections are added without autoscaling, because
    matplotlib 3.11 can autoscale over the padding of ragged polygon lists and fail with NaN or
    infinite axis limits.
    """
    walls, roofs = [], []
    for i in indices:
        xy = np.asarray(city.polygons[i].simplify(1.0).exterior.coords)
        h = min(float(city.heights_m[i]), 200.0)
        roofs.append(np.column_stack([xy, np.full(len(xy), h)]))
        for a, b in pairwise(xy):
            walls.append([[a[0], a[1], 0], [b[0], b[1], 0], [b[0], b[1], h], [a[0], a[1], h]])
    ax.add_collection3d(Poly3DCollection(walls, facecolor="0.75", edgecolor="0.55",
                                         linewidths=0.1, alpha=wall_alpha, zorder=1),
                        autolim=False)
    ax.add_collection3d(Poly3DCollection(roofs, facecolor="0.6", edgecolor="0.4",
                                         linewidths=0.2, alpha=roof_alpha, zorder=2),
                        autolim=False)


def figure_map(rec: FlightRecord, mission: Mission, path: Path) -> Path:
    """Top-down map: building footprints by height, planned and flown route, start, destination."""
    plan = mission.plan.positions
    fig = Figure(figsize=(7.5, 8.5))
    ax = fig.subplots()
    idx = _near_route(mission, plan[:, :2], 400.0)
    polys = [np.asarray(mission.city.polygons[i].exterior.coords) for i in idx]
    hs = mission.city.heights_m[idx]
    pc = PolyCollection(polys, array=np.minimum(hs, 200.0), cmap="Greys", edgecolors="0.5",
                        linewidths=0.2)
    pc.set_clim(0, 200)
    ax.add_collection(pc)
    fig.colorbar(pc, ax=ax, shrink=0.6, label="roof height (m, clipped at 200)")
    ax.plot(plan[:, 0], plan[:, 1], color="tab:blue", lw=1.5, label="nominal plan")
    flown = rec.log[:, 1:3]
    ax.plot(flown[:, 0], flown[:, 1], color="tab:orange", lw=1.0, ls="--", label="flown")
    ax.plot(*plan[0, :2], "g^", ms=9, label="start")
    ax.plot(*plan[-1, :2], "r*", ms=12, label="destination")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"Delivery flight: {rec.exit_status.value}, {rec.distance_m:.0f} m")
    ax.legend(loc="upper left", fontsize=8)
    pad = 150.0
    ax.set_xlim(plan[:, 0].min() - pad, plan[:, 0].max() + pad)
    ax.set_ylim(plan[:, 1].min() - pad, plan[:, 1].max() + pad)
    add_map_attribution(fig, mission.city)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    return path


def figure_3d(rec: FlightRecord, mission: Mission, path: Path) -> Path:
    """3-D flight path over the buildings within 120 m of the route."""
    plan = mission.plan.positions
    fig = Figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw the path over the buildings
    ax.set_xlim(plan[:, 0].min() - 120.0, plan[:, 0].max() + 120.0)
    ax.set_ylim(plan[:, 1].min() - 120.0, plan[:, 1].max() + 120.0)
    ax.set_zlim(0, 200)
    add_buildings_3d(ax, mission.city, _near_route(mission, plan[:, :2], 100.0))
    ax.plot(plan[:, 0], plan[:, 1], plan[:, 2], color="m", lw=2.5, label="nominal plan",
            zorder=10)
    fl = rec.log[:, 1:4]
    ax.plot(fl[:, 0], fl[:, 1], fl[:, 2], color="tab:orange", lw=1, ls="--", label="flown",
            zorder=11)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("altitude (m)")
    ax.set_zlim(0, 200)
    xr = np.ptp(plan[:, 0]) + 240.0
    yr = np.ptp(plan[:, 1]) + 240.0
    ax.set_box_aspect((xr, yr, 3.0 * 200.0))  # altitude exaggerated 3x
    ax.legend(loc="upper left")
    ax.view_init(elev=30, azim=-125)
    add_map_attribution(fig, mission.city)
    save_figure(fig, path, dpi=120)
    return path


def figure_timeseries(rec: FlightRecord, path: Path) -> Path:
    """Altitude, speed, rotor speeds, current, voltage, SoC, EOD and remaining flight time."""
    t = rec.column("t_s")
    fig = Figure(figsize=(11, 10))
    axs = fig.subplots(4, 2, sharex=True)
    axs = axs.ravel()
    axs[0].plot(t, rec.column("z_m"), label="flown")
    axs[0].plot(t, rec.column("zref_m"), ls="--", label="plan")
    axs[0].set_ylabel("altitude (m)")
    axs[0].legend(fontsize=8)
    v = rec.log[:, 4:7]
    axs[1].plot(t, np.linalg.norm(v, axis=1))
    axs[1].set_ylabel("speed (m/s)")
    for k in range(rec.n_rotors):
        axs[2].plot(t, rec.column(f"rotor_speed_{k + 1}"), lw=0.8, label=f"rotor {k + 1}")
    axs[2].set_ylabel("rotor speed (rad/s)")
    axs[2].legend(fontsize=6, ncol=3)
    axs[3].plot(t, rec.column("tracking_error_m"))
    axs[3].set_ylabel("tracking error (m)")
    axs[4].plot(t, rec.column("current_a"))
    axs[4].set_ylabel("current (A)")
    axs[5].plot(t, rec.column("voltage_v"))
    axs[5].set_ylabel("terminal voltage (V)")
    axs[6].plot(t, rec.column("soc"))
    axs[6].set_ylabel("state of charge")
    ts = rec.second("t_s")
    axs[7].plot(ts, rec.second("t_eod_s"), label="EOD (s)")
    axs[7].plot(ts, rec.second("t_remaining_s"), label="remaining flight time (s)")
    axs[7].set_ylabel("time (s)")
    axs[7].legend(fontsize=8)
    for a in axs[6:]:
        a.set_xlabel("time (s)")
    for a in axs:
        a.grid(alpha=0.3)
    fig.suptitle(f"{rec.exit_status.value}: {rec.flight_time_s:.1f} s, {rec.energy_wh:.2f} Wh")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def write_figures(rec: FlightRecord, mission: Mission, out_dir: str | Path, *,
                  monitor: FaultMonitor | None = None) -> list[Path]:
    """The figures of ``uascma fly --out``: ``path_3d.png``, ``map_top.png`` and
    ``timeseries.png`` into ``out_dir``, and with the flight's fault ``monitor`` also
    ``faults.png`` (:func:`uascma.report.faults.figure_faults`)."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    paths = [figure_3d(rec, mission, d / "path_3d.png"),
             figure_map(rec, mission, d / "map_top.png"),
             figure_timeseries(rec, d / "timeseries.png")]
    if monitor is not None:
        paths.append(figure_faults(monitor, d / "faults.png"))
    return paths
