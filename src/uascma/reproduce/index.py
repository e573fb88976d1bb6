"""The index of a ``uascma reproduce`` folder: ``report.html`` and ``summary.md``.

With them: ``model/`` (the structure figures, :mod:`uascma.report.model_figures`) and
``claims.json`` (the claims ledger, :mod:`uascma.claims`), a section of both pages.

Every figure of the paper our system covers is shown under the label and caption of the paper's
figure it corresponds to (:data:`uascma.report.paper_figures.PAPER_FIGURES`; the page does not
reproduce the paper's own figure), embedded in the page (self-contained: it can be mailed or
archived), next to the table of transition-matrix against high-fidelity rates per cell (the gap
the paper's discussion attributes to the abstracted transition model) and the MDP's headline
results.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from uascma import __version__
from uascma.claims.ledger import evaluate_folder
from uascma.errors import ModelFileError
from uascma.io import (
    MAX_DOCUMENT_BYTES,
    atomic_write_json,
    atomic_write_text,
    read_bytes,
    read_json,
)
from uascma.report.campaign import markdown_table_html
from uascma.report.compare import campaign_summaries, comparison_markdown, comparison_rows
from uascma.report.model_figures import write_model_figures
from uascma.report.paper_figures import NOT_COVERED, OSM_NOTICE, PAPER_FIGURES, missing_figures
from uascma.reproduce.manifest import read_manifest


def write_index(folder: str | Path, *, quick: bool) -> Path:
    """Write ``report.html`` and ``summary.md`` into a reproduce folder; returns the HTML path.

    Figures a step did not produce (see :func:`missing_figures`) are listed as missing.
    """

    folder = Path(folder)
    ledger = _model_figures_and_ledger(folder)
    missing = missing_figures(folder)
    tmat, tmat_meta = campaign_summaries(folder / "tmat")
    hifi, hifi_meta = campaign_summaries(folder / "hifi")
    table = comparison_markdown(comparison_rows(tmat, hifi),
                                ("matrix", "high fidelity"))

    steps = read_manifest(folder / "steps.json").get("steps", {})
    explain = read_json(folder / "mdp" / "explain.json", max_bytes=MAX_DOCUMENT_BYTES,
                        what="MDP explanation", error=ModelFileError)
    case = read_json(folder / "case-study" / "flight.json", max_bytes=MAX_DOCUMENT_BYTES,
                     what="flight summary", error=ModelFileError)
    mode = "quick" if quick else "full (the paper's sizes)"
    hifi_runs = sum(s["runs"] for s in hifi)
    tmat_runs = sum(s["runs"] for s in tmat)
    errors = sum(s["errors"] for s in hifi) + sum(s["errors"] for s in tmat)

    md = [f"# uascma reproduce ({mode})", "",
          f"uascma {__version__}. Transition-matrix campaign {tmat_meta['spec']['name']!r}: "
          f"{tmat_runs} runs; high-fidelity campaign {hifi_meta['spec']['name']!r}: "
          f"{hifi_runs} flights; {errors} runs raised (see the campaigns' reports).", "",
          "## Our figures, under the paper's figure labels and captions", "",
          "| paper | what | our files |", "|---|---|---|"]
    for label, what, files in PAPER_FIGURES:
        cells = ", ".join(f"`{f}`" + (" (missing)" if f in missing else "") for f in files)
        md.append(f"| {label} | {what} | {cells} |")
    md += ["", "Not reproduced as figures:", ""]
    md += [f"- {label}: {why}" for label, why in NOT_COVERED]
    md += ["", f"## Q-values in {explain['state']} (MDP)", ""]
    md += [f"- {q['action']}: {q['q_value']:.4f}{' (optimal)' if q['optimal'] else ''}"
           for q in explain["q_values"]]
    md += ["", "## Case study", "",
           f"{case['exit_status']} after {case['flight_time_s']:.1f} s; safe: {case['safe']}, "
           f"no failure: {case.get('no_failure')}; "
           f"actions: " + ", ".join(f"{a} at {t:g} s" for t, a in _changes(case["actions"])), "",
           "## Transition matrix vs high fidelity (rates with 95 % Wilson intervals)", "", table,
           ledger.markdown("##") if ledger is not None else "", "## Steps", ""]
    md += [f"- {name}: {info.get('seconds', '?')} s" for name, info in steps.items()]
    md += ["", OSM_NOTICE, ""]
    atomic_write_text(folder / "summary.md", "\n".join(md))

    body = [f"<h1>uascma reproduce ({html.escape(mode)})</h1>",
            f"<p>uascma {html.escape(__version__)}: {tmat_runs} transition-matrix runs, "
            f"{hifi_runs} high-fidelity flights, {errors} runs raised. Campaign reports: "
            "<a href='tmat/report/report.html'>transition matrix</a>, "
            "<a href='hifi/report/report.html'>high fidelity</a>.</p>",
            "<h2>Our figures, under the paper's figure labels and captions</h2>"]
    for label, what, files in PAPER_FIGURES:
        body.append(f"<section><h3>{html.escape(label)}: {html.escape(what)}</h3>")
        for f in files:
            if f in missing:
                body.append(f"<p class='missing'>{html.escape(f)}: not produced by this run's "
                            "campaigns</p>")
                continue
            data = base64.b64encode(read_bytes(folder / f, what="figure",
                                               error=ModelFileError)).decode()
            body.append(f"<figure><img alt='{html.escape(f)}' src='data:image/png;base64,{data}'>"
                        f"<figcaption>{html.escape(f)}</figcaption></figure>")
        body.append("</section>")
    body.append("<h2>Not reproduced as figures</h2><ul>" + "".join(
        f"<li>{html.escape(label)}: {html.escape(why)}</li>" for label, why in NOT_COVERED)
        + "</ul>")
    body.append(f"<h2>Q-values in {html.escape(explain['state'])} (MDP)</h2><ul>" + "".join(
        f"<li>{html.escape(q['action'])}: {q['q_value']:.4f}"
        f"{' (optimal)' if q['optimal'] else ''}</li>" for q in explain["q_values"]) + "</ul>")
    body.append("<h2>Transition matrix vs high fidelity</h2><p>Rates with 95 % Wilson "
                "intervals, per cell present in both campaigns.</p>" + markdown_table_html(table))
    if ledger is not None:
        body.append(ledger.html())
    body.append("<h2>Campaign specs</h2><pre>" + html.escape(json.dumps(
        {"tmat": tmat_meta["spec"], "hifi": hifi_meta["spec"]}, indent=2)) + "</pre>")
    body.append(f"<footer><p>{html.escape(OSM_NOTICE)}</p></footer>")
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>uascma "
            "reproduce</title><style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
            "img{max-width:100%}table{border-collapse:collapse;font-size:13px}"
            "td,th{border:1px solid #ccc;padding:2px 6px}</style></head><body>"
            + "\n".join(body) + "</body></html>\n")
    return atomic_write_text(folder / "report.html", page)


def _model_figures_and_ledger(folder: Path):
    """Draw the structure figures (``model/``, from the paper's config and the executive's
    source) and evaluate the claims ledger, written to ``claims.json``; returns the ledger."""

    write_model_figures(folder / "model")
    ledger = evaluate_folder(folder)
    atomic_write_json(folder / "claims.json", ledger.as_json())
    return ledger


def _changes(actions: Sequence[Sequence]) -> list[tuple[float, str]]:
    """The (time, action) pairs where the executed action changes, NoOp at the start left out."""
    out, prev = [], "NoOp"
    for t, a in actions:
        if a != prev:
            out.append((float(t), a))
            prev = a
    return out


__all__ = ["write_index"]
