"""The completion-versus-failure trade-off of the safety-constrained policy.

One curve: the constrained policy's verified P(complete the original plan) against its verified
P(failure) as the bound delta varies (every point of it is the best completion any policy can
reach at that failure probability). On the same axes, the paper's policies: the exactly verified
ones (True MDP, Baseline NoOp, Obs MDP at each P_o) as filled markers, and, when given, Monte
Carlo estimates of the belief-based ones (MAP MDP, POMDP) with 95 % Wilson bounds as open
markers.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from uascma.report.tmat import BATTERY_NAMES, POLICY_STYLE, _save


def tradeoff_figure(curve: Sequence[dict], points: Sequence[dict], out: str | Path, *,
                    battery: str, horizon: str = "whole flight") -> Path:
    """Draw the trade-off into ``out`` (.png, .svg or .pdf).

    Args:
        curve: :func:`uascma.analysis.verify.tradeoff_curve`'s rows.
        points: one dict per policy point: ``policy``, ``p_failure``, ``p_complete``, optional
            ``p_obs``, ``monte_carlo`` (bool) and, for Monte Carlo points, ``failure_ci`` and
            ``completion_ci`` (``[low, high]``).
        battery: the battery health, for the title.
        horizon: what the probabilities cover, for the axis labels.
    """
    fig = Figure(figsize=(7.5, 5.5))
    ax = fig.subplots()
    xs = [c["p_failure"] for c in curve]
    ys = [c["p_complete"] for c in curve]
    ax.plot(xs, ys, "-", color="black", lw=1.8, label="constrained MDP (max completion s.t. "
            "P(failure) <= delta)", zorder=2)
    ax.plot(xs, ys, ".", color="black", ms=4, zorder=2)
    labelled = set()
    # the True MDP last and as a ring: at P_o = 1 the Obs MDP lands on the same point
    points = sorted(points, key=lambda p: p["policy"] == "true-mdp")
    for p in points:
        colour, marker, label = POLICY_STYLE.get(p["policy"], ("k", "o", p["policy"]))
        mc = bool(p.get("monte_carlo"))
        key = (p["policy"], mc)
        name = label + (" (Monte Carlo)" if mc else "")
        kwargs: dict[str, Any] = {"color": colour, "marker": marker, "ms": 8, "linestyle": "none",
                  "label": None if key in labelled else name, "zorder": 3}
        if mc:
            x, y = p["p_failure"], p["p_complete"]
            ax.errorbar(x, y, xerr=[[x - p["failure_ci"][0]], [p["failure_ci"][1] - x]],
                        yerr=[[y - p["completion_ci"][0]], [p["completion_ci"][1] - y]],
                        mfc="none", capsize=3, **kwargs)
        elif p["policy"] == "true-mdp":
            ax.plot(p["p_failure"], p["p_complete"], **{**kwargs, "ms": 13, "mfc": "none",
                                                          "mew": 2})
        else:
            ax.plot(p["p_failure"], p["p_complete"], **kwargs)
        labelled.add(key)
        if p.get("p_obs") is not None:
            ax.annotate(f"{p['p_obs']:g}", (p["p_failure"], p["p_complete"]),
                        textcoords="offset points", xytext=(6, -10), fontsize=7, color=colour)
    ax.set_xscale("symlog", linthresh=1e-4)
    ax.set_xlabel(f"P(failure), {horizon}")
    ax.set_ylabel(f"P(original plan completed), {horizon}")
    ax.set_title(f"Completion vs failure, {BATTERY_NAMES.get(battery, battery)} battery "
                 "(numbers: P_o)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="center right")  # the lower corners hold Obs MDP points
    fig.tight_layout()
    _save(fig, Path(out))
    return Path(out)
