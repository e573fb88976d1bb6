"""The claims x variants matrix of counterfactual runs (:mod:`uascma.reproduce.counterfactuals`):
per claim the base run's verdict and the verdict under each variant, in both safety readings;
per claim not reproduced or inconclusive in a reading, the variants that make it reproduced
there (the mechanism named), or none of the variants tried.

Pure: it reads ledgers (:class:`uascma.claims.ledger.Ledger`) and the variants' descriptions,
and runs nothing. A variant's verdict on a claim its config was fitted to is shown but never
counted as making the claim reproduced (a fitted number is not a reproduction).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uascma.claims.decide import INCONCLUSIVE, NOT_REPRODUCED, REPRODUCED
from uascma.claims.table import READINGS
from uascma.errors import ModelFileError
from uascma.io import MAX_DOCUMENT_BYTES, read_json

#: the folder of a reproduce run that holds its counterfactual runs, one folder per variant
COUNTERFACTUALS = "counterfactuals"
#: the file of that folder listing the variants in the order they were defined
ORDER_FILE = "variants.json"
#: the reading a verdict is headlined in (the ledger's, :data:`uascma.claims.ledger.
#: HEADLINE_READING`)
HEADLINE = "safe"
#: what the Markdown table writes for each verdict
SHORT = {REPRODUCED: "yes", NOT_REPRODUCED: "no", INCONCLUSIVE: "open"}
#: the words the matrix uses when no variant makes a claim reproduced
NONE_TRIED = "none of the variants tried"


def variant_folders(run: str | Path) -> list[tuple[dict[str, Any], Path]]:
    """The decided counterfactual runs of a reproduce folder, ``(variant.json, folder)``, in
    the order the variants were defined (``RUN/counterfactuals/variants.json``; a folder not
    listed there after them, by name); ``[]`` when it holds none. A variant's folder without
    ``claims.json`` (not decided yet) is left out."""
    root = Path(run) / COUNTERFACTUALS
    if not root.is_dir():
        return []
    listed: list[str] = []
    if (root / ORDER_FILE).exists():
        doc = read_json(root / ORDER_FILE, max_bytes=MAX_DOCUMENT_BYTES,
                        what="counterfactuals' order", error=ModelFileError)
        listed = [n for n in (doc.get("variants") if isinstance(doc, dict) else None) or []
                  if isinstance(n, str)]
    names = [f.name for f in sorted(root.iterdir()) if (f / "variant.json").is_file()
             and (f / "claims.json").is_file()]
    out = []
    for name in [*[n for n in listed if n in names], *[n for n in names if n not in listed]]:
        doc = read_json(root / name / "variant.json", max_bytes=MAX_DOCUMENT_BYTES,
                        what="variant definition", error=ModelFileError)
        if not (isinstance(doc, dict) and doc.get("name") == name
                and all(isinstance(doc.get(k), str) for k in ("mechanism", "why", "kind"))):
            raise ModelFileError(f"{root / name / 'variant.json'}: not the definition of the "
                                 f"variant {name!r} (name, mechanism, why, kind)")
        out.append((doc, root / name))
    return out


def _verdicts(claim) -> dict[str, dict[str, Any]]:
    """``{reading: {"verdict", "runs_needed"}}`` of a claim: a claim read from no campaign has
    one verdict, the same in every reading."""
    if claim.readings:
        return {r: {"verdict": claim.readings[r]["verdict"],
                    "runs_needed": claim.readings[r].get("runs_needed")} for r in READINGS}
    return {r: {"verdict": claim.verdict, "runs_needed": claim.runs_needed} for r in READINGS}


def _entry(claim) -> dict[str, Any]:
    return {"verdict": claim.verdict, "status": claim.status, "fitted": claim.fitted,
            "runs_needed": claim.runs_needed, "readings": _verdicts(claim)}


def build_matrix(base, variants: Sequence[tuple[dict[str, Any], Any]]) -> dict[str, Any]:
    """The matrix of a base ledger and the variants' ``(description, ledger)`` pairs (the
    description: ``variant.json``: name, mechanism, why, kind, change), JSON-ready."""
    names = [doc["name"] for doc, _ in variants]
    by_variant = [{c.id: c for c in ledger.claims} for _, ledger in variants]
    claims = []
    for c in base.claims:
        row: dict[str, Any] = {"id": c.id, "statement": c.statement, "source": c.source,
                               "base": _entry(c), "variants": {}}
        for name, found in zip(names, by_variant, strict=True):
            v = found.get(c.id)
            row["variants"][name] = None if v is None else _entry(v)
        reproduced_by: dict[str, list[str]] = {}
        broken_by: dict[str, list[str]] = {}
        for r in READINGS:
            was = row["base"]["readings"][r]["verdict"]
            flipped = [n for n in names if (e := row["variants"][n]) is not None
                       and not e["fitted"] and e["readings"][r]["verdict"] == REPRODUCED]
            if was != REPRODUCED or c.fitted:
                reproduced_by[r] = flipped
            else:
                broken_by[r] = [n for n in names if (e := row["variants"][n]) is not None
                                and e["readings"][r]["verdict"] != REPRODUCED]
        row["open"] = sorted(reproduced_by)
        row["reproduced_by"] = reproduced_by
        row["broken_by"] = {r: b for r, b in broken_by.items() if b}
        claims.append(row)
    return {"base": {"model": base.model, "folder": base.folder, "counts": base.counts(),
                     "counts_by_reading": {r: base.counts(reading=r) for r in READINGS}},
            "headline_reading": HEADLINE, "readings": list(READINGS),
            "variants": [{**doc, "model": ledger.model, "counts": ledger.counts(),
                          "counts_by_reading": {r: ledger.counts(reading=r) for r in READINGS}}
                         for doc, ledger in variants],
            "claims": claims}


def _cell(entry: dict[str, Any] | None) -> str:
    """A verdict in the table: ``yes``/``no``/``open (~N)``, the other reading's after a slash
    where it differs, ``fitted`` marked."""
    if entry is None:
        return "-"

    def one(e: dict[str, Any]) -> str:
        text = SHORT[e["verdict"]]
        if e["verdict"] == INCONCLUSIVE and e.get("runs_needed"):
            text += f" (~{e['runs_needed']})"
        return text

    r = entry["readings"]
    head = one(r[HEADLINE])
    others = [one(r[o]) for o in READINGS if o != HEADLINE and r[o]["verdict"]
              != r[HEADLINE]["verdict"]]
    text = head + "".join(f" / {o}" for o in others)
    return f"fitted: {text}" if entry["fitted"] else text


def matrix_markdown(matrix: dict[str, Any], heading: str = "##", *, stamp: str = "") -> str:
    """The matrix as Markdown: the variants, the table (one row per claim, one column per
    variant) and, per claim open in the base run, the variants that reproduce it; ``stamp``: a
    paragraph after the first (what the published page says it was made from)."""
    variants = matrix["variants"]
    names = [v["name"] for v in variants]
    other = [r for r in matrix["readings"] if r != matrix["headline_reading"]]
    sub = heading + "#"
    out = [f"{heading} Counterfactuals: {len(names)} variants against `{matrix['base']['model']}`",
           "", "Each variant changes one mechanism against the base run and decides the claims "
           "ledger again on its campaigns (`uascma reproduce --counterfactuals`; "
           "[how to read it](../claims-api.md#7-counterfactual-runs)).", "",
           *([stamp, ""] if stamp else []), f"{sub} The variants", "",
           "| variant | kind | mechanism | why | claims reproduced |",
           "|---|---|---|---|---|"]
    base_n = matrix["base"]["counts"][REPRODUCED]
    out += [f"| `{v['name']}` | {v['kind']} | {v['mechanism']} | {v['why']} | "
            f"{v['counts'][REPRODUCED]} (base {base_n}) |" for v in variants]
    out += ["", f"{sub} Verdicts", "",
            f"`yes` reproduced, `no` not reproduced, `open (~N)` inconclusive (N runs per cell "
            f"for power 0.8), in the paper's reading of a safe flight ({matrix['headline_reading']}"
            f"); after a slash the {', '.join(other)} reading's where it differs; `fitted:` a "
            "claim the variant's config was fitted to (not counted as reproduced).", "",
            "| claim | base | " + " | ".join(f"`{n}`" for n in names) + " |",
            "|---|---|" + "---|" * len(names)]
    for row in matrix["claims"]:
        out.append(f"| `{row['id']}` | {_cell(row['base'])} | "
                   + " | ".join(_cell(row["variants"][n]) for n in names) + " |")
    out += ["", f"{sub} The mechanism named", "",
            "Per claim not reproduced or inconclusive in the base run: the variants under which "
            "it is reproduced.", ""]
    mechanism = {v["name"]: v["mechanism"] for v in variants}
    for row in matrix["claims"]:
        if not row["open"]:
            continue
        said = {r: (row["base"]["readings"][r]["verdict"],
                    "; ".join(f"`{n}` ({mechanism[n]})" for n in row["reproduced_by"][r])
                    or NONE_TRIED) for r in row["open"]}
        if len(set(said.values())) == 1 and len(said) == len(matrix["readings"]):
            verdict, named = next(iter(said.values()))
            parts = [f"{verdict} in both readings: {named}"]
        else:
            parts = [f"{r} (base {verdict}): {named}" for r, (verdict, named) in said.items()]
        out.append(f"- `{row['id']}`: " + "; ".join(parts))
    broken = [row for row in matrix["claims"] if row["broken_by"]]
    if broken:
        out += ["", f"{sub} Reproduced claims a variant breaks", ""]
        out += [f"- `{row['id']}`: " + "; ".join(
            f"{r}: {', '.join(f'`{n}`' for n in b)}" for r, b in row["broken_by"].items())
            for row in broken]
    return "\n".join(out) + "\n"


__all__ = ["COUNTERFACTUALS", "NONE_TRIED", "ORDER_FILE", "build_matrix", "matrix_markdown",
           "variant_folders"]
