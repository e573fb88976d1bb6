"""The ledger as Markdown (summary.md, docs) and HTML (report.html)."""

from __future__ import annotations

import html
from collections.abc import Callable
from typing import Any, Protocol

from uascma.claims.core import Claim


class LedgerLike(Protocol):
    """What the renderers read of a :class:`uascma.claims.ledger.Ledger` (which imports this
    module, so it is described here rather than imported)."""

    model: str
    claims: list[Claim]
    meta: dict[str, Any]

    def counts(self, reading: str | None = None) -> dict[str, int]:
        """How many claims have each verdict (:meth:`uascma.claims.ledger.Ledger.counts`)."""
        ...


def headline(c: Claim) -> str:
    """The numbers a claim was decided on, in one short line."""
    n = c.numbers
    if "missing" in n:
        return f"missing: {n['missing']}"
    if c.source == "mdp" or c.id == "case.sequence":
        return _parts_line(n, lambda p: str(p.get("action", p.get("observed"))))
    if c.id.startswith("tmat.pminmax"):
        pooled = n.get("pooled", {})
        stat = c.id.rsplit("-", 1)[1]
        band = n.get("band", ["?", "?"])
        return (f"{stat} {pooled.get(stat, float('nan')):.4f} over {n.get('runs')} runs "
                f"(paper {n['paper'][stat]}; band [{band[0]}, {band[1]}])")
    if n.get("pomdp_completes_more_in"):
        return "POMDP completes significantly more in " + ", ".join(n["pomdp_completes_more_in"])
    if c.id == "hifi.unsupported-transitions":
        est = n["estimate"]
        return (f"no fault -> jam: {n['no_fault_to_jam']} in {n['flight_hours']:.1f} "
                f"flight-hours ({est['value']:.3g}/h, 95 % [{est['interval'][0]:.3g}, "
                f"{est['interval'][1]:.3g}]; threshold {n['threshold']:g}/h)")
    if "test" in n and "verdict" not in n:
        return _test_line(n)
    bad = [k for k, v in n.items() if isinstance(v, dict) and v.get("verdict") == "not reproduced"]
    open_ = [k for k, v in n.items() if isinstance(v, dict) and v.get("verdict") == "inconclusive"]
    parts = [k for k, v in n.items() if isinstance(v, dict) and "verdict" in v]
    if parts:
        out = f"{len(parts) - len(bad) - len(open_)}/{len(parts)} parts hold"
        if bad:
            out += f"; fails: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}"
        if open_:
            out += f"; open: {', '.join(open_[:3])}{' ...' if len(open_) > 3 else ''}"
        return out
    return ""


def _test_line(n: dict[str, Any]) -> str:
    """One test's numbers: the difference, its interval, p and, for an equivalence, power."""
    out = []
    d, iv = n.get("difference"), n.get("interval")
    if isinstance(d, int | float):
        out.append(f"diff {d:+.3f}")
    if isinstance(iv, list) and len(iv) == 2 and all(isinstance(v, int | float) for v in iv):
        out.append(f"[{iv[0]:+.3f}, {iv[1]:+.3f}]")
    if n.get("margin"):
        out.append(f"margin {n['margin']:.3g}")
    if isinstance(n.get("p_value"), int | float):
        out.append(f"p {n['p_value']:.3g}")
    if isinstance(n.get("power"), int | float):
        out.append(f"power {n['power']:.2f}")
    return " ".join(out)


def _status(c: Claim) -> str:
    """The verdict column: a fit target says so, with what its test gave."""
    runs = (f" (~{c.runs_needed} runs per cell needed)"
            if c.verdict == "inconclusive" and c.runs_needed else "")
    other = ""
    if c.readings and c.reading:
        alt = {r: v["verdict"] for r, v in c.readings.items() if r != c.reading}
        other = "".join(f"; {r}: {v}" for r, v in alt.items() if v != c.verdict)
    if c.fitted:
        return f"fitted (decided: {c.verdict}{runs}{other})"
    return c.verdict + runs + other


