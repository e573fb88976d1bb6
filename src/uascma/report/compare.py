"""Two campaigns side by side: the same cells' completion and safety rates (both readings of a
safe flight, the paper's first) with their 95 % intervals, and the gaps between them.

Used for the transition-matrix vs high-fidelity table of ``uascma reproduce`` (the gap the paper's
discussion attributes to the abstracted transition model) and by ``uascma compare`` for any two
campaign folders (the paper's model against a calibrated one, say).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uascma.campaign.store import open_existing
from uascma.campaign.summary import cell_summaries
from uascma.readings import NAMES


def campaign_summaries(folder: str | Path) -> tuple[list[dict], dict]:
    """The per-cell summaries and the metadata of a campaign folder."""

    with open_existing(folder) as store:
        return cell_summaries(store), store.campaign_meta()


def comparison_rows(a: Sequence[dict], b: Sequence[dict]) -> list[dict]:
    """Per (battery, policy, P_o) with runs in both: each side's completion rate and safety
    rate in both readings (``safe``, the paper's, and ``no_failure``; :mod:`uascma.readings`)
    with their 95 % intervals, and the gaps ``b - a``."""
    index = {(s["battery"], s["policy"], round(s["p_obs"], 9)): s for s in a if s["runs"]}
    rows = []
    for s in b:
        t = index.get((s["battery"], s["policy"], round(s["p_obs"], 9)))
        if t is None or not s["runs"]:
            continue
        row = {"battery": s["battery"], "policy": s["policy"], "p_obs": s["p_obs"],
               "a_runs": t["runs"], "b_runs": s["runs"]}
        for metric, key in _METRICS:
            row.update({f"a_{metric}": t[f"{key}_rate"], f"a_{metric}_ci": t[f"{key}_ci"],
                        f"b_{metric}": s[f"{key}_rate"], f"b_{metric}_ci": s[f"{key}_ci"],
                        f"{metric}_gap": s[f"{key}_rate"] - t[f"{key}_rate"]})
        rows.append(row)
    rows.sort(key=lambda r: ("GMP".index(r["battery"]), r["policy"], -r["p_obs"]))
    return rows


#: the compared rates: the row's name of each and the summary's key
_METRICS = (("completion", "completion"), *((name, name) for name in NAMES))


def gap_summary(rows: Sequence[dict]) -> dict:
    """Mean absolute gaps over the cells, and how many cells' 95 % intervals do not overlap,
    per rate (completion, and safety in both readings)."""
    if not rows:
        return {"cells": 0}

    def disjoint(r: dict, metric: str) -> bool:
        a, b = r[f"a_{metric}_ci"], r[f"b_{metric}_ci"]
        return a[1] < b[0] or b[1] < a[0]

    out: dict = {"cells": len(rows)}
    for metric, _ in _METRICS:
        out[f"mean_abs_{metric}_gap"] = float(np.mean([abs(r[f"{metric}_gap"]) for r in rows]))
    for metric, _ in _METRICS:
        out[f"{metric}_disjoint"] = sum(disjoint(r, metric) for r in rows)
    return out


def _rate(rate: float, ci: Sequence[float]) -> str:
    return f"{rate:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


#: the column heads of the two readings
_HEADS = {"safe": "safe (paper's)", "no_failure": "no failure"}


def comparison_markdown(rows: Sequence[dict], labels: tuple[str, str] = ("A", "B")) -> str:
    """:func:`comparison_rows` as a Markdown table, then the :func:`gap_summary` line."""
    a, b = labels
    heads = ["completion", *(_HEADS[name] for name in NAMES)]
    out = ["| battery | policy | P_o | " + " | ".join(f"{h}, {x}" for h in heads for x in (a, b))
           + f" | runs ({a} / {b}) |", "|---|---|---:|" + "---|" * (2 * len(heads) + 1)]
    for r in rows:
        rates = " | ".join(_rate(r[f"{x}_{m}"], r[f"{x}_{m}_ci"])
                           for m, _ in _METRICS for x in ("a", "b"))
        out.append(f"| {r['battery']} | {r['policy']} | {r['p_obs']:g} | {rates} | "
                   f"{r['a_runs']} / {r['b_runs']} |")
    g = gap_summary(rows)
    if g["cells"]:
        gaps = ", ".join(f"{_HEADS.get(m, m)} {g[f'mean_abs_{m}_gap']:.3f}" for m, _ in _METRICS)
        apart = ", ".join(f"{g[f'{m}_disjoint']} ({_HEADS.get(m, m)})" for m, _ in _METRICS)
        out += ["", f"{g['cells']} cells; mean |{b} - {a}|: {gaps}; 95 % intervals disjoint "
                f"in {apart} cells."]
    return "\n".join(out) + "\n"


__all__ = ["campaign_summaries", "comparison_markdown", "comparison_rows", "gap_summary"]
