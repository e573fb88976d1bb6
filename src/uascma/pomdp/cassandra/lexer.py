"""The lexer of the ``.pomdp`` reader: the file's text split into statements.

A statement begins at one of the :data:`STATEMENT_KEYWORDS` and runs to the next one, over as
many lines as it takes; ``#`` starts a comment, and ``:`` and ``*`` are tokens of their own even
without spaces around them. Each :data:`Statement` keeps the line of every token, so the parser
(:mod:`uascma.pomdp.cassandra.parser`) names the line of whatever it refuses. The patterns of
names and numbers here are also what the writer (:mod:`uascma.pomdp.cassandra.writer`) checks
the names it writes against.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

from uascma.errors import ModelFileError

STATEMENT_KEYWORDS = frozenset(
    {"discount", "values", "states", "actions", "observations", "start", "T", "O", "R"}
)
RESERVED = STATEMENT_KEYWORDS | {
    "uniform", "identity", "reward", "cost", "include", "exclude", "reset",
}
PREAMBLE = ("discount", "values", "states", "actions", "observations")
NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")
INT_RE = re.compile(r"[0-9]+\Z")
_NUM = r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
NUMBER_RE = re.compile(_NUM + r"\Z")
NUMBERS_RE = re.compile(f"{_NUM}(?: {_NUM})*\\Z")

#: One statement of the file: keyword, line of the keyword, the tokens after the keyword, and,
#: for a statement spanning several lines, the (token index, line) where each line starts.
Statement = tuple[str, int, list[str], list[tuple[int, int]] | None]


def token_line(stmt: Statement, k: int) -> int:
    """Line of the ``k``-th token of ``stmt`` (the keyword's line when ``k`` is out of range)."""
    breaks = stmt[3]
    if breaks is None:
        return stmt[1]
    line = stmt[1]
    for start, ln in breaks:
        if start > k:
            break
        line = ln
    return line


def statements(text: str, source: str) -> Iterator[Statement]:
    """Split ``text`` into statements, each beginning at a statement keyword."""
    keyword: str | None = None
    line = 0
    toks: list[str] = []
    breaks: list[tuple[int, int]] | None = None
    for lineno, raw in enumerate(text.split("\n"), start=1):
        cut = raw.find("#")
        if cut >= 0:
            raw = raw[:cut]
        # ':' and '*' never occur inside a name or a number, so they are tokens of their own
        # even when written without spaces ("T:a:*:*-1", as Cassandra's lexer reads them)
        if ":" in raw:
            raw = raw.replace(":", " : ")
        if "*" in raw:
            raw = raw.replace("*", " * ")
        words = raw.split()
        if not words:
            continue
        rest = words[1:]
        if words[0] in STATEMENT_KEYWORDS and STATEMENT_KEYWORDS.isdisjoint(rest):
            # the common case: one whole statement on this line
            if keyword is not None:
                yield keyword, line, toks, breaks
            keyword, line, toks, breaks = words[0], lineno, rest, None
            continue
        starts = [i for i, w in enumerate(words) if w in STATEMENT_KEYWORDS]
        first = starts[0] if starts else len(words)
        if first > 0:
            if keyword is None:
                raise ModelFileError(
                    f"expected a keyword (discount:, values:, states:, actions:, "
                    f"observations:, start:, T:, O:, R:), found {words[0]!r}",
                    path=source, line=lineno)
            if breaks is None:
                breaks = [(0, line)]
            breaks.append((len(toks), lineno))
            toks.extend(words[:first])
        for j, i in enumerate(starts):
            if keyword is not None:
                yield keyword, line, toks, breaks
            end = starts[j + 1] if j + 1 < len(starts) else len(words)
            keyword, line, toks, breaks = words[i], lineno, words[i + 1:end], None
    if keyword is not None:
        yield keyword, line, toks, breaks



__all__ = ["INT_RE", "NAME_RE", "NUMBERS_RE", "NUMBER_RE", "PREAMBLE", "RESERVED",
           "STATEMENT_KEYWORDS", "Statement", "statements", "token_line"]
