"""The paper's two transition-matrix figures, from a sweep's summaries.

- completion rate versus safe-flight rate, with 95 % Wilson bounds, one marker per policy and
  P_o (paper, "Transition matrix simulations", panel a), in the paper's reading of a safe
  flight (no Terminate) and beside it with a Terminate counted as no failure;
- mean undiscounted reward versus P_o with 2-sigma standard-error bounds (panel b).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from uascma.io import atomic_write
from uascma.readings import LABELS, check_reading

POLICY_STYLE = {
    "true-mdp": ("#1f77b4", "o", "True MDP"),
    "obs-mdp": ("#ff7f0e", "s", "Obs MDP"),
    "map-mdp": ("#2ca02c", "^", "MAP MDP"),
    "pomdp": ("#d62728", "D", "POMDP (SARSOP)"),
    "qmdp": ("#9467bd", "v", "QMDP"),
    "noop": ("#7f7f7f", "x", "Baseline NoOp"),
    "constrained-mdp": ("#8c564b", "P", "Constrained MDP"),
    "pomcp": ("#17becf", "*", "POMCP"),
}
BATTERY_NAMES = {"G": "good", "M": "medium", "P": "poor"}
#: policies that do not depend on the observations: shown once (at the highest P_o), as the paper
STATE_POLICIES = ("true-mdp", "noop", "constrained-mdp")


def _save(fig, out: Path) -> Path:
    fmt = out.suffix.lstrip(".").lower() or "png"
    atomic_write(out, lambda tmp: fig.savefig(tmp, format=fmt, dpi=130))
    return out


def _cells(summaries: Sequence[dict], battery: str) -> list[dict]:
    return [s for s in summaries if s["battery"] == battery]


#: the two readings of a safe flight the figures draw, the paper's first, with their axis labels
#: (:mod:`uascma.readings`): ``safe``, "terminate action avoided, landing successful" (a flight
#: ended under parachute is not safe), and ``no_failure``, a flight that did not fail (a
#: Terminate is not a failure)
READINGS = tuple(LABELS.items())


def safety_in(s: dict, reading: str) -> tuple[float, tuple[float, float]]:
    """A cell summary's safety rate and its 95 % Wilson bounds in ``reading``: the summary's
    ``safe_rate`` / ``safe_ci`` or ``no_failure_rate`` / ``no_failure_ci``."""
    check_reading(reading)
    return s[f"{reading}_rate"], tuple(s[f"{reading}_ci"])


def completion_vs_safety(summaries: Sequence[dict], battery: str, out: str | Path, *,
                         simulator: str = "Transition-matrix simulation") -> Path:
    """Completion rate against safe-flight rate, 95 % bounds, for one battery health, in both
    readings of a safe flight side by side, the paper's first (:data:`READINGS`; ``simulator``
    names the runs in the title)."""
    cells = _cells(summaries, battery)
    top = max(s["p_obs"] for s in cells)
    fig = Figure(figsize=(13, 5.5))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (reading, xlabel) in zip(axes, READINGS, strict=True):
        for s in cells:
            if s["policy"] in STATE_POLICIES and s["p_obs"] != top:
                continue
            colour, marker, label = POLICY_STYLE.get(s["policy"], ("k", "o", s["policy"]))
            (x, (xlo, xhi)), y = safety_in(s, reading), s["completion_rate"]
            ax.errorbar(x, y, xerr=[[x - xlo], [xhi - x]],
                        yerr=[[y - s["completion_ci"][0]], [s["completion_ci"][1] - y]],
                        fmt=marker, color=colour, capsize=3, markersize=7, alpha=0.9)
            tag = "" if s["policy"] in STATE_POLICIES else f" {s['p_obs']:g}"
            ax.annotate(tag, (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7,
                        color=colour)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    for policy, (colour, marker, label) in POLICY_STYLE.items():
        if any(s["policy"] == policy for s in cells):
            axes[0].plot([], [], marker, color=colour, label=label)
    axes[0].set_ylabel("original flight plan completion rate")
    runs = cells[0]["runs"] if cells else 0
    fig.suptitle(f"{simulator}, battery {BATTERY_NAMES.get(battery, battery)}"
                 f" ({runs} runs per cell, 95 % Wilson bounds; labels: P_o)", fontsize=10)
    axes[0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, Path(out))


def reward_vs_pobs(summaries: Sequence[dict], battery: str, out: str | Path, *,
                   simulator: str = "transition matrix") -> Path:
    """Mean undiscounted reward against P_o with 2-sigma bounds, for one battery health
    (``simulator`` names the runs in the title)."""
    cells = _cells(summaries, battery)
    top = max(s["p_obs"] for s in cells)
    fig = Figure(figsize=(7.5, 5.0))
    ax = fig.subplots()
    policies = [p for p in POLICY_STYLE if any(s["policy"] == p for s in cells)]
    offsets = {p: (i - (len(policies) - 1) / 2) * 0.006 for i, p in enumerate(policies)}
    for policy in policies:
        colour, marker, label = POLICY_STYLE[policy]
        rows = sorted((s for s in cells if s["policy"] == policy), key=lambda s: s["p_obs"])
        if policy in STATE_POLICIES:
            rows = [s for s in rows if s["p_obs"] == top]
        xs = [s["p_obs"] + offsets[policy] for s in rows]
        ys = [s["mean_reward"] for s in rows]
        errs = [2 * s["reward_sem"] for s in rows]
        ax.errorbar(xs, ys, yerr=errs, fmt=marker + ("-" if len(rows) > 1 else ""),
                    color=colour, capsize=3, label=label)
    ax.set_xlabel("observation accuracy P_o")
    ax.set_ylabel("mean undiscounted reward")
    ax.set_title(f"Mean reward ({simulator}), battery {BATTERY_NAMES.get(battery, battery)} "
                 "(2 x standard error of the mean)")
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, Path(out))
