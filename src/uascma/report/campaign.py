"""The report of a campaign folder: the paper's figures, every cell's table, an HTML page.

``make_report(folder)`` writes into ``folder/report/``: per battery health the completion-vs-
safety and reward-vs-P_o figures (paper: "Original Flight Plan Completion Rate vs Safety",
transition matrix panels a and b), the completion and safety rates by battery health at P_o 0.6,
0.8 and 1.0 (paper: "CMA Performance based on Battery Health"), ``summary.md`` and a
self-contained ``report.html`` (figures embedded, so the page can be mailed or archived).
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from uascma.campaign.spec import parse_spec
from uascma.campaign.store import open_existing
from uascma.campaign.summary import cell_summaries
from uascma.errors import ModelFileError
from uascma.io import atomic_write, atomic_write_text, read_bytes
from uascma.report.tmat import (
    BATTERY_NAMES,
    POLICY_STYLE,
    READINGS,
    completion_vs_safety,
    reward_vs_pobs,
    safety_in,
)

#: The paper's figures each of ours corresponds to.
PAPER_FIGURES = {
    "completion_vs_safety": "Figs. 'Original mission completion rate versus the rate of safe "
                            "flights' (poor, medium, good battery) and transition matrix (a)",
    "reward_vs_pobs": "Transition matrix simulations (b): average undiscounted reward",
    "rates_by_battery": "Fig. 'Safety rate and original flight plan completion rate over "
                        "different battery health conditions'",
}


def rates_by_battery(summaries: Sequence[dict], p_obs: float, out: Path, *,
                     simulator: str = "") -> Path:
    """Completion and safety rate per battery health and policy at one P_o, 95 % bounds, the
    safety in both readings, the paper's first (``simulator`` names the runs in the title)."""
    cells = [s for s in summaries if abs(s["p_obs"] - p_obs) < 1e-9 and s["runs"]]
    batteries = [b for b in "GMP" if any(s["battery"] == b for s in cells)]
    policies = [p for p in POLICY_STYLE if any(s["policy"] == p for s in cells)]
    fig = Figure(figsize=(15, 4.2))
    axes = fig.subplots(1, 3, sharey=True)
    width = 0.8 / max(1, len(policies))
    panels = [(axes[0], "completion", "original flight plan completion rate"),
              *((ax, reading, label) for ax, (reading, label) in zip(axes[1:], READINGS,
                                                                     strict=True))]
    for ax, metric, title in panels:
        for k, policy in enumerate(policies):
            colour, _, label = POLICY_STYLE[policy]
            xs, ys, lo, hi = [], [], [], []
            for i, b in enumerate(batteries):
                cell = next((s for s in cells if s["battery"] == b and s["policy"] == policy),
                            None)
                if cell is None:
                    continue
                rate, (low, high) = ((cell["completion_rate"], cell["completion_ci"])
                                     if metric == "completion" else safety_in(cell, metric))
                xs.append(i + (k - (len(policies) - 1) / 2) * width)
                ys.append(rate)
                lo.append(rate - low)
                hi.append(high - rate)
            ax.bar(xs, ys, width=width, color=colour, label=label, yerr=[lo, hi], capsize=2)
        ax.set_xticks(range(len(batteries)), [BATTERY_NAMES[b] for b in batteries])
        ax.set_title(title, fontsize=10)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{simulator + ': ' if simulator else ''}by battery health, P_o = {p_obs:g} "
                 "(95 % Wilson bounds)")
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    return out


def _cell_table_md(summaries: Sequence[dict]) -> str:
    lines = ["| battery | policy | P_o | runs | errors | completion [95 %] | safe, the paper's "
             "(no Terminate) [95 %] | no failure [95 %] | mean reward (2 SEM) |",
             "|---|---|---:|---:|---:|---|---|---|---|"]
    for s in sorted(summaries, key=lambda s: ("GMP".index(s["battery"]), -s["p_obs"],
                                              s["policy"])):
        if not s["runs"]:
            lines.append(f"| {s['battery']} | {s['policy']} | {s['p_obs']:g} | 0 | "
                         f"{s['errors']} | | | | |")
            continue
        rates = " | ".join(f"{r:.3f} [{lo:.3f}, {hi:.3f}]"
                           for r, (lo, hi) in (safety_in(s, name) for name, _ in READINGS))
        lines.append(
            f"| {s['battery']} | {s['policy']} | {s['p_obs']:g} | {s['runs']} | {s['errors']} | "
            f"{s['completion_rate']:.3f} [{s['completion_ci'][0]:.3f}, "
            f"{s['completion_ci'][1]:.3f}] | {rates} | "
            f"{s['mean_reward']:.2f} ({2 * s['reward_sem']:.2f}) |")
    return "\n".join(lines) + "\n"


