"""Publish a ``uascma reproduce`` folder in the docs: ``docs/paper-results.md`` and
``docs/results/`` (the figures that correspond to the paper's, the claims ledger of each model
config as Markdown and JSON, the transition-matrix vs high-fidelity table), with the command,
the commit, the date and the digest of the inputs the run was computed from
(``docs/results/inputs.json``, :mod:`uascma.report.inputs`).

``python -m uascma.report.results paper-run docs [--force]`` (the databases stay in the
folder). The folder is one config's run or, made by ``uascma reproduce --configs A,B``, one
folder per config (``configs.json``); the first config's run gives the table and the figures,
every config its ledger. A run whose recorded inputs (``inputs.json``) are not the code's, or
that was resumed by other code, is refused unless ``--force`` says to publish it anyway (its
own digest is then the one stamped, so the staleness test still fails).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uascma.claims.decide import REPRODUCED
from uascma.claims.ledger import evaluate_folder
from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, atomic_write_json, atomic_write_text, read_json
from uascma.report.compare import campaign_summaries, comparison_markdown, comparison_rows
from uascma.report.counterfactuals import (
    COUNTERFACTUALS,
    build_matrix,
    matrix_markdown,
    variant_folders,
)
from uascma.report.inputs import (
    PUBLISH_TIME_PARTS,
    PUBLISHED_CONFIGS,
    digest_of,
    read_run_inputs,
    run_inputs,
    run_time_changes,
    spec_path,
)
from uascma.report.paper_figures import PAPER_FIGURES

#: the commands that make the published folder and publish it (written on the page, and by the
#: staleness test when the page is stale)
COMMAND = "uascma reproduce --out paper-run --configs " + ",".join(PUBLISHED_CONFIGS)
PUBLISH_COMMAND = "python -m uascma.report.results paper-run docs"
#: the file of a reproduce folder that lists its configs' folders (``uascma reproduce --configs``)
CONFIGS_FILE = "configs.json"


def run_folders(folder: str | Path) -> list[tuple[str, Path]]:
    """The runs of a reproduce folder, ``(config name, folder)``: the folders of
    ``configs.json``, or the folder itself (named by its ``steps.json``, default ``paper``)."""

    folder = Path(folder)
    if (folder / CONFIGS_FILE).exists():
        doc = read_json(folder / CONFIGS_FILE, max_bytes=MAX_DOCUMENT_BYTES,
                        what="reproduction's configs", error=ModelFileError)
        names = doc.get("configs") if isinstance(doc, dict) else None
        if not (isinstance(names, list) and names and all(
                isinstance(n, str) and n and Path(n).name == n for n in names)):
            raise UascmaError(f"{folder / CONFIGS_FILE}: not a list of configs (expected "
                              "{\"configs\": [names]})")
        return [(name, folder / name) for name in names]
    steps = folder / "steps.json"
    manifest = (read_json(steps, max_bytes=MAX_DOCUMENT_BYTES, what="reproduction manifest",
                          error=ModelFileError) if steps.exists() else {})
    name = manifest.get("config") if isinstance(manifest, dict) else None
    return [(name if isinstance(name, str) else "paper", folder)]


def _recorded_inputs(folder: Path, none_recorded: str, counts: Callable[[str], bool]
                     ) -> tuple[dict[str, Any], list[str]]:
    """The inputs recorded in a run's folder (an error ``no inputs.json`` followed by
    ``none_recorded`` when there are none) and, sorted, the parts that ``counts`` of those a
    resume of the run changed."""
    rec = read_run_inputs(folder)
    if rec is None:
        raise UascmaError(f"{folder}: no inputs.json{none_recorded}")
    return rec, sorted({p for r in rec.get("resumed_with", []) for p in r.get("changed", [])
                        if counts(p)})


def check_run_inputs(folder: Path) -> dict[str, Any]:
    """The inputs recorded in a run's folder, checked against this code's: one error naming the
    parts that changed when they differ, when the run was resumed by other code, or when the
    folder records none. The parts of :data:`PUBLISH_TIME_PARTS` (the ledger's and the table's
    code, which run now, on the run's stores) may differ: the record returned has this code's."""

    rec, changed = _recorded_inputs(
        folder, " (the run predates the inputs record), so nothing says it was made by this "
        "code; rerun `uascma reproduce` into a new folder, or pass --force to publish it anyway",
        lambda p: p not in PUBLISH_TIME_PARTS)
    if changed:
        raise UascmaError(f"{folder}: resumed by other code or configs than the run's start "
                          f"(changed: {', '.join(changed) or '?'}), so its results mix both; "
                          "rerun `uascma reproduce` into a new folder, or pass --force")
    specs = rec.get("specs", {})
    current = run_inputs(rec.get("configs", []),
                         {sim: spec_path(name) for sim, name in specs.items()})
    changed = run_time_changes(rec["parts"], current.parts)
    if changed:
        raise UascmaError(f"{folder}: made by other code or configs than these (changed since: "
                          f"{', '.join(changed)}); rerun `uascma reproduce` into a new folder, "
                          "or pass --force to publish it anyway")
    parts = {**rec["parts"], **{p: current.parts[p] for p in PUBLISH_TIME_PARTS}}
    return {**rec, "parts": parts, "digest": digest_of(parts)}


def stamp(records: dict[str, dict[str, Any] | None], *, commit: str, forced: bool
          ) -> dict[str, Any]:
    """``docs/results/inputs.json``: the digest and parts of the published runs' inputs (the
    parts of every run, merged: a part the runs disagree on is marked so), per run its digest,
    the commit, and whether ``--force`` published it."""

    parts: dict[str, str] = {}
    for rec in records.values():
        for part, sha in (rec or {}).get("parts", {}).items():
            parts[part] = sha if parts.get(part, sha) == sha else "differs between the runs"
    complete = all(rec is not None for rec in records.values())
    first = next((rec for rec in records.values() if rec is not None), {})
    return {"digest": digest_of(parts) if complete else "not recorded",
            "parts": dict(sorted(parts.items())),
            "configs": [c for rec in records.values() for c in (rec or {}).get("configs", [])],
            "specs": first.get("specs", {}),
            "runs": {name: (rec or {}).get("digest", "not recorded")
                     for name, rec in records.items()},
            "commit": commit, "forced": forced}


def _commit(repo: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo,
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def publish(folder: str | Path, docs: str | Path, *, command: str | None = None,
            commit: str | None = None, note: str = "", force: bool = False) -> Path:
    """Write the results page and its files; returns the page's path.

    ``command``: the command written as the one that made the folder (default the
    ``uascma reproduce`` of its mode and configs); ``force``: publish a run whose recorded inputs
    are not the code's (:func:`check_run_inputs`).
    """

    folder, docs = Path(folder), Path(docs)
    runs = run_folders(folder)
    records = {name: (read_run_inputs(run) if force else check_run_inputs(run))
               for name, run in runs}
    # a counterfactual run made by other code than its base is refused before anything is written
    variants = [(doc, path, read_run_inputs(path) if force
                 else check_variant_inputs(path, records[runs[0][0]]))
                for doc, path in variant_folders(folder)]
    run = runs[0][1]  # the first config's: the table and the figures
    ledgers = [evaluate_folder(path) for _, path in runs]
    tmat, tmat_meta = campaign_summaries(run / "tmat")
    hifi, hifi_meta = campaign_summaries(run / "hifi")
    table = comparison_markdown(comparison_rows(tmat, hifi), ("matrix", "high fidelity"))
    steps = read_json(run / "steps.json", max_bytes=MAX_DOCUMENT_BYTES,
                      what="reproduction manifest", error=ModelFileError)
    quick = steps.get("mode") == "quick"
    if command is None:
        command = ("uascma reproduce" + (" --quick" if quick else "") + f" --out {folder.name}"
                   + (f" --configs {','.join(n for n, _ in runs)}" if len(runs) > 1 else ""))
    commit = commit or _commit(docs.resolve().parent)
    inputs = stamp(records, commit=commit, forced=force)
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d")

    results = docs / "results"
    figures = results / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for ledger in ledgers:
        atomic_write_json(results / f"claims-{ledger.model}.json", ledger.as_json())
        atomic_write_text(results / f"claims-{ledger.model}.md", ledger.markdown("#"))
    atomic_write_text(results / "tmat-vs-hifi.md", table)
    atomic_write_json(results / "inputs.json", inputs)
    counterfactuals = _publish_counterfactuals(folder, ledgers[0], variants, inputs, results)

    fig_lines = []
    for label, what, files in PAPER_FIGURES:
        if not files[0].startswith(("tmat/", "hifi/", "model/", "mdp/")):
            continue  # the case study's figures are on the case-study page
        shown = []
        for f in files:
            src = run / f
            if src.exists():
                name = f.replace("/report/", "-").replace("/", "-")
                shutil.copyfile(src, figures / name)
                shown.append(f"![{label}: {f}](results/figures/{name})")
        if shown:
            fig_lines += [f"### {label}: {what}", "", *shown, ""]

    counted = {sim: sum(s["runs"] for s in rows)
               for sim, rows in (("tmat", tmat), ("hifi", hifi))}
    sizes = ("the quick sizes of `configs/quick-tmat.toml` and `configs/quick-hifi.toml`, not "
             "the paper's" if quick else "the paper's sizes: 5000 transition-matrix runs of at "
             "most 100 steps per cell, 35 high-fidelity flights per cell")
    under = (f"under each of {', '.join(f'`{n}.toml`' for n, _ in runs)}" if len(runs) > 1
             else f"under `{runs[0][0]}.toml`")
    forced = (" Published with `--force`: the run's inputs are not those of the commit."
              if force else "")
    page = [
        "# The paper's results " + ("at the quick sizes" if quick else "at the paper's sizes"),
        "",
        f"Made by `{command}` ({sizes}; every step {under}) at commit `{commit}`, published on "
        f"{date} by `python -m uascma.report.results {folder.name} docs`. "
        f"{counted['tmat']} transition-matrix runs (campaign `{tmat_meta['spec']['name']}`), "
        f"{counted['hifi']} high-fidelity flights (campaign `{hifi_meta['spec']['name']}`) "
        f"under `{runs[0][0]}.toml`. Step times on the shared 2-core machine: "
        + ", ".join(f"{k} {v.get('seconds', '?')} s" for k, v in steps["steps"].items())
        + (f". {note}" if note else "."),
        "",
        f"Inputs digest `{inputs['digest'][:16]}` (the code and configs the numbers are "
        "computed from, per part in [inputs.json](results/inputs.json); "
        "`tests/test_published_results.py` fails when they change: "
        "[reproducibility](reproducibility.md#the-published-results-inputs))." + forced,
        "",
        "The quick run's report (`uascma reproduce --quick`) is described in "
        "[Campaigns and reproduce](campaigns.md); this page is the full one. The same "
        "transition-matrix claims decided on `paper.toml` and on the fitted `paper-fit.toml`, "
        "side by side, are in [the open numbers, fitted]"
        "(fit.md#the-ledgers-transition-matrix-claims-both-configs); how often each claim holds "
        "across the plausible range of the open numbers is in "
        "[robustness of the findings](robustness.md).",
        "",
        *_ledger_sections(ledgers, [path for _, path in runs], folder),
        *counterfactuals,
        "## Transition matrix vs high fidelity",
        "",
        "Completion and safety rates with 95 % Wilson intervals, per cell both campaigns hold "
        f"(under `{runs[0][0]}.toml`: [tmat-vs-hifi.md](results/tmat-vs-hifi.md)).",
        "",
        table,
        "## The figures",
        "",
        "Each under the label of the paper's figure it corresponds to.",
        "",
        *fig_lines,
    ]
    return atomic_write_text(docs / "paper-results.md", "\n".join(page))


def _shared_part(part: str) -> bool:
    """A part a counterfactual run must share with the base run it is compared with: the code
    (but the publish-time parts) and the world data; its configs and specs are its own (the
    change it makes)."""
    return (part.startswith("code:") and part not in PUBLISH_TIME_PARTS) or part == "world-data"


def check_variant_inputs(folder: Path, base: dict[str, Any] | None) -> dict[str, Any]:
    """The inputs recorded in a counterfactual run's folder, checked against its base run's
    (``base``, already checked against this code): one error naming the parts of the code that
    differ, when the run was resumed by other code, or when it records none."""
    rec, changed = _recorded_inputs(
        folder, ", so nothing says the counterfactual run was made by this code; run it again "
        "(`uascma reproduce --counterfactuals` into a new folder), or pass --force", _shared_part)
    theirs = (base or {}).get("parts", {})
    changed += [p for p, sha in rec["parts"].items() if _shared_part(p) and p in theirs
                and theirs[p] != sha and p not in changed]
    if changed:
        raise UascmaError(f"{folder}: the counterfactual run was made or resumed by other code "
                          f"than its base run (changed: {', '.join(changed)}); run it again, or "
                          "pass --force")
    return rec


def _publish_counterfactuals(folder: Path, base, variants: list[tuple[dict, Path, Any]],
                             inputs: dict[str, Any], results: Path) -> list[str]:
    """Write ``results/counterfactuals.json`` and ``.md`` when the folder holds counterfactual
    runs (``variants``: each one's ``variant.json``, folder and inputs record), stamped with the
    page's inputs digest; returns the page's section linking them (``[]``, and no stale files
    left, when there are none)."""
    if not variants:
        for suffix in (".json", ".md"):
            (results / f"{COUNTERFACTUALS}{suffix}").unlink(missing_ok=True)
        return []
    records = {doc["name"]: rec for doc, _, rec in variants}
    matrix = build_matrix(base, [(doc, evaluate_folder(path, model=doc["name"]))
                                 for doc, path, _ in variants])
    matrix["inputs"] = {"digest": inputs["digest"], "commit": inputs["commit"],
                        "variants": {n: (r or {}).get("digest", "not recorded")
                                     for n, r in records.items()}}
    stamp = (f"Inputs digest `{inputs['digest'][:16]}`, the page's ([inputs.json](inputs.json));"
             " each variant's own in [counterfactuals.json](counterfactuals.json).")
    text = matrix_markdown(matrix, "#", stamp=stamp)
    atomic_write_json(results / f"{COUNTERFACTUALS}.json", matrix)
    atomic_write_text(results / f"{COUNTERFACTUALS}.md", text)
    named = sum(1 for row in matrix["claims"] if any(row["reproduced_by"].values()))
    still = sum(1 for row in matrix["claims"] if row["open"])
    return ["## Counterfactuals", "",
            f"{len(variants)} variants of the run under `{base.model}.toml`, each changing one "
            f"mechanism (`uascma reproduce --out {folder.name} --counterfactuals`): of the "
            f"{still} claims not reproduced or inconclusive in a reading, {named} are reproduced "
            "under at least one variant, which names the mechanism. The claims x variants matrix:"
            f" [counterfactuals.md](results/{COUNTERFACTUALS}.md) "
            f"([JSON](results/{COUNTERFACTUALS}.json)); "
            "[how to read it](claims-api.md#7-counterfactual-runs).", ""]


def reproduced_share(ledgers: list) -> str:
    """One sentence: per config, the claims reproduced of those that are not its fit targets,
    and the claims reproduced under at least one config where they are not a fit target."""
    parts = []
    for ledger in ledgers:
        free = [c for c in ledger.claims if not c.fitted]
        done = sum(c.verdict == REPRODUCED for c in free)
        parts.append(f"`{ledger.model}.toml` {done} of {len(free)} "
                     f"({100 * done / len(free):.0f} %)" if free else
                     f"`{ledger.model}.toml` none (every claim a fit target)")
    ids = [c.id for c in ledgers[0].claims]
    either = sum(any(c.verdict == REPRODUCED and not c.fitted
                     for ledger in ledgers for c in ledger.claims if c.id == cid)
                 for cid in ids)
    names = " or ".join(f"`{ledger.model}.toml`" for ledger in ledgers)
    return ("Reproduced, of the claims that are not fit targets of the config (a number the code "
            "fitted is never counted as reproduced): " + ", ".join(parts) + f"; under {names}, "
            f"{either} of {len(ids)} ({100 * either / len(ids):.0f} %).")


def _ledger_sections(ledgers: list, folders: list[Path], folder: Path) -> list[str]:
    """The counts of every ledger in one line, then each ledger's table under its heading."""

    def counts(ledger) -> str:
        c = ledger.counts()
        return (f"{c['reproduced']} reproduced, {c['not reproduced']} not reproduced, "
                f"{c['inconclusive']} inconclusive"
                + (f", {c['fitted']} fitted (fit targets, not counted)" if c["fitted"] else ""))

    lines = []
    if len(ledgers) > 1:
        lines += ["## Claims ledgers: " + "; ".join(
            f"`{ledger.model}.toml` {counts(ledger)}" for ledger in ledgers), "",
                  reproduced_share(ledgers), ""]
    for ledger, run in zip(ledgers, folders, strict=True):
        where = run.relative_to(folder.parent).as_posix()
        lines += [
            f"{'###' if len(ledgers) > 1 else '##'} Claims ledger under `{ledger.model}.toml`: "
            f"{counts(ledger)}",
            "",
            f"Every finding the paper states, decided by `uascma claims {where}` "
            "(`src/uascma/claims/`) on the run under this config. The tests, their numbers and "
            f"the evidence of each mechanism are in [claims-{ledger.model}.json]"
            f"(results/claims-{ledger.model}.json); the table alone: "
            f"[claims-{ledger.model}.md](results/claims-{ledger.model}.md).",
            "",
            ledger.markdown("####" if len(ledgers) > 1 else "###").split("\n", 2)[2],
        ]
    return lines


def main(argv: list[str] | None = None) -> int:
    """``python -m uascma.report.results FOLDER DOCS [NOTE] [--force]``."""
    parser = argparse.ArgumentParser(
        prog="python -m uascma.report.results",
        description="publish a `uascma reproduce` folder in the docs: DOCS/paper-results.md "
                    "and DOCS/results/ (ledgers, table, figures, inputs.json)")
    parser.add_argument("folder", metavar="FOLDER", help="the reproduce folder")
    parser.add_argument("docs", metavar="DOCS", help="the docs folder")
    parser.add_argument("note", metavar="NOTE", nargs="?", default="",
                        help="a sentence added to the page's first paragraph")
    parser.add_argument("--force", action="store_true",
                        help="publish even a run whose recorded inputs are not this code's (or "
                             "that records none); its own digest is stamped")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        print(publish(args.folder, args.docs, note=args.note, force=args.force))
    except UascmaError as exc:
        print(f"uascma: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
