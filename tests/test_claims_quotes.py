"""Every claim of the ledger quotes the paper's own sentence, at its line (uascma.claims.quotes).

The structure is checked always; the quotes themselves against the paper's LaTeX source when the
shared folder has it (``reference/paper.tex``: the paper is not in the repository).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

from benchfiles import missing_reason
from uascma.claims.ledger import ORDER
from uascma.claims.quotes import (
    PAPER_LINES,
    PAPER_SHA256,
    PROPOSED,
    QUOTES,
    SAFETY_READINGS,
    SPANS,
    Quote,
)

PAPER = "reference/paper.tex"
PREFIXES = ("mdp.", "tmat.", "hifi.", "case.")


def _all_quotes() -> list[tuple[str, Quote]]:
    return ([(cid, q) for cid, qs in QUOTES.items() for q in qs]
            + [(f"safety reading: {s}", q) for s, qs in SAFETY_READINGS.items() for q in qs])


def _normalised(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def test_every_claim_of_the_ledger_is_quoted():
    missing = [cid for cid in ORDER if not QUOTES.get(cid)]
    assert not missing, f"claims without a quote: {missing}"


def test_every_proposed_claim_is_quoted_and_new():
    assert len(set(PROPOSED)) == len(PROPOSED)
    assert not set(PROPOSED) & set(ORDER), "a proposed claim is already in the ledger"
    assert all(cid.startswith(PREFIXES) for cid in PROPOSED)
    kebab = r"[a-z]+(-[a-z0-9]+)*\.[a-z0-9]+(-[a-z0-9]+)*"
    assert all(re.fullmatch(kebab, cid) for cid in PROPOSED)
    missing = [cid for cid in PROPOSED if not QUOTES.get(cid)]
    assert not missing, f"proposed claims without a quote: {missing}"


def test_no_quote_for_an_unknown_claim():
    assert not set(QUOTES) - set(ORDER) - set(PROPOSED)


def test_quotes_are_sentences_at_a_line_of_the_paper():
    for cid, q in _all_quotes():
        assert isinstance(q, Quote), cid
        assert q.text.strip() and q.text == q.text.strip(), (cid, q)
        assert "\n" not in q.text, (cid, q)
        assert 1 <= q.line <= PAPER_LINES, (cid, q)
        assert q.note is None or q.note.strip(), (cid, q)


@pytest.fixture(scope="module")
def paper_lines(shared_dir: Path) -> list[str]:
    path = shared_dir / PAPER
    if not path.is_file():
        pytest.skip(missing_reason(PAPER, "the paper is kept outside the repository"))
    data = path.read_bytes()
    assert hashlib.sha256(data).hexdigest() == PAPER_SHA256, (
        f"{path} is not the version the quotes' line numbers refer to")
    assert data.count(b"\n") == PAPER_LINES
    return data.decode("utf-8").split("\n")


def _at_its_line(q: Quote, lines: list[str]) -> bool:
    """Is ``q`` verbatim at its line: in it, or, for a quote noted as spanning lines, starting on
    it and running on into the following ones (line breaks read as single spaces)?"""
    if q.note is not None and SPANS in q.note:
        first = _normalised(lines[q.line - 1])
        joined = _normalised(" ".join(lines[q.line - 1:q.line + 20]))
        text = _normalised(q.text)
        at = joined.find(text)
        while at != -1:
            if at < len(first) < at + len(text):  # begins on the line, ends beyond it
                return True
            at = joined.find(text, at + 1)
        return False
    return q.text in lines[q.line - 1]


def test_every_quote_is_verbatim_at_its_line(paper_lines):
    wrong = [f"{cid}: line {q.line}: {q.text[:60]!r}" for cid, q in _all_quotes()
             if not _at_its_line(q, paper_lines)]
    assert not wrong, "not at their line:\n" + "\n".join(wrong)


def test_a_misquote_is_caught(paper_lines):
    """The check can fail: a quote given one line off, or one word changed, is not found."""
    q = QUOTES["mdp.worked-example"][0]
    assert _at_its_line(q, paper_lines)
    assert not _at_its_line(Quote(q.line + 1, q.text), paper_lines)
    assert not _at_its_line(Quote(q.line, q.text.replace("LandPract", "LandASAP", 1)),
                            paper_lines)


def test_a_quote_spanning_lines_is_read_across_them(paper_lines):
    """A spanning quote is found from its first line on, and only when noted as spanning."""
    text = ("although results for both are within the 95\\% confidence interval due to the "
            "limited number of trials. With poor battery health and observabilities")
    assert _at_its_line(Quote(488, text, SPANS), paper_lines)
    assert not _at_its_line(Quote(488, text), paper_lines)
    assert not _at_its_line(Quote(487, text, SPANS), paper_lines)
    assert not _at_its_line(Quote(488, text.replace("poor", "good"), SPANS), paper_lines)
