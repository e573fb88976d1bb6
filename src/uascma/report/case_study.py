"""The figures of the paper's CMA case study (``uascma case-study --out DIR``), drawn from what
:func:`uascma.cma.case_study.run_case_study` returns: the EOD against the remaining flight time,
the motor currents, the action timeline over the abstract state, the 3-D flight with the
checkpoints and the landing site, and the flight's own map, time series, fault and landing
figures.

Drawn on :class:`matplotlib.figure.Figure` objects (no global figure state, no backend switch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from matplotlib.figure import Figure

from uascma.io import save_figure
from uascma.model.states import ACTIONS
from uascma.report.faults import figure_faults
from uascma.report.flight import (
    add_buildings_3d,
    add_map_attribution,
    figure_map,
    figure_timeseries,
)
from uascma.report.landing import figure_footprint_cone, figure_landpract_map


def _marks(rec, ex) -> list[tuple[float, str]]:
    out = []
    s = rec.extra
    for key, label in (("spall_time_s", "spall"), ("jam_time_s", "jam"),
                       ("jam_detected_s", "IMM detection")):
        if s.get(key) is not None:
            out.append((float(s[key]), label))
    for d in ex.decisions:
        if d.executed != "NoOp":
            out.append((d.t_s, d.executed))
    return out


def _vlines(ax, marks) -> None:
    for t, label in marks:
        ax.axvline(t, color="k", lw=0.7, ls="--")
        ax.text(t, 1.0, f" {label}", rotation=90, va="top", ha="left", fontsize=7,
                transform=ax.get_xaxis_transform())


def _finish(fig, title: str, path) -> Path:
    """Title ``fig``, lay it out and save it at ``path`` (110 dpi); the path."""
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return Path(path)


def figure_eod(rec, ex, path) -> Path:
    """EOD and remaining flight time (paper, fig. EODPolicy), with RM below."""
    fig = Figure(figsize=(9, 6))
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    t = rec.second("t_s")
    ax.plot(t, rec.second("t_eod_s"), label="t_EOD (s)", color="tab:blue")
    ax.plot(t, rec.second("t_remaining_s"), label="remaining flight time (s)", color="tab:red")
    ax.set_ylabel("time (s)")
    ax.legend(loc="lower left", fontsize=8)
    ax2.plot(t, np.clip(rec.second("reachability_margin"), -1, 1), color="tab:purple")
    ax2.axhline(0, color="0.5", lw=0.6)
    ax2.set_ylabel("RM")
    ax2.set_xlabel("time (s)")
    for a in (ax, ax2):
        _vlines(a, _marks(rec, ex))
        a.grid(alpha=0.3)
    return _finish(fig, "EOD and remaining flight time", path)


def figure_currents(rec, mon, ex, path) -> Path:
    """Motor currents (paper, fig. CurrPolicy) and the battery current."""
    cur = np.asarray(mon.motor_current_log)
    fig = Figure(figsize=(9, 5))
    ax = fig.subplots()
    for k in range(cur.shape[1] - 1):
        ax.plot(cur[:, 0], cur[:, 1 + k], lw=1.0, label=f"motor {k + 1}")
    ax.plot(rec.second("t_s"), rec.second("current_a"), color="k", lw=0.8, alpha=0.5,
            label="battery (total)")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("current (A)")
    ax.legend(ncol=4, fontsize=7)
    _vlines(ax, _marks(rec, ex))
    ax.grid(alpha=0.3)
    return _finish(fig, "Motor currents (reconfiguration to a quadrotor after the jam)", path)


def figure_actions(rec, ex, path) -> Path:
    """The CMA action timeline (paper, fig. OptPolicy) over the abstract state's features: the
    whole flight on the left, the seconds around the first contingency action on the right."""

    ds = ex.decisions
    t = np.array([d.t_s for d in ds])
    acts = [d.t_s for d in ds if d.executed != "NoOp"]
    t_c = acts[0] if acts else float(t[-1])
    fig = Figure(figsize=(12, 6.5))
    axs = fig.subplots(4, 2, sharex="col", height_ratios=(2, 1, 1, 1), width_ratios=(1.4, 1))
    panels = ((None, ACTIONS, lambda d: ACTIONS.index(d.executed), "action"),
              (0, ("N", "ELPract", "ELASAP"), None, "FS"), (1, ("NF", "SF", "JF"), None, "MH"),
              (4, ("RM0", "RM1"), None, "RM"))
    marks = _marks(rec, ex)
    for col in (0, 1):
        for row, (i, vals, fn, label) in enumerate(panels):
            ax = axs[row, col]
            y = [fn(d) if fn else vals.index(d.state.split("|")[i]) for d in ds]
            ax.step(t, y, where="post", color="tab:blue" if row == 0 else "tab:gray",
                    marker=".", ms=3 if col else 1)
            ax.set_yticks(range(len(vals)), vals)
            ax.set_ylim(-0.5, len(vals) - 0.5)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
            _vlines(ax, marks if col else marks[:1] + marks[-1:])
        axs[3, col].set_xlabel("time (s)")
    axs[0, 1].set_xlim(t_c - 25.0, t_c + 15.0)
    return _finish(fig, f"CMA policy ({rec.extra.get('policy')}): executed action and the "
                   "abstract state", path)


def figure_flight_3d(rec, ex, mission, path) -> Path:
    """3-D flight over the buildings (paper, fig. LandPracPolicy): actual and nominal plan,
    checkpoints (red stars), the landing site."""

    plan = mission.plan.positions
    fl = rec.log[:, 1:4]
    fig = Figure(figsize=(10, 7.5))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False
    zone = shapely.LineString(plan[:, :2]).buffer(90.0).union(
        shapely.LineString(fl[:, :2]).buffer(90.0))
    idx = mission.city.intersecting(zone)
    ax.set_autoscale_on(False)
    ax.set_xlim(plan[:, 0].min() - 100.0, plan[:, 0].max() + 100.0)
    ax.set_ylim(plan[:, 1].min() - 100.0, plan[:, 1].max() + 100.0)
    ax.set_zlim(0, 200)
    add_buildings_3d(ax, mission.city, idx, wall_alpha=0.2, roof_alpha=0.35)
    ax.plot(plan[:, 0], plan[:, 1], plan[:, 2], color="m", lw=2.0, label="nominal flight plan",
            zorder=10)
    ax.plot(fl[:, 0], fl[:, 1], fl[:, 2], color="tab:blue", lw=1.5, label="actual flight",
            zorder=11)
    cps = np.array([c.position_m for c in ex.landing.database.checkpoints])
    ax.scatter(cps[:, 0], cps[:, 1], cps[:, 2], marker="*", s=120, color="red",
               edgecolors="k", label="checkpoints", zorder=12)
    ch = ex.landing_choice
    if ch is not None:
        ax.scatter([ch["x_m"]], [ch["y_m"]], [ch["altitude_m"]], marker="s", s=60,
                   color="tab:green", edgecolors="k", label=f"landing site {ch['id']}",
                   zorder=13)
        if "checkpoint" in ch:
            c = ex.landing.database.checkpoints[ch["checkpoint"]].position_m
            ax.scatter([c[0]], [c[1]], [c[2]], marker="*", s=300, color="yellow",
                       edgecolors="red", label="checkpoint used by LandPract", zorder=14)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("altitude (m)")
    ax.set_box_aspect((np.ptp(plan[:, 0]) + 200.0, np.ptp(plan[:, 1]) + 200.0, 600.0))
    ax.legend(loc="upper left", fontsize=8)
    ax.view_init(elev=32, azim=-125)
    add_map_attribution(fig, mission.city)
    save_figure(fig, path, dpi=120)
    return Path(path)


def write_case_figures(rec, mon, ex, mission, out_dir) -> list[Path]:
    """The case study's figures into ``out_dir``."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    # the flight's own 2-D figures of `uascma fly --out`; its 3-D one is flight_3d.png here,
    # with the checkpoints and the landing site
    return [
        figure_map(rec, mission, d / "map_top.png"),
        figure_timeseries(rec, d / "timeseries.png"),
        figure_faults(mon, d / "faults.png", ex.abstraction.epoch_states()),
        figure_eod(rec, ex, d / "eod_remaining_time.png"),
        figure_currents(rec, mon, ex, d / "motor_currents.png"),
        figure_actions(rec, ex, d / "cma_actions.png"),
        figure_flight_3d(rec, ex, mission, d / "flight_3d.png"),
        figure_landpract_map(d / "map_landing_sites.png", mission.city,
                             mission.plan.positions[:, :2], ex.landing.sites,
                             ex.landing.database),
        figure_footprint_cone(d / "footprint_cone.png", 9.0),
    ]


__all__ = ["figure_actions", "figure_currents", "figure_eod", "figure_flight_3d",
           "write_case_figures"]