def make_report(folder: str | Path) -> Path:
    """Write the figures, ``summary.md`` and ``report.html``; returns the HTML's path."""
    folder = Path(folder)
    with open_existing(folder) as store:
        meta = store.campaign_meta()
        summaries = cell_summaries(store)
    spec = parse_spec(meta["spec"])
    out = folder / "report"
    out.mkdir(exist_ok=True)
    done = [s for s in summaries if s["runs"]]
    figures: list[tuple[str, Path]] = []
    hifi = spec.simulator == "hifi"
    for battery in [b for b in "GMP" if any(s["battery"] == b for s in done)]:
        figures.append(("completion_vs_safety", completion_vs_safety(
            done, battery, out / f"completion_vs_safety_{battery}.png",
            simulator="High-fidelity simulation" if hifi else "Transition-matrix simulation")))
        figures.append(("reward_vs_pobs", reward_vs_pobs(
            done, battery, out / f"reward_vs_pobs_{battery}.png",
            simulator="high fidelity" if hifi else "transition matrix")))
    for p in (0.6, 0.8, 1.0):
        if any(abs(s["p_obs"] - p) < 1e-9 for s in done):
            figures.append(("rates_by_battery", rates_by_battery(
                done, p, out / f"rates_by_battery_po{p:g}.png",
                simulator="High fidelity" if hifi else "Transition matrix")))

    table = _cell_table_md(summaries)
    md = [f"# Campaign {spec.name!r} ({spec.simulator})", "",
          f"{sum(s['runs'] for s in summaries)} runs in {len(summaries)} cells; package "
          f"{meta.get('version')}, model config sha256 {meta.get('config_sha256', '')[:12]}.", "",
          "## Figures", ""]
    for kind, path in figures:
        md.append(f"- `{path.name}`: {PAPER_FIGURES[kind]}")
    md += ["", "## Cells", "", table]
    atomic_write_text(out / "summary.md", "\n".join(md))

    body = [f"<h1>Campaign {html.escape(spec.name)} ({html.escape(spec.simulator)})</h1>",
            f"<p>{sum(s['runs'] for s in summaries)} runs in {len(summaries)} cells.</p>"]
    for kind, path in figures:
        data = base64.b64encode(read_bytes(path, what="figure", error=ModelFileError)).decode()
        body.append(f"<figure><img alt='{html.escape(path.stem)}' src='data:image/png;base64,"
                    f"{data}'><figcaption>{html.escape(path.name)}: "
                    f"{html.escape(PAPER_FIGURES[kind])}</figcaption></figure>")
    body.append("<h2>Cells</h2>" + markdown_table_html(table))
    body.append("<h2>Campaign spec</h2><pre>" + html.escape(json.dumps(meta["spec"], indent=2))
                + "</pre>")
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>uascma "
            f"campaign {html.escape(spec.name)}</title><style>body{{font-family:sans-serif;"
            "max-width:1100px;margin:auto}}img{max-width:100%}table{border-collapse:collapse;"
            "font-size:13px}td,th{border:1px solid #ccc;padding:2px 6px}</style></head><body>"
            + "\n".join(body) + "</body></html>\n")
    return atomic_write_text(out / "report.html", page)


def markdown_table_html(table: str) -> str:
    """A Markdown table (header, rule, rows) as an HTML table, cells escaped."""
    rows = [r.strip().strip("|").split("|") for r in table.strip().splitlines()]
    head, body = rows[0], rows[2:]
    out = ["<table><tr>" + "".join(f"<th>{html.escape(c.strip())}</th>" for c in head) + "</tr>"]
    for row in body:
        out.append("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in row) + "</tr>")
    return "".join(out) + "</table>"
