"""Figures of the emergency-landing pieces: the LandASAP footprint cone (paper's footprint
figure), a map of one LandASAP decision, and the mission map with every landing site, the
LandPract checkpoints and the stored landings.

Drawn on :class:`matplotlib.figure.Figure` objects (no global figure state, no backend switch).
Every figure that shows the map carries the OpenStreetMap attribution (ODbL) when the map is the
OSM extract.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from uascma.hifi.contingency.footprint import ReachLimits, footprint
from uascma.io import save_figure
from uascma.report.flight import add_map_attribution

if TYPE_CHECKING:
    from uascma.hifi.contingency.footprint import LandASAPChoice
    from uascma.hifi.contingency.landpract import LandPractDatabase
    from uascma.hifi.world.city import City
    from uascma.hifi.world.landing_sites import LandingSite


def figure_footprint_cone(path: str | Path, speed_m_s: float = 9.0,
                          eods_s: tuple[float, ...] = (1, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20),
                          limits: ReachLimits | None = None) -> Path:
    """The paper's footprint figure: footprints for several EOD values at ``speed_m_s`` along
    +x, as a cone (x, y, EOD) on the left, cross-sections at the smallest and largest EOD on the
    right. Pure geometry (no map)."""
    lim = limits or ReachLimits.default()
    path = Path(path)
    fig = Figure(figsize=(12, 6))
    gs = fig.add_gridspec(2, 2, width_ratios=(1.3, 1.0))
    ax3 = fig.add_subplot(gs[:, 0], projection="3d")
    n = max(len(eods_s) - 1, 1)
    colors = [(0.1 + 0.8 * i / n, 0.3, 0.9 - 0.8 * i / n) for i in range(len(eods_s))]
    for t, c in zip(eods_s, colors, strict=True):
        fp = footprint(np.zeros(2), np.array([speed_m_s, 0.0]), float(t), lim, 144)
        xy = np.asarray(fp.polygon.exterior.coords)
        ax3.plot(xy[:, 0], xy[:, 1], np.full(len(xy), t), color=c, lw=1.2)
    ax3.plot([0], [0], [0], "k^")
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("EOD (s)")
    ax3.set_title(f"Reachable footprint, initial velocity {speed_m_s:g} m/s along +x")
    for row, t in enumerate((eods_s[0], eods_s[-1])):
        ax = fig.add_subplot(gs[row, 1])
        fp = footprint(np.zeros(2), np.array([speed_m_s, 0.0]), float(t), lim, 144)
        xy = np.asarray(fp.polygon.exterior.coords)
        ax.fill(xy[:, 0], xy[:, 1], color="tab:blue", alpha=0.3)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue")
        ax.plot(0, 0, "k^", label="vehicle")
        ax.annotate("", xy=(speed_m_s * 0.5, 0), xytext=(0, 0),
                    arrowprops=dict(arrowstyle="->", color="k"))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"EOD {t:g} s: x {xy[:, 0].min():.1f} to {xy[:, 0].max():.1f} m, "
                     f"y +-{xy[:, 1].max():.1f} m", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    fig.text(0.01, 0.01, f"a_lon {lim.longitudinal_accel_m_s2:g} m/s^2, a_lat "
             f"{lim.lateral_accel_m_s2:g} m/s^2, |v| <= {lim.max_speed_m_s:g} m/s (bang-bang, "
             "one thrust direction per curve)", fontsize=7, color="0.3")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    return path


def figure_landasap_map(path: str | Path, city: City, sites: list[LandingSite],
                        choice: LandASAPChoice, position_m: np.ndarray,
                        velocity_m_s: np.ndarray, plan_xy_m: np.ndarray | None = None,
                        margin_m: float = 150.0) -> Path:
    """Top-down map around a LandASAP decision: buildings, landing sites (inside the footprint
    highlighted), the footprint, the vehicle and its velocity, the chosen landing trajectory."""
    path = Path(path)
    fp = choice.footprint.polygon
    x0, y0, x1, y1 = fp.bounds
    p = np.asarray(position_m, dtype=float)
    x0, y0 = min(x0, p[0]) - margin_m, min(y0, p[1]) - margin_m
    x1, y1 = max(x1, p[0]) + margin_m, max(y1, p[1]) + margin_m
    fig, ax = _site_map(city, (x0, y0, x1, y1), (8, 8), "0.5", 0.2)
    if plan_xy_m is not None:
        ax.plot(plan_xy_m[:, 0], plan_xy_m[:, 1], color="tab:blue", lw=1.0, label="nominal plan")
    fxy = np.asarray(fp.exterior.coords)
    ax.fill(fxy[:, 0], fxy[:, 1], color="tab:orange", alpha=0.15)
    ax.plot(fxy[:, 0], fxy[:, 1], color="tab:orange",
            label=f"footprint, EOD {choice.footprint.t_eod_s:g} s")
    sx = np.array([s.x_m for s in sites])
    sy = np.array([s.y_m for s in sites])
    box = (sx > x0) & (sx < x1) & (sy > y0) & (sy < y1)
    ins = choice.footprint.contains(sx, sy) & box
    ax.plot(sx[box & ~ins], sy[box & ~ins], ".", color="0.55", ms=3, label="landing sites")
    ax.plot(sx[ins], sy[ins], ".", color="tab:green", ms=5, label="sites inside the footprint")
    tr = choice.trajectory.positions
    ax.plot(tr[:, 0], tr[:, 1], color="tab:red", lw=1.5,
            label=f"LandASAP landing, RM {choice.reachability_margin:.2f}")
    ax.plot(choice.site.x_m, choice.site.y_m, "r*", ms=14, label=f"site {choice.site.id}")
    ax.plot(p[0], p[1], "k^", ms=8, label="vehicle")
    v = np.asarray(velocity_m_s, dtype=float)
    ax.annotate("", xy=(p[0] + 4 * v[0], p[1] + 4 * v[1]), xytext=(p[0], p[1]),
                arrowprops=dict(arrowstyle="->", color="k"))
    return _save_site_map(fig, ax, city, (x0, y0, x1, y1), path)


def figure_landpract_map(path: str | Path, city: City, plan_xy_m: np.ndarray,
                         sites: list[LandingSite], database: LandPractDatabase | None = None,
                         margin_m: float = 250.0) -> Path:
    """Top-down map of the mission: buildings, the nominal plan, every landing site (by source),
    the LandPract checkpoints and the stored emergency landings from them (the paper's
    top-down map and its LandPract figure in one)."""
    path = Path(path)
    xy = np.asarray(plan_xy_m, dtype=float)
    x0, y0 = xy.min(axis=0) - margin_m
    x1, y1 = xy.max(axis=0) + margin_m
    fig, ax = _site_map(city, (x0, y0, x1, y1), (9, 8.5), "0.6", 0.1)
    layers: tuple[tuple[str, dict[str, Any], str], ...] = (
        ("roofs", dict(color="tab:olive", ms=2, alpha=0.6), "flat-roof sites"),
        ("castagno", dict(color="tab:green", ms=3.5), "Castagno & Atkins rooftop sites"))
    for src, style, label in layers:
        pts = np.array([[s.x_m, s.y_m] for s in sites if s.source == src]).reshape(-1, 2)
        keep = ((pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1))
        if keep.any():
            ax.plot(pts[keep, 0], pts[keep, 1], ".", label=f"{label} ({int(keep.sum())})",
                    **style)
    ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.6, label="nominal plan")
    ax.plot(*xy[0], "g^", ms=9, label="start")
    ax.plot(*xy[-1], "bs", ms=8, label="destination")
    if database is not None:
        for k, e in enumerate(database.entries):
            tr = e.trajectory.positions
            ax.plot(tr[:, 0], tr[:, 1], color="tab:red", lw=0.6, alpha=0.7,
                    label="stored emergency landings" if k == 0 else None)
        cp = np.array([c.position_m[:2] for c in database.checkpoints])
        ax.plot(cp[:, 0], cp[:, 1], "r*", ms=13, mec="k", mew=0.5,
                label=f"checkpoints ({len(cp)})")
    return _save_site_map(fig, ax, city, (x0, y0, x1, y1), path,
                          "Route, landing sites and the LandPract database")


def _site_map(city: City, bounds: tuple[float, float, float, float],
              figsize: tuple[float, float], edgecolors: str, linewidths: float
              ) -> tuple[Figure, Any]:
    """A top-down map's figure and axes with the buildings inside ``bounds`` (x0, y0, x1, y1),
    shaded by roof height, and its colour bar."""
    fig = Figure(figsize=figsize)
    ax = fig.subplots()
    idx = city.intersecting(shapely.box(*bounds))
    polys = [np.asarray(city.polygons[i].exterior.coords) for i in idx]
    pc = PolyCollection(polys, array=np.minimum(city.heights_m[idx], 200.0), cmap="Greys",
                        edgecolors=edgecolors, linewidths=linewidths)
    pc.set_clim(0, 200)
    ax.add_collection(pc)
    fig.colorbar(pc, ax=ax, shrink=0.6, label="roof height (m, clipped at 200)")
    return fig, ax


def _save_site_map(fig: Figure, ax: Any, city: City, bounds: tuple[float, float, float, float],
                   path: Path, title: str | None = None) -> Path:
    """A map with landing sites framed to ``bounds`` (x0, y0, x1, y1), its legend, ``title``
    and credits (the map's licence, the sites' sources), saved."""
    x0, y0, x1, y1 = bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper left", fontsize=8)
    if title is not None:
        ax.set_title(title)
    add_map_attribution(fig, city)
    fig.text(0.01, 0.005, "Landing sites: Castagno & Atkins (MIT, pymultiastar) and flat roofs",
             ha="left", va="bottom", fontsize=7, color="0.3")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    return path
