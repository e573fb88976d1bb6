"""The index of a ``uascma reproduce`` folder: ``report.html`` and ``summary.md``.

With them: ``model/`` (the structure figures, :mod:`uascma.report.model_figures`) and
``claims.json`` (the claims ledger, :mod:`uascma.claims`), a section of both pages.

Every figure of the paper our system covers is listed with the paper's figure it corresponds to
(:data:`PAPER_FIGURES`), embedded in the page (self-contained: it can be mailed or archived), next
to the table of transition-matrix against high-fidelity rates per cell (the gap the paper's
discussion attributes to the abstracted transition model) and the MDP's headline results.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from uascma import __version__
from uascma.io import atomic_write_text
from uascma.report.compare import campaign_summaries, comparison_markdown, comparison_rows

#: (paper figure label, what it shows, our files relative to the reproduce folder)
PAPER_FIGURES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("fig:top_down_mahattan", "Top-down view of Manhattan with the nominal flight path and the "
     "contingency landing sites", ("case-study/map_landing_sites.png", "case-study/map_top.png")),
    ("fig:mahattan_3D_flightTraj", "3-D Manhattan with the nominal flight path and the "
     "pre-planned checkpoints", ("case-study/flight_3d.png",)),
    ("fig:footprintEOD", "Multicopter footprint for different battery EOD values, initial "
     "velocity 9 m/s", ("case-study/footprint_cone.png",)),
    ("fig:LandPract", "Emergency landing plans from checkpoints, computed before flight",
     ("case-study/map_landing_sites.png",)),
    ("fig:RewSen", "Reward sensitivity: optimal action per risk quadrant",
     ("mdp/sensitivity.png",)),
    ("fig:EODPolicy", "EOD and remaining flight time with the policy (case study)",
     ("case-study/eod_remaining_time.png",)),
    ("fig:CurrPolicy", "Motor currents after the reconfiguration (case study)",
     ("case-study/motor_currents.png",)),
    ("fig:OptPolicy", "Time series of the contingency management policy's execution",
     ("case-study/cma_actions.png", "case-study/faults.png")),
    ("fig:LandPracPolicy", "3-D execution of the CMA MDP policy: actual and nominal plan, "
     "checkpoints", ("case-study/flight_3d.png",)),
    ("fig:FvsSP", "High fidelity: original mission completion vs safe flights, poor battery, "
     "95 % bounds", ("hifi/report/completion_vs_safety_P.png",)),
    ("fig:FvsSM", "High fidelity: completion vs safety, medium battery",
     ("hifi/report/completion_vs_safety_M.png",)),
    ("fig:FvsSG", "High fidelity: completion vs safety, good battery",
     ("hifi/report/completion_vs_safety_G.png",)),
    ("fig:ObsMissSafety", "High fidelity: safety and completion rates by battery health at "
     "P_o 0.6, 0.8 and 1.0", ("hifi/report/rates_by_battery_po0.6.png",
                             "hifi/report/rates_by_battery_po0.8.png",
                             "hifi/report/rates_by_battery_po1.png")),
    ("fig:tmat1", "Transition matrix: completion vs safety, 95 % bounds (the paper shows poor "
     "battery; we draw every battery health)", ("tmat/report/completion_vs_safety_P.png",
                                                 "tmat/report/completion_vs_safety_M.png",
                                                 "tmat/report/completion_vs_safety_G.png")),
    ("fig:tmat2", "Transition matrix: average undiscounted reward, 2-sigma bounds",
     ("tmat/report/reward_vs_pobs_P.png", "tmat/report/reward_vs_pobs_M.png",
      "tmat/report/reward_vs_pobs_G.png")),
    # drawn from the config's factor graph and the executive's source (report/model_figures.py)
    ("fig:BayesNet", "State transition graph of the CMA MDP: state factors at t and t+1, the "
     "action, the end states", ("model/bayes_net.png",)),
    ("fig:DecompDDN", "Decomposed DDN: battery health and RM, motor health and MM, completion, "
     "failure", ("model/ddn.png",)),
    ("fig:systemDiag", "System diagram: what the CMA executive calls each second",
     ("model/system_diagram.png",)),
)
#: figures of the paper that are not results of our system, and why
NOT_COVERED = (
    ("fig:oneStateOptim", "a diagram; its Q-values are in mdp/explain.json and below"),
)
OSM_NOTICE = ("Map data (c) OpenStreetMap contributors, available under the Open Database "
              "License (ODbL), openstreetmap.org/copyright.")


def missing_figures(folder: str | Path) -> list[str]:
    """The files of :data:`PAPER_FIGURES` a reproduce folder does not hold (a campaign spec
    without P_o 0.6 cells has no figure for them, for example)."""
    return sorted({f for _, _, files in PAPER_FIGURES for f in files
                   if not (Path(folder) / f).exists()})


def write_index(folder: str | Path, *, quick: bool) -> Path:
    """Write ``report.html`` and ``summary.md`` into a reproduce folder; returns the HTML path.

    Figures a step did not produce (see :func:`missing_figures`) are listed as missing.
    """
    from uascma.report.campaign import markdown_table_html

    folder = Path(folder)
    ledger = _model_figures_and_ledger(folder)
    missing = missing_figures(folder)
    tmat, tmat_meta = campaign_summaries(folder / "tmat")
    hifi, hifi_meta = campaign_summaries(folder / "hifi")
    table = comparison_markdown(comparison_rows(tmat, hifi),
                                ("matrix", "high fidelity"))
    from uascma.reproduce import read_manifest

    steps = read_manifest(folder / "steps.json").get("steps", {})
    explain = json.loads((folder / "mdp" / "explain.json").read_text())
    case = json.loads((folder / "case-study" / "flight.json").read_text())
    mode = "quick" if quick else "full (the paper's sizes)"
    hifi_runs = sum(s["runs"] for s in hifi)
    tmat_runs = sum(s["runs"] for s in tmat)
    errors = sum(s["errors"] for s in hifi) + sum(s["errors"] for s in tmat)

    md = [f"# uascma reproduce ({mode})", "",
          f"uascma {__version__}. Transition-matrix campaign {tmat_meta['spec']['name']!r}: "
          f"{tmat_runs} runs; high-fidelity campaign {hifi_meta['spec']['name']!r}: "
          f"{hifi_runs} flights; {errors} runs raised (see the campaigns' reports).", "",
          "## The paper's figures and ours", "", "| paper | what | our files |", "|---|---|---|"]
    for label, what, files in PAPER_FIGURES:
        cells = ", ".join(f"`{f}`" + (" (missing)" if f in missing else "") for f in files)
        md.append(f"| {label} | {what} | {cells} |")
    md += ["", "Not reproduced as figures:", ""]
    md += [f"- {label}: {why}" for label, why in NOT_COVERED]
    md += ["", f"## Q-values in {explain['state']} (MDP)", ""]
    md += [f"- {q['action']}: {q['q_value']:.4f}{' (optimal)' if q['optimal'] else ''}"
           for q in explain["q_values"]]
    md += ["", "## Case study", "",
           f"{case['exit_status']} after {case['flight_time_s']:.1f} s; safe: {case['safe']}; "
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
            "<h2>The paper's figures and ours</h2>"]
    for label, what, files in PAPER_FIGURES:
        body.append(f"<section><h3>{html.escape(label)}: {html.escape(what)}</h3>")
        for f in files:
            if f in missing:
                body.append(f"<p class='missing'>{html.escape(f)}: not produced by this run's "
                            "campaigns</p>")
                continue
            data = base64.b64encode((folder / f).read_bytes()).decode()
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
    from uascma.claims.ledger import evaluate_folder
    from uascma.io import atomic_write_json
    from uascma.report.model_figures import write_model_figures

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


__all__ = ["NOT_COVERED", "PAPER_FIGURES", "missing_figures", "write_index"]