def _counts_line(ledger: LedgerLike) -> str:
    counts = ledger.counts()
    fitted = counts.pop("fitted", 0)
    line = f"{len(ledger.claims)} claims: " + ", ".join(f"{n} {v}" for v, n in counts.items())
    if fitted:
        line += (f"; {fitted} fitted (fit targets of this config, not counted as "
                 "reproduced)")
    reading = ledger.meta.get("safety_reading", {}).get("headline")
    if reading:
        alt = ledger.counts(reading="no_failure" if reading == "safe" else "safe")
        alt.pop("fitted", None)
        line += (f". Safety in the paper's reading \"{reading}\" (a Terminate is not safe); "
                 "with a Terminate counted as safe (\"no_failure\"): "
                 + ", ".join(f"{n} {v}" for v, n in alt.items()))
    return line


def _parts_line(n: dict[str, Any], value: Callable[[dict[str, Any]], str]) -> str:
    parts = [(k, v) for k, v in n.items() if isinstance(v, dict) and "verdict" in v]
    if not parts:
        return f"{n.get('state', '')}: {value(n)}"
    bad = [f"{k}: {value(v)}" for k, v in parts if v["verdict"] != "reproduced"]
    return f"{len(parts) - len(bad)}/{len(parts)} hold" + (f"; {'; '.join(bad[:4])}"
                                                           if bad else "")


def ledger_markdown(ledger: LedgerLike, heading: str = "##") -> str:
    """The ledger: counts, the table (id, section, statement, verdict, numbers), then the
    mechanism of each claim not reproduced."""
    out = [f"{heading} Claims ledger (model {ledger.model})", "",
           _counts_line(ledger) + ". Tests and the numbers they were decided on: "
           "`uascma claims DIR --json`.", "",
           "| id | paper section | statement | test | verdict | decided on |",
           "|---|---|---|---|---|---|"]
    for c in ledger.claims:
        out.append(f"| `{c.id}` | {_md(c.section)} | {_md(c.statement)} | {c.test} | "
                   f"**{_status(c)}** | {_md(headline(c))} |")
    explained = [c for c in ledger.claims if c.mechanism]
    if explained:
        out += ["", f"{heading}# Why not reproduced", ""]
        for c in explained:
            out.append(f"- `{c.id}`: {_md(c.mechanism or '')}")
    return "\n".join(out) + "\n"


def _md(text: str) -> str:
    """Markdown-safe: a state name's ``|`` would split a table cell."""
    return text.replace("|", "\\|")


def ledger_html(ledger: LedgerLike) -> str:
    """The ledger as an HTML section."""
    rows = []
    for c in ledger.claims:
        verdict = _status(c)
        colour = "#dde3f3" if c.fitted else {"reproduced": "#d8f0d8",
                                              "not reproduced": "#f6d5d5",
                                              "inconclusive": "#f3efcf"}[c.verdict]
        rows.append(f"<tr><td><code>{html.escape(c.id)}</code></td><td>{html.escape(c.section)}"
                    f"</td><td>{html.escape(c.statement)}</td><td>{html.escape(c.test)}</td>"
                    f"<td style='background:{colour}'><b>{html.escape(verdict)}</b></td>"
                    f"<td>{html.escape(headline(c))}</td></tr>")
    body = [f"<h2 id='claims'>Claims ledger (model {html.escape(ledger.model)})</h2>",
            "<p>" + html.escape(_counts_line(ledger)) + ". The numbers each was decided on: "
            "<code>uascma claims DIR --json</code>.</p>",
            "<table><tr><th>id</th><th>paper section</th><th>statement</th><th>test</th>"
            "<th>verdict</th><th>decided on</th></tr>" + "".join(rows) + "</table>"]
    explained = [c for c in ledger.claims if c.mechanism]
    if explained:
        body.append("<h3>Why not reproduced</h3><ul>" + "".join(
            f"<li><code>{html.escape(c.id)}</code>: {html.escape(c.mechanism or '')}</li>"
            for c in explained) + "</ul>")
    return "\n".join(body)


__all__ = ["headline", "ledger_html", "ledger_markdown"]
