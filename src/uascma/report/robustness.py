"""The figures of a robustness sweep (:mod:`uascma.analysis.robustness`), from its result
document: which open parameter decides each claim (a heat map of total Sobol indices) and the
Sobol indices of each output.

Drawn on :class:`matplotlib.figure.Figure` objects (no global figure state, no backend switch).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from uascma.io import atomic_write


def heatmap_figure(doc: Mapping[str, Any]) -> Figure:
    """Claims x parameters: total Sobol index of each claim's verdict (1 = reproduced). A cell
    at or below the claim's noise floor (:func:`uascma.analysis.robustness.noise_floor`, the
    index the run seed alone reaches) is greyed and hatched; a cell above it whose 95 %
    bootstrap interval still reaches the floor carries a white dot (not resolved at this
    many base samples); the run seed's own column is framed. The label gives the share of
    models where the claim holds and where it is inconclusive, and the floor."""
    sob = doc["sobol"]
    names = sob["parameters"]
    noise = sob.get("noise")
    claims = [k for k in sob["indices"] if k.startswith("claim.")]
    zeros = {"ST": [0.0] * len(names)}
    mat = np.array([[max(0.0, v) for v in (sob["indices"][c] or zeros)["ST"]] for c in claims])
    floors = [(sob["indices"][c] or {}).get("floor") for c in claims]
    confs = [(sob["indices"][c] or {}).get("ST_conf") for c in claims]
    fig = Figure(figsize=(max(10, 0.32 * len(names) + 4), 0.45 * len(claims) + 3))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.clip(mat, 0, 1), aspect="auto", cmap="viridis", vmin=0, vmax=1)
    for i, floor in enumerate(floors):
        if floor is None:
            continue
        conf = confs[i]
        for j in range(len(names)):
            if mat[i, j] <= floor:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.82",
                                       edgecolor="0.55", hatch="///", linewidth=0))
            elif conf is not None and mat[i, j] - conf[j] <= floor:
                ax.plot([j], [i], "o", color="white", markersize=3)
    if noise in names:
        j = names.index(noise)
        ax.add_patch(Rectangle((j - 0.5, -0.5), 1, len(claims), fill=False, edgecolor="red",
                               linewidth=1.5))
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=7)
    frac = doc["claims"]

    def label(c: str) -> str:
        f = frac[c[6:]]
        share = f.get("inconclusive_share")
        tail = "" if share is None else f", {share:.0%} inconclusive"
        floor = (sob["indices"][c] or {}).get("floor")
        tail += "" if floor is None else f"; floor {floor:.2f}"
        return f"{c[6:]} ({f['fraction']:.0%} hold{tail})"

    ax.set_yticks(range(len(claims)), [label(c) for c in claims], fontsize=8)
    fig.colorbar(im, ax=ax, label="total Sobol index of the verdict")
    ax.set_title("Which open number decides each claim\nhatched: at or below the noise floor "
                 f"(the index of the dummy {noise or 'run seed'}, framed); dot: above it, but "
                 "its 95 % bootstrap interval reaches it", fontsize=9)
    fig.tight_layout()
    return fig


def outputs_figure(doc: Mapping[str, Any]) -> Figure:
    """First-order and total Sobol indices of each output, one panel each."""
    sob = doc["sobol"]
    names = sob["parameters"]
    outputs = [k.removeprefix("output.") for k in sob["indices"] if k.startswith("output.")]
    fig = Figure(figsize=(12, 10))
    x = np.arange(len(names))
    for k, out in enumerate(outputs, 1):
        ax = fig.add_subplot(len(outputs), 1, k)
        ind = sob["indices"][f"output.{out}"]
        if ind is None:
            continue
        ax.bar(x - 0.2, ind["S1"], 0.4, yerr=ind["S1_conf"], label="first order", capsize=1)
        ax.bar(x + 0.2, ind["ST"], 0.4, yerr=ind["ST_conf"], label="total", capsize=1)
        ax.set_ylabel(out, fontsize=8)
        ax.set_xticks(x, names if k == len(outputs) else [""] * len(names), rotation=90,
                      fontsize=7)
        if k == 1:
            ax.legend(fontsize=8)
    fig.suptitle("Sobol indices of the outputs per open parameter")
    fig.tight_layout()
    return fig


def write_figures(doc: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """``heatmap.png`` and ``sobol.png`` (PNG, 110 dpi, each written atomically) into
    ``out_dir`` when the document has its Sobol indices (a complete design), else nothing."""
    if doc.get("sobol") is None:
        return []
    out = Path(out_dir)
    paths = []
    for name, fig in (("heatmap.png", heatmap_figure(doc)), ("sobol.png", outputs_figure(doc))):
        def save(tmp: Path, fig: Figure = fig) -> None:
            fig.savefig(tmp, format="png", dpi=110)

        paths.append(atomic_write(out / name, save))
    return paths


__all__ = ["heatmap_figure", "outputs_figure", "write_figures"]
