"""Two campaigns side by side: the same cells' completion and safety rates with their 95 %
intervals, and the gaps between them.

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


def campaign_summaries(folder: str | Path) -> tuple[list[dict], dict]:
    """The per-cell summaries and the metadata of a campaign folder."""

    with open_existing(folder) as store:
        return cell_summaries(store), store.campaign_meta()


def comparison_rows(a: Sequence[dict], b: Sequence[dict]) -> list[dict]:
    """Per (battery, policy, P_o) with runs in both: each side's completion and safety rates
    with their 95 % intervals, and the gaps ``b - a``."""
    index = {(s["battery"], s["policy"], round(s["p_obs"], 9)): s for s in a if s["runs"]}
    rows = []
    for s in b:
        t = index.get((s["battery"], s["policy"], round(s["p_obs"], 9)))
        if t is None or not s["runs"]:
            continue
        rows.append({
            "battery": s["battery"], "policy": s["policy"], "p_obs": s["p_obs"],
            "a_runs": t["runs"], "b_runs": s["runs"],
            "a_completion": t["completion_rate"], "a_completion_ci": t["completion_ci"],
            "b_completion": s["completion_rate"], "b_completion_ci": s["completion_ci"],
            "a_safety": t["safety_rate"], "a_safety_ci": t["safety_ci"],
            "b_safety": s["safety_rate"], "b_safety_ci": s["safety_ci"],
            "completion_gap": s["completion_rate"] - t["completion_rate"],
            "safety_gap": s["safety_rate"] - t["safety_rate"],
        })
    rows.sort(key=lambda r: ("GMP".index(r["battery"]), r["policy"], -r["p_obs"]))
    return rows


def gap_summary(rows: Sequence[dict]) -> dict:
    """Mean absolute gaps over the cells, and how many cells' 95 % intervals do not overlap."""
    if not rows:
        return {"cells": 0}

    def disjoint(r: dict, metric: str) -> bool:
        a, b = r[f"a_{metric}_ci"], r[f"b_{metric}_ci"]
        return a[1] < b[0] or b[1] < a[0]

    return {
        "cells": len(rows),
        "mean_abs_completion_gap": float(np.mean([abs(r["completion_gap"]) for r in rows])),
        "mean_abs_safety_gap": float(np.mean([abs(r["safety_gap"]) for r in rows])),
        "completion_disjoint": sum(disjoint(r, "completion") for r in rows),
        "safety_disjoint": sum(disjoint(r, "safety") for r in rows),
    }


def _rate(rate: float, ci: Sequence[float]) -> str:
    return f"{rate:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


def comparison_markdown(rows: Sequence[dict], labels: tuple[str, str] = ("A", "B")) -> str:
    """:func:`comparison_rows` as a Markdown table, then the :func:`gap_summary` line."""
    a, b = labels
    out = [f"| battery | policy | P_o | completion, {a} | completion, {b} | safe, {a} | "
           f"safe, {b} | runs ({a} / {b}) |", "|---|---|---:|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['battery']} | {r['policy']} | {r['p_obs']:g} | "
                   f"{_rate(r['a_completion'], r['a_completion_ci'])} | "
                   f"{_rate(r['b_completion'], r['b_completion_ci'])} | "
                   f"{_rate(r['a_safety'], r['a_safety_ci'])} | "
                   f"{_rate(r['b_safety'], r['b_safety_ci'])} | "
                   f"{r['a_runs']} / {r['b_runs']} |")
    g = gap_summary(rows)
    if g["cells"]:
        out += ["", f"{g['cells']} cells; mean |{b} - {a}|: completion "
                f"{g['mean_abs_completion_gap']:.3f}, safety {g['mean_abs_safety_gap']:.3f}; "
                f"95 % intervals disjoint in {g['completion_disjoint']} cells (completion) and "
                f"{g['safety_disjoint']} (safety)."]
    return "\n".join(out) + "\n"


__all__ = ["campaign_summaries", "comparison_markdown", "comparison_rows", "gap_summary"]
