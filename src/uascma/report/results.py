"""Publish a ``uascma reproduce`` folder in the docs: ``docs/paper-results.md`` and
``docs/results/`` (the figures that correspond to the paper's, the claims ledger as Markdown and
JSON, the transition-matrix vs high-fidelity table), with the command, the commit and the date.

``python -m uascma.report.results paper-run docs`` (the databases stay in the folder).
"""

from __future__ import annotations

import datetime as _dt
import shutil
import subprocess
import sys
from pathlib import Path

from uascma.claims.ledger import evaluate_folder
from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, atomic_write_json, atomic_write_text, read_json
from uascma.report.compare import campaign_summaries, comparison_markdown, comparison_rows
from uascma.report.paper_figures import PAPER_FIGURES

#: the command that made the folder (written on the page)
COMMAND = "uascma reproduce --out paper-run"


def _commit(repo: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo,
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def publish(folder: str | Path, docs: str | Path, *, command: str = COMMAND,
            commit: str | None = None, note: str = "") -> Path:
    """Write the results page and its files; returns the page's path."""

    folder, docs = Path(folder), Path(docs)
    results = docs / "results"
    figures = results / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    ledger = evaluate_folder(folder)
    atomic_write_json(results / f"claims-{ledger.model}.json", ledger.as_json())
    atomic_write_text(results / f"claims-{ledger.model}.md", ledger.markdown("#"))
    tmat, tmat_meta = campaign_summaries(folder / "tmat")
    hifi, hifi_meta = campaign_summaries(folder / "hifi")
    table = comparison_markdown(comparison_rows(tmat, hifi), ("matrix", "high fidelity"))
    atomic_write_text(results / "tmat-vs-hifi.md", table)
    steps = read_json(folder / "steps.json", max_bytes=MAX_DOCUMENT_BYTES,
                      what="reproduction manifest", error=ModelFileError)
    commit = commit or _commit(docs.resolve().parent)
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d")
    counts = ledger.counts()

    fig_lines = []
    for label, what, files in PAPER_FIGURES:
        if not files[0].startswith(("tmat/", "hifi/", "model/", "mdp/")):
            continue  # the case study's figures are on the case-study page
        shown = []
        for f in files:
            src = folder / f
            if src.exists():
                name = f.replace("/report/", "-").replace("/", "-")
                shutil.copyfile(src, figures / name)
                shown.append(f"![{label}: {f}](results/figures/{name})")
        if shown:
            fig_lines += [f"### {label}: {what}", "", *shown, ""]

    runs = {sim: sum(s["runs"] for s in rows) for sim, rows in (("tmat", tmat), ("hifi", hifi))}
    page = [
        "# The paper's results at the paper's sizes",
        "",
        f"Made by `{command}` (the paper's sizes: 5000 transition-matrix runs of at most 100 "
        f"steps per cell, 35 high-fidelity flights per cell) at commit `{commit}`, published on "
        f"{date} by `python -m uascma.report.results paper-run docs`. "
        f"{runs['tmat']} transition-matrix runs (campaign `{tmat_meta['spec']['name']}`), "
        f"{runs['hifi']} high-fidelity flights (campaign `{hifi_meta['spec']['name']}`). Step "
        "times on the shared 2-core machine: "
        + ", ".join(f"{k} {v.get('seconds', '?')} s" for k, v in steps["steps"].items())
        + (f". {note}" if note else "."),
        "",
        "The quick run's report (`uascma reproduce --quick`) is described in "
        "[Campaigns and reproduce](campaigns.md); this page is the full one. The same "
        "transition-matrix claims decided on `paper.toml` and on the fitted `paper-fit.toml`, "
        "side by side, are in [the open numbers, fitted]"
        "(fit.md#the-ledgers-transition-matrix-claims-both-configs); how often each claim holds "
        "across the plausible range of the open numbers is in "
        "[robustness of the findings](robustness.md).",
        "",
        f"## Claims ledger: {counts['reproduced']} reproduced, {counts['not reproduced']} not "
        f"reproduced, {counts['inconclusive']} inconclusive",
        "",
        "Every finding the paper states, decided by `uascma claims paper-run` "
        "(`src/uascma/claims/`). The tests, their numbers and the evidence of each mechanism "
        f"are in [claims-{ledger.model}.json](results/claims-{ledger.model}.json); the table "
        f"alone: [claims-{ledger.model}.md](results/claims-{ledger.model}.md).",
        "",
        ledger.markdown("###").split("\n", 2)[2],
        "## Transition matrix vs high fidelity",
        "",
        "Completion and safety rates with 95 % Wilson intervals, per cell both campaigns hold "
        "([tmat-vs-hifi.md](results/tmat-vs-hifi.md)).",
        "",
        table,
        "## The figures",
        "",
        "Each under the label of the paper's figure it corresponds to.",
        "",
        *fig_lines,
    ]
    return atomic_write_text(docs / "paper-results.md", "\n".join(page))


def main(argv: list[str] | None = None) -> int:
    """``python -m uascma.report.results FOLDER DOCS [NOTE]``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (2, 3):
        print("usage: python -m uascma.report.results FOLDER DOCS [NOTE]", file=sys.stderr)
        return 2

    try:
        print(publish(args[0], args[1], note=args[2] if len(args) == 3 else ""))
    except UascmaError as exc:
        print(f"uascma: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
