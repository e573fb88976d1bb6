"""Readable views of a solved CMA MDP: the policy table and the reward-sensitivity figure."""

from __future__ import annotations

from pathlib import Path

from uascma.io import atomic_write
from uascma.model.states import END_STATES, FEATURES, REGIONS, STATE_INDEX
from uascma.pomdp.mdpsolvers import MDPPolicy

#: Quadrant colours of the paper's sensitivity figure.
REGION_COLOURS = {
    "safe": "#2ca02c",
    "hazardous": "#1f77b4",
    "critical": "#f2d21b",
    "hyper-critical": "#d62728",
}


def policy_document(mdp, policy: MDPPolicy, info) -> dict:
    """The ``uascma solve mdp --json`` document: states, actions, the policy, its values and the
    solver's diagnostics (``info``: a :class:`uascma.pomdp.solve_info.SolveInfo`)."""
    return {
        "states": list(mdp.states),
        "actions": list(mdp.actions),
        "policy": policy.as_mapping(),
        "value": {s: float(v) for s, v in zip(mdp.states, policy.values, strict=True)},
        "iterations": info.iterations,
        "bellman_residual": info.bellman_residual,
        "algorithm": info.algorithm,
        "policy_loss_bound": info.policy_loss_bound,
        "discount": mdp.discount,
    }


def policy_table(policy: MDPPolicy) -> str:
    """The optimal action and value of every state, grouped by battery health and flight status."""
    lines = []
    for bh in FEATURES["BH"]:
        lines.append(f"Battery health {bh}")
        for fs in FEATURES["FS"]:
            lines.append(f"  flight status {fs}")
            lines.append(f"    {'MH':<4}{'MM':<5}{'RM':<5}{'action':<11}{'value':>10}")
            for mh in FEATURES["MH"]:
                for mm in FEATURES["MM"]:
                    for rm in FEATURES["RM"]:
                        s = STATE_INDEX[f"{fs}|{mh}|{mm}|{bh}|{rm}"]
                        action = policy.action_names[policy.actions[s]]
                        lines.append(f"    {mh:<4}{mm:<5}{rm:<5}{action:<11}"
                                     f"{policy.values[s]:>10.4f}")
        lines.append("")
    lines.append("End states")
    for name in END_STATES:
        s = STATE_INDEX[name]
        lines.append(f"    {name:<14}{policy.action_names[policy.actions[s]]:<11}"
                     f"{policy.values[s]:>10.4f}")
    return "\n".join(lines)


def sensitivity_grid(policy: MDPPolicy, flight_status: str = "N") -> dict:
    """``{(BH, MH): {(MM, RM): action}}`` for the quadrants of the sensitivity figure."""
    grid = {}
    for bh in FEATURES["BH"]:
        for mh in FEATURES["MH"]:
            grid[bh, mh] = {
                (mm, rm): policy.action_name(f"{flight_status}|{mh}|{mm}|{bh}|{rm}")
                for (mm, rm) in REGIONS
            }
    return grid


def sensitivity_figure(policy: MDPPolicy, out: str | Path, *, flight_status: str = "N",
                       title: str | None = None) -> Path:
    """Draw the paper's reward-sensitivity picture and write it to ``out`` (PNG, SVG or PDF).

    One panel per battery health (columns) and motor health (rows); each panel is the 2 x 2
    grid of MM x RM quadrants coloured safe / hazardous / critical / hyper-critical, with the
    optimal action written in each quadrant.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.patches import Patch, Rectangle

    grid = sensitivity_grid(policy, flight_status)
    bhs, mhs = FEATURES["BH"], FEATURES["MH"]
    names = {"G": "good", "M": "medium", "P": "poor"}
    fig, axes = plt.subplots(len(mhs), len(bhs), figsize=(9.5, 8.5), squeeze=False)
    for col, bh in enumerate(bhs):
        for row, mh in enumerate(mhs):
            ax = axes[row][col]
            for (mm, rm), region in REGIONS.items():
                x = FEATURES["RM"].index(rm)
                y = FEATURES["MM"].index(mm)
                ax.add_patch(Rectangle((x, y), 1, 1, facecolor=REGION_COLOURS[region],
                                       edgecolor="white", linewidth=2, alpha=0.85))
                ax.text(x + 0.5, y + 0.5, grid[bh, mh][mm, rm], ha="center", va="center",
                        fontsize=10, fontweight="bold")
            ax.set_xlim(0, 2)
            ax.set_ylim(0, 2)
            ax.set_xticks([0.5, 1.5], ["RM < 0", "RM >= 0"])
            ax.set_yticks([0.5, 1.5], ["MM < 0", "MM >= 0"])
            ax.set_aspect("equal")
            if row == 0:
                ax.set_title(f"battery {names[bh]} ({bh})")
            if col == 0:
                ax.set_ylabel(f"motor {mh}\n\nMM", fontsize=10)
    handles = [Patch(color=c, label=r) for r, c in REGION_COLOURS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False)
    fig.suptitle(title or f"Optimal action per risk quadrant (flight status {flight_status})")
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    out = Path(out)
    fmt = out.suffix.lstrip(".").lower() or "png"
    atomic_write(out, lambda tmp: fig.savefig(tmp, format=fmt, dpi=130))
    plt.close(fig)
    return out
