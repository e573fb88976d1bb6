"""Read and write POMDPs in Cassandra's ``.pomdp`` text format (pomdp-solve, APPL, POMDPs.jl).

The reader understands the whole grammar of pomdp.org's file specification:

- Preamble, in any order, before everything else: ``discount: %f`` (required, in ``[0, 1)``),
  ``values: reward|cost`` (required too: guessing it would risk a silent change of sign),
  ``states:``/``actions:``/``observations:`` as a count or a list of names (a name starts with a
  letter and holds letters, digits, ``_`` and ``-``; keywords such as ``T`` or ``uniform`` are
  reserved). Counted elements are named ``"0"``, ``"1"``, ...
- Optional start belief, after the preamble: ``start:`` followed by ``|S|`` probabilities,
  ``uniform`` or one state (name or index); ``start include: s ...`` (uniform over the listed
  states) and ``start exclude: s ...`` (uniform over the others). Without one, ``b0`` is uniform.
- ``T:``, ``O:``, ``R:`` entries, each as a single entry, a row or a matrix::

      T: a : s : s' p        T: a : s  <|S| probs | uniform>   T: a <|S|x|S| | uniform | identity>
      O: a : s' : o p        O: a : s' <|O| probs | uniform>   O: a <|S|x|O| | uniform>
      R: a : s : s' : o v    R: a : s : s' <|O| numbers>       R: a : s <|S|x|O| numbers>

  with ``*`` for "every" anywhere an action, state or observation goes, names or indices, and
  later entries overriding earlier ones element by element. ``#`` starts a comment; entries may
  span lines; numbers are in any decimal or exponent syntax.

Semantics of the returned :class:`~uascma.pomdp.tabular.TabularPOMDP`:

- Rewards ``R(s, a, s', o)`` are reduced to the expected reward
  ``R(s, a) = sum_{s'} T(s'|s, a) sum_o O(o|s', a) R(s, a, s', o)`` (as APPL SARSOP does). When
  ``R(s, a, s', o)`` takes one value over the whole support of ``(s, a)`` that value is returned
  exactly, not as a rounded weighted sum; rewards at ``(s', o)`` that cannot occur do not
  matter. ``values: cost`` negates the rewards so that the
  returned model always maximises reward.
- Rounding: a ``T`` or ``O`` row, or the start belief, whose sum is within
  :data:`PROBABILITY_TOLERANCE` (1e-9) of 1 is kept exactly as written. One within
  :data:`ROUNDING_TOLERANCE` (1e-4; files are written with 4 to 6 digits, e.g. ``0.333333``
  three times) is divided by its sum: silently for ``T`` and ``O`` rows (1d, aloha.10, machine
  and TagAvoid need it; their rows are off by up to 5e-6), with a :class:`ModelFileWarning` for
  the start belief (4x4.95's sums to 1.000005). A larger deviation is a
  :class:`~uascma.errors.ModelFileError` naming the row and the line that last set it. Single
  probabilities must lie in ``[0, 1]``.
- Every ``T`` and ``O`` row must be set by some entry; a row never set is an error.

Malformed input of any kind raises :class:`~uascma.errors.ModelFileError` with the file, the line
and what was expected.

The writer emits single entries (rows when they are dense), floats with ``repr`` precision (with
a decimal point, as the specification asks), and only ``R(s, a)``, so that ``parse(format(m))``
returns the same arrays, names, start belief and discount. The action mask ``available`` has no
place in the format and is not written, nor are declared ``terminal`` states (a comment in the
file says so); the reader returns all actions available and no declared terminal states.
"""

from __future__ import annotations

import gzip
import math
import os
import re
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from scipy import sparse

from uascma.errors import ModelConsistencyError, ModelFileError
from uascma.io import FileWriteError, atomic_write_bytes, read_maybe_gzip
from uascma.pomdp.tabular import PROBABILITY_TOLERANCE, TabularPOMDP
from uascma.validate import check_size, memory_budget_bytes

__all__ = [
    "MAX_ELEMENTS",
    "ROUNDING_TOLERANCE",
    "ModelFileWarning",
    "format_pomdp",
    "parse_pomdp",
    "read_pomdp",
    "write_pomdp",
]

#: Largest deviation of a probability sum from 1 that is treated as rounding in the file and
#: renormalised; beyond it the file is refused.
ROUNDING_TOLERANCE = 1e-4

#: Largest number of states, actions or observations a file may declare (guards memory).
MAX_ELEMENTS = 1_000_000


def _beyond_rounding(deviation: float) -> bool:
    """Whether a probability sum off 1 by ``deviation`` is more than rounding in the file."""
    # the slack keeps 0.3333 * 3 (off by 1e-4 plus a float ulp) on the tolerated side
    return deviation > ROUNDING_TOLERANCE * (1.0 + 1e-9)


class ModelFileWarning(UserWarning):
    """A model file was read with a repair: a start belief off by rounding was renormalised."""


_STATEMENT_KEYWORDS = frozenset(
    {"discount", "values", "states", "actions", "observations", "start", "T", "O", "R"}
)
_RESERVED = _STATEMENT_KEYWORDS | {
    "uniform", "identity", "reward", "cost", "include", "exclude", "reset",
}
_PREAMBLE = ("discount", "values", "states", "actions", "observations")
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")
_INT_RE = re.compile(r"[0-9]+\Z")
_NUM = r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_NUMBER_RE = re.compile(_NUM + r"\Z")
_NUMBERS_RE = re.compile(f"{_NUM}(?: {_NUM})*\\Z")

# One statement of the file: keyword, line of the keyword, the tokens after the keyword, and,
# for a statement spanning several lines, the (token index, line) where each line starts.
_Statement = tuple[str, int, list[str], list[tuple[int, int]] | None]


def _token_line(stmt: _Statement, k: int) -> int:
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


def _statements(text: str, source: str) -> Iterator[_Statement]:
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
        if words[0] in _STATEMENT_KEYWORDS and _STATEMENT_KEYWORDS.isdisjoint(rest):
            # the common case: one whole statement on this line
            if keyword is not None:
                yield keyword, line, toks, breaks
            keyword, line, toks, breaks = words[0], lineno, rest, None
            continue
        starts = [i for i, w in enumerate(words) if w in _STATEMENT_KEYWORDS]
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


class _RowTable:
    """Last-writer-wins store of probability rows, ``P[a][row, col]``, filled entry by entry.

    A row holds a *base* (a constant or a full vector, set by row, matrix, ``uniform`` and
    wildcard-column entries) and single-element overrides written after it.
    """

    def __init__(self, n_actions: int, n_rows: int, n_cols: int):
        self.n_actions, self.n_rows, self.n_cols = n_actions, n_rows, n_cols
        self.base: list[dict[int, float | np.ndarray]] = [{} for _ in range(n_actions)]
        self.extra: list[dict[int, dict[int, float]]] = [{} for _ in range(n_actions)]
        self.line: list[dict[int, int]] = [{} for _ in range(n_actions)]

    def _actions(self, a: int) -> Sequence[int]:
        return range(self.n_actions) if a < 0 else (a,)

    def _rows(self, r: int) -> Sequence[int]:
        return range(self.n_rows) if r < 0 else (r,)

    def set_entry(self, a: int, r: int, c: int, p: float, line: int) -> None:
        if a >= 0 and r >= 0 and c >= 0:  # fast path: most entries of large files
            row = self.extra[a].get(r)
            if row is None:
                self.extra[a][r] = {c: p}
            else:
                row[c] = p
            self.line[a][r] = line
            return
        for ai in self._actions(a):
            base, extra, lines = self.base[ai], self.extra[ai], self.line[ai]
            if c < 0:
                for ri in self._rows(r):
                    base[ri] = p
                    extra.pop(ri, None)
                    lines[ri] = line
            else:
                for ri in self._rows(r):
                    row = extra.get(ri)
                    if row is None:
                        extra[ri] = {c: p}
                    else:
                        row[c] = p
                    lines[ri] = line

    def set_row(self, a: int, r: int, values: float | np.ndarray, line: int) -> None:
        for ai in self._actions(a):
            base, extra, lines = self.base[ai], self.extra[ai], self.line[ai]
            for ri in self._rows(r):
                base[ri] = values
                extra.pop(ri, None)
                lines[ri] = line

    def set_matrix(self, a: int, values: float | np.ndarray | str, line: int) -> None:
        for ai in self._actions(a):
            base, extra, lines = self.base[ai], self.extra[ai], self.line[ai]
            for ri in range(self.n_rows):
                if isinstance(values, str):  # identity
                    base[ri] = 0.0
                    extra[ri] = {ri: 1.0}
                else:
                    base[ri] = values if isinstance(values, float) else values[ri]
                    extra.pop(ri, None)
                lines[ri] = line

    def build(self, what: str, action_names: Sequence[str], row_names: Sequence[str],
              source: str, eof_line: int) -> tuple[sparse.csr_array, ...]:
        """Resolve the entries into one CSR matrix per action, checking every row sums to 1."""
        n_cols = self.n_cols
        dense_rows = sum(1 for a in range(self.n_actions) for b in self.base[a].values()
                         if not (isinstance(b, float) and b == 0.0))
        # a dense row (a number for every column, e.g. 'T: * uniform') is built as Python lists
        # of about 80 bytes per entry before it becomes a CSR matrix: refuse what cannot fit
        check_size(f"{source}: {what} with {dense_rows:,} dense rows of {n_cols:,} entries "
                   f"({self.n_actions} actions x {self.n_rows} rows x {n_cols} columns)",
                   dense_rows * n_cols, 80)
        result = []
        for a in range(self.n_actions):
            base, extra, lines = self.base[a], self.extra[a], self.line[a]
            indptr = [0] * (self.n_rows + 1)
            all_cols: list[int] = []
            all_vals: list[float] = []
            for r in range(self.n_rows):
                b = base.get(r)
                ex = extra.get(r)
                if b is None and ex is None:
                    raise ModelFileError(
                        f"no {what} entry sets the row of action {action_names[a]!r}, "
                        f"{_ROW_WORD[what]} {row_names[r]!r} (end of file reached)",
                        path=source, line=eof_line)
                if b is None or (isinstance(b, float) and b == 0.0):
                    if not ex:
                        cols: list[int] = []
                        vals: list[float] = []
                    elif len(ex) == 1:
                        cols = list(ex)
                        vals = list(ex.values())
                    else:
                        cols = sorted(ex)
                        vals = [ex[c] for c in cols]
                    if 0.0 in vals:
                        kept = [(c, v) for c, v in zip(cols, vals, strict=True) if v != 0.0]
                        cols = [c for c, _ in kept]
                        vals = [v for _, v in kept]
                else:
                    row = np.full(n_cols, b) if isinstance(b, float) else b.astype(float)
                    if ex:
                        row[list(ex)] = list(ex.values())
                    nonzero = np.flatnonzero(row)
                    cols = nonzero.tolist()
                    vals = row[nonzero].tolist()
                total = sum(vals)
                deviation = abs(total - 1.0)
                if deviation > PROBABILITY_TOLERANCE:
                    if _beyond_rounding(deviation):
                        raise ModelFileError(
                            f"{what} probabilities of action {action_names[a]!r}, "
                            f"{_ROW_WORD[what]} {row_names[r]!r} sum to {total:.10g}, not 1 "
                            f"(row last set at line {lines[r]}; rounding up to "
                            f"{ROUNDING_TOLERANCE:g} is tolerated)",
                            path=source, line=lines[r])
                    vals = [v / total for v in vals]
                all_cols.extend(cols)
                all_vals.extend(vals)
                indptr[r + 1] = len(all_cols)
            index_type = np.int32 if len(all_cols) < 2**31 else np.int64
            matrix = sparse.csr_array(
                (np.array(all_vals, dtype=float), np.array(all_cols, dtype=index_type),
                 np.array(indptr, dtype=index_type)),
                shape=(self.n_rows, n_cols))
            result.append(matrix)
        return tuple(result)


_ROW_WORD = {"T": "from state", "O": "reaching state"}


class _Parser:
    """State of one parse: the preamble, the tables of entries, the start belief."""

    def __init__(self, source: str):
        self.source = source
        self.discount: float | None = None
        self.values: str | None = None
        self.names: dict[str, tuple[str, ...]] = {}
        self.index: dict[str, dict[str, int]] = {}
        self.seen: dict[str, int] = {}
        self.start: np.ndarray | None = None
        self.start_line = 0
        self.phase = 0  # 0: preamble, 1: after start:, 2: in T/O/R entries
        self.trans: _RowTable | None = None
        self.obs: _RowTable | None = None
        # reward rows: per action, state -> constant; and state -> later finer commands
        self.r_base: list[dict[int, float]] = []
        self.r_fine: list[dict[int, list[tuple[int, int, float | np.ndarray, int]]]] = []
        self.eof_line = 0

    # ---- errors and tokens -----------------------------------------------------------------

    def error(self, message: str, line: int) -> ModelFileError:
        return ModelFileError(message, path=self.source, line=line)

    def number(self, stmt: _Statement, k: int, what: str) -> float:
        toks = stmt[2]
        if k >= len(toks):
            raise self.error(f"{self._head(stmt)}: expected {what}, found end of entry",
                             _token_line(stmt, k))
        tok = toks[k]
        if not _NUMBER_RE.match(tok):
            raise self.error(f"{self._head(stmt)}: expected {what}, found {tok!r}",
                             _token_line(stmt, k))
        value = float(tok)
        if not math.isfinite(value):
            raise self.error(f"{self._head(stmt)}: number {tok!r} is out of range",
                             _token_line(stmt, k))
        return value

    def numbers(self, stmt: _Statement, k0: int, count: int, what: str,
                probabilities: bool) -> np.ndarray:
        toks = stmt[2]
        found = len(toks) - k0
        if found != count:
            raise self.error(
                f"{self._head(stmt)}: expected {count} {what}, found {found} tokens",
                stmt[1] if found < count else _token_line(stmt, k0 + count))
        words = toks[k0:]
        if not _NUMBERS_RE.match(" ".join(words)):
            for k, tok in enumerate(words):
                if not _NUMBER_RE.match(tok):
                    raise self.error(f"{self._head(stmt)}: expected a number, found {tok!r}",
                                     _token_line(stmt, k0 + k))
        values = np.array(words, dtype=float)
        if not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise self.error(f"{self._head(stmt)}: number {words[k]!r} is out of range",
                             _token_line(stmt, k0 + k))
        if probabilities:
            bad = np.flatnonzero((values < 0.0) | (values > 1.0))
            if len(bad):
                k = int(bad[0])
                raise self.error(
                    f"{self._head(stmt)}: probability {words[k]} is outside [0, 1]",
                    _token_line(stmt, k0 + k))
        return values

    def probability(self, stmt: _Statement, k: int) -> float:
        p = self.number(stmt, k, "a probability")
        if not 0.0 <= p <= 1.0:
            raise self.error(f"{self._head(stmt)}: probability {stmt[2][k]} is outside [0, 1]",
                             _token_line(stmt, k))
        if len(stmt[2]) > k + 1:
            raise self.error(
                f"{self._head(stmt)}: expected one probability, found extra token "
                f"{stmt[2][k + 1]!r}", _token_line(stmt, k + 1))
        return p

    @staticmethod
    def _head(stmt: _Statement) -> str:
        return stmt[0]

    def element(self, stmt: _Statement, k: int, kind: str, wildcard: bool = True) -> int:
        """Index of the ``kind`` named by token ``k`` (-1 for ``*``)."""
        tok = stmt[2][k]
        idx = self.index[kind].get(tok)
        if idx is not None and (idx >= 0 or wildcard):
            return idx
        singular = kind[:-1]
        line = _token_line(stmt, k)
        if tok == "*":
            raise self.error(f"{self._head(stmt)}: '*' is not allowed here", line)
        if _INT_RE.match(tok) and int(tok) < len(self.names[kind]):
            return int(tok)  # an index with leading zeros
        if _INT_RE.match(tok):
            raise self.error(
                f"{self._head(stmt)}: {singular} index {tok} is out of range "
                f"(there are {len(self.names[kind])} {kind})", line)
        if _NAME_RE.match(tok) and tok not in _RESERVED:
            raise self.error(f"{self._head(stmt)}: unknown {singular} name {tok!r}", line)
        raise self.error(
            f"{self._head(stmt)}: expected {'an' if singular[0] in 'ao' else 'a'} {singular} "
            f"(name, index{' or *' if wildcard else ''}), found {tok!r}", line)

    def fields(self, stmt: _Statement, max_fields: int) -> tuple[list[int], int]:
        """Token positions of the ``:``-separated fields after the keyword, and where values start.

        ``T: a : s : s' p`` gives field positions ``[1, 3, 5]`` and values at 6.
        """
        toks = stmt[2]
        if not toks or toks[0] != ":":
            found = repr(toks[0]) if toks else "end of entry"
            raise self.error(f"expected ':' after {stmt[0]}, found {found}", stmt[1])
        positions = []
        k = 1
        while True:
            if k >= len(toks) or toks[k] == ":":
                found = "end of entry" if k >= len(toks) else "':'"
                raise self.error(f"{self._head(stmt)}: expected an action, state or "
                                 f"observation, found {found}", _token_line(stmt, k))
            positions.append(k)
            k += 1
            if k < len(toks) and toks[k] == ":":
                if len(positions) == max_fields:
                    raise self.error(f"{self._head(stmt)}: too many ':'-separated fields "
                                     f"(at most {max_fields})", _token_line(stmt, k))
                k += 1
                continue
            return positions, k

    # ---- statements ------------------------------------------------------------------------

    def handle(self, stmt: _Statement) -> None:
        keyword, line, toks, _ = stmt
        if keyword in ("T", "O", "R"):
            if self.phase < 2:
                self.begin_entries(stmt)
            if keyword != "R" and len(toks) == 7 and toks[0] == toks[2] == toks[4] == ":":
                # fast path for the single entries that make up large files; anything
                # unusual falls through to the general path, which reports errors
                table = self.trans if keyword == "T" else self.obs
                assert table is not None
                col_index = self.index["states" if keyword == "T" else "observations"]
                a = self.index["actions"].get(toks[1])
                r = self.index["states"].get(toks[3])
                c = col_index.get(toks[5])
                tok = toks[6]
                if a is not None and r is not None and c is not None and _NUMBER_RE.match(tok):
                    p = float(tok)
                    if 0.0 <= p <= 1.0:
                        table.set_entry(a, r, c, p, line)
                        return
            if keyword == "T":
                self.transition(stmt)
            elif keyword == "O":
                self.observation(stmt)
            else:
                self.reward(stmt)
        elif keyword == "start":
            self.start_belief(stmt)
        else:
            self.preamble(stmt)

    def preamble(self, stmt: _Statement) -> None:
        keyword, line, toks, _ = stmt
        if self.phase > 0:
            where = "start:" if self.phase == 1 else "T:/O:/R: entries"
            raise self.error(f"{keyword}: must come in the preamble, before {where}", line)
        if keyword in self.seen:
            raise self.error(f"{keyword}: is given twice (first at line {self.seen[keyword]})",
                             line)
        self.seen[keyword] = line
        if not toks or toks[0] != ":":
            found = repr(toks[0]) if toks else "end of entry"
            raise self.error(f"expected ':' after {keyword}, found {found}", line)
        if keyword == "discount":
            value = self.number(stmt, 1, "the discount factor")
            if len(toks) > 2:
                raise self.error(f"discount: expected one number, found extra token "
                                 f"{toks[2]!r}", _token_line(stmt, 2))
            if not 0.0 <= value < 1.0:
                raise self.error(f"discount: {toks[1]} is not in [0, 1) (an undiscounted "
                                 f"model cannot be solved for an infinite horizon)", line)
            self.discount = value
        elif keyword == "values":
            if len(toks) != 2 or toks[1] not in ("reward", "cost"):
                found = " ".join(toks[1:]) or "nothing"
                raise self.error(f"values: expected 'reward' or 'cost', found {found!r}", line)
            self.values = toks[1]
        else:
            self.declare(stmt)

    def declare(self, stmt: _Statement) -> None:
        kind, line, toks, _ = stmt
        words = toks[1:]
        if not words:
            raise self.error(f"{kind}: expected a count or a list of names, found nothing",
                             line)
        if len(words) == 1 and _INT_RE.match(words[0]):
            count = int(words[0])
            if count < 1:
                raise self.error(f"{kind}: there must be at least one", line)
            if count > MAX_ELEMENTS:
                raise self.error(f"{kind}: {count} is more than the supported "
                                 f"{MAX_ELEMENTS}", line)
            names = tuple(str(i) for i in range(count))
        else:
            for k, word in enumerate(words, start=1):
                if not _NAME_RE.match(word) or word in _RESERVED:
                    why = "is a reserved word" if word in _RESERVED else (
                        "is not a name (a name starts with a letter and holds letters, "
                        "digits, '_' and '-')")
                    raise self.error(f"{kind}: {word!r} {why}", _token_line(stmt, k))
            names = tuple(words)
            if len(set(names)) != len(names):
                seen: set[str] = set()
                for k, word in enumerate(words, start=1):
                    if word in seen:
                        raise self.error(f"{kind}: name {word!r} is listed twice",
                                         _token_line(stmt, k))
                    seen.add(word)
        index = {name: i for i, name in enumerate(names)}
        index.update({str(i): i for i in range(len(names))})
        index["*"] = -1
        self.names[kind] = names
        self.index[kind] = index

    def require(self, kinds: Sequence[str], stmt: _Statement) -> None:
        for kind in kinds:
            if kind not in self.names:
                raise self.error(f"{stmt[0]}: comes before the {kind}: declaration "
                                 f"(missing header)", stmt[1])

    def start_belief(self, stmt: _Statement) -> None:
        _, line, toks, _ = stmt
        if self.phase > 0:
            where = "is given twice" if self.phase == 1 else "must come before T:/O:/R: entries"
            raise self.error(f"start: {where}", line)
        self.require(("states",), stmt)
        self.phase = 1
        self.start_line = line
        n_s = len(self.names["states"])
        mode = None
        k = 0
        if toks and toks[0] in ("include", "exclude"):
            mode, k = toks[0], 1
        if k >= len(toks) or toks[k] != ":":
            found = repr(toks[k]) if k < len(toks) else "end of entry"
            raise self.error(f"expected ':' after start{' ' + mode if mode else ''}, "
                             f"found {found}", line)
        k += 1
        words = toks[k:]
        head = f"start {mode}:" if mode else "start:"
        if not words:
            raise self.error(f"{head} expected a start belief, found nothing", line)
        if mode is not None:
            chosen = np.zeros(n_s, dtype=bool)
            for j in range(k, len(toks)):
                chosen[self.element(stmt, j, "states", wildcard=False)] = True
            if mode == "exclude":
                chosen = ~chosen
            if not chosen.any():
                raise self.error(f"{head} leaves no state to start in", line)
            self.start = chosen / chosen.sum()
            return
        if len(words) == 1 and words[0] == "uniform":
            self.start = np.full(n_s, 1.0 / n_s)
            return
        single_state = len(words) == 1 and (
            not _NUMBER_RE.match(words[0]) or (n_s > 1 and _INT_RE.match(words[0])))
        if len(words) == 1 and n_s > 1 and not single_state:
            raise self.error(f"start: expected {n_s} probabilities, 'uniform' or a "
                             f"state, found the single number {words[0]}", line)
        if single_state:
            state = self.element(stmt, k, "states", wildcard=False)
            self.start = np.zeros(n_s)
            self.start[state] = 1.0
            return
        belief = self.numbers(stmt, k, n_s, "start probabilities (one per state)", True)
        total = float(belief.sum())
        deviation = abs(total - 1.0)
        if deviation > PROBABILITY_TOLERANCE:
            if _beyond_rounding(deviation):
                raise self.error(f"start: probabilities sum to {total:.10g}, not 1 (rounding "
                                 f"up to {ROUNDING_TOLERANCE:g} is tolerated)", line)
            warnings.warn(
                f"{self.source}:{line}: start belief sums to {total:.10g}; renormalised",
                ModelFileWarning, stacklevel=4)
            belief = belief / total
        self.start = belief

    def begin_entries(self, stmt: _Statement) -> None:
        self.require(("states", "actions", "observations"), stmt)
        for keyword in ("discount", "values"):
            if keyword not in self.seen:
                raise self.error(f"{stmt[0]}: comes before a {keyword}: line (missing header; "
                                 f"it must be in the preamble)", stmt[1])
        self.phase = 2
        n_s = len(self.names["states"])
        n_a = len(self.names["actions"])
        n_o = len(self.names["observations"])
        self.trans = _RowTable(n_a, n_s, n_s)
        self.obs = _RowTable(n_a, n_s, n_o)
        self.r_base = [{} for _ in range(n_a)]
        self.r_fine = [{} for _ in range(n_a)]

    def transition(self, stmt: _Statement) -> None:
        table = self.trans
        assert table is not None
        pos, k = self.fields(stmt, 3)
        line = stmt[1]
        a = self.element(stmt, pos[0], "actions")
        n_s = table.n_rows
        if len(pos) == 3:
            s = self.element(stmt, pos[1], "states")
            sp = self.element(stmt, pos[2], "states")
            table.set_entry(a, s, sp, self.probability(stmt, k), line)
        elif len(pos) == 2:
            s = self.element(stmt, pos[1], "states")
            if self._keyword_value(stmt, k, ("uniform",)):
                table.set_row(a, s, 1.0 / n_s, line)
            else:
                row = self.numbers(stmt, k, n_s, "probabilities (a row over next states)", True)
                table.set_row(a, s, row, line)
        else:
            word = self._keyword_value(stmt, k, ("uniform", "identity"))
            if word == "uniform":
                table.set_matrix(a, 1.0 / n_s, line)
            elif word == "identity":
                table.set_matrix(a, "identity", line)
            else:
                values = self.numbers(stmt, k, n_s * n_s,
                                      f"probabilities (a {n_s}x{n_s} matrix)", True)
                table.set_matrix(a, values.reshape(n_s, n_s), line)

    def observation(self, stmt: _Statement) -> None:
        table = self.obs
        assert table is not None
        pos, k = self.fields(stmt, 3)
        line = stmt[1]
        a = self.element(stmt, pos[0], "actions")
        n_s, n_o = table.n_rows, table.n_cols
        if len(pos) == 3:
            sp = self.element(stmt, pos[1], "states")
            o = self.element(stmt, pos[2], "observations")
            table.set_entry(a, sp, o, self.probability(stmt, k), line)
        elif len(pos) == 2:
            sp = self.element(stmt, pos[1], "states")
            if self._keyword_value(stmt, k, ("uniform",)):
                table.set_row(a, sp, 1.0 / n_o, line)
            else:
                row = self.numbers(stmt, k, n_o, "probabilities (a row over observations)",
                                   True)
                table.set_row(a, sp, row, line)
        else:
            if self._keyword_value(stmt, k, ("uniform",)):
                table.set_matrix(a, 1.0 / n_o, line)
            else:
                values = self.numbers(stmt, k, n_s * n_o,
                                      f"probabilities (a {n_s}x{n_o} matrix)", True)
                table.set_matrix(a, values.reshape(n_s, n_o), line)

    def _keyword_value(self, stmt: _Statement, k: int, allowed: Sequence[str]) -> str | None:
        """The matrix keyword at token ``k`` when the entry's value is one, else None."""
        toks = stmt[2]
        if k < len(toks) and toks[k] in _RESERVED:
            if toks[k] not in allowed:
                raise self.error(f"{self._head(stmt)}: {toks[k]!r} is not allowed here "
                                 f"(expected numbers{' or ' if allowed else ''}"
                                 f"{' or '.join(repr(w) for w in allowed)})",
                                 _token_line(stmt, k))
            if len(toks) > k + 1:
                raise self.error(f"{self._head(stmt)}: unexpected token {toks[k + 1]!r} "
                                 f"after {toks[k]!r}", _token_line(stmt, k + 1))
            return toks[k]
        return None

    def reward(self, stmt: _Statement) -> None:
        pos, k = self.fields(stmt, 4)
        if len(pos) < 2:
            raise self.error("R: expected 'R: action : state ...' (at least an action and a "
                             "start state)", stmt[1])
        a = self.element(stmt, pos[0], "actions")
        s = self.element(stmt, pos[1], "states")
        n_s = len(self.names["states"])
        n_o = len(self.names["observations"])
        if len(pos) == 4:
            sp = self.element(stmt, pos[2], "states")
            o = self.element(stmt, pos[3], "observations")
            value: float | np.ndarray = self.number(stmt, k, "a reward")
            if len(stmt[2]) > k + 1:
                raise self.error(f"R: expected one reward, found extra token "
                                 f"{stmt[2][k + 1]!r}", _token_line(stmt, k + 1))
            form = 0
        elif len(pos) == 3:
            sp = self.element(stmt, pos[2], "states")
            o = -1
            value = self.numbers(stmt, k, n_o, "rewards (a row over observations)", False)
            form = 1
        else:
            sp, o = -1, -1
            value = self.numbers(stmt, k, n_s * n_o, f"rewards (a {n_s}x{n_o} matrix)", False)
            form = 2
        whole_row = sp < 0 and o < 0
        actions = range(len(self.r_base)) if a < 0 else (a,)
        states = range(n_s) if s < 0 else (s,)
        for ai in actions:
            base, fine = self.r_base[ai], self.r_fine[ai]
            if whole_row and form == 0:
                for si in states:
                    base[si] = value  # type: ignore[assignment]
                    fine.pop(si, None)
            elif whole_row:
                command = (sp, o, value, form)
                for si in states:
                    base[si] = 0.0
                    fine[si] = [command]
            else:
                command = (sp, o, value, form)
                for si in states:
                    cmds = fine.get(si)
                    if cmds is None:
                        fine[si] = [command]
                    else:
                        cmds.append(command)

    # ---- assembly --------------------------------------------------------------------------

    def finish(self) -> TabularPOMDP:
        for keyword in _PREAMBLE:
            if keyword not in self.seen:
                raise self.error(f"missing header: no {keyword}: line", self.eof_line)
        if self.trans is None or self.obs is None:
            raise self.error("no T:, O: or R: entries (end of file reached)", self.eof_line)
        states = self.names["states"]
        actions = self.names["actions"]
        observations = self.names["observations"]
        transitions = self.trans.build("T", actions, states, self.source, self.eof_line)
        obs = self.obs.build("O", actions, states, self.source, self.eof_line)
        rewards = self.expected_rewards(transitions, obs)
        if self.values == "cost":
            rewards = -rewards + 0.0  # + 0.0 turns -0.0 into 0.0
        if not np.all(np.isfinite(rewards)):
            raise self.error("expected rewards overflow (a reward is too large)",
                             self.eof_line)
        start = self.start if self.start is not None else np.full(len(states),
                                                                  1.0 / len(states))
        assert self.discount is not None
        return TabularPOMDP(
            transitions=transitions,
            observations=obs,
            rewards=rewards,
            initial_belief=start,
            discount=self.discount,
            states=states,
            actions=actions,
            observation_names=observations,
        )

    def expected_rewards(self, transitions: Sequence[sparse.csr_array],
                         obs: Sequence[sparse.csr_array]) -> np.ndarray:
        """``R(s, a)`` from the reward entries: expected over ``s'`` and ``o``, shape (S, A)."""
        n_s = len(self.names["states"])
        n_o = len(self.names["observations"])
        rewards = np.zeros((n_s, len(self.r_base)))
        for a, (base, fine) in enumerate(zip(self.r_base, self.r_fine, strict=True)):
            if base:
                rows = np.fromiter(base.keys(), dtype=np.int64, count=len(base))
                rewards[rows, a] = np.fromiter(base.values(), dtype=float, count=len(base))
            if not fine:
                continue
            t, o_mat = transitions[a], obs[a]
            for s, commands in fine.items():
                lo, hi = t.indptr[s], t.indptr[s + 1]
                next_states = t.indices[lo:hi]
                t_probs = t.data[lo:hi]
                starts = o_mat.indptr[next_states]
                counts = o_mat.indptr[next_states + 1] - starts
                total = int(counts.sum())
                offsets = np.repeat(starts - (np.cumsum(counts) - counts), counts)
                flat = np.arange(total) + offsets
                sp_arr = np.repeat(next_states, counts)
                o_arr = o_mat.indices[flat]
                weights = np.repeat(t_probs, counts) * o_mat.data[flat]
                vals = np.full(total, base.get(s, 0.0))
                for sp, o, value, form in commands:
                    if form == 2:
                        vals = np.asarray(value).reshape(n_s, n_o)[sp_arr, o_arr]
                        continue
                    mask = np.ones(total, dtype=bool)
                    if sp >= 0:
                        mask &= sp_arr == sp
                    if o >= 0:
                        mask &= o_arr == o
                    vals[mask] = value if form == 0 else np.asarray(value)[o_arr[mask]]
                if total and np.all(vals == vals[0]):
                    rewards[s, a] = vals[0]  # one value over the support: exact, not summed
                else:
                    rewards[s, a] = float(np.dot(weights, vals))
        return rewards


def parse_pomdp(text: str, *, source: str = "<string>") -> TabularPOMDP:
    """Parse the text of a Cassandra ``.pomdp`` file into a :class:`TabularPOMDP`.

    Args:
        text: the file's contents.
        source: the name used in error messages (a path, or ``"<string>"``).

    Returns:
        The model, with sparse ``T[a]`` (S, S), ``O[a]`` (S, O), expected rewards (S, A).

    Raises:
        ModelFileError: the text is malformed; the message names the line and what was expected.
    """
    parser = _Parser(source)
    for stmt in _statements(text, source):
        parser.handle(stmt)
    # the last line of the file, for errors found only once everything has been read
    parser.eof_line = max(1, text.count("\n") + (not text.endswith("\n")))
    return parser.finish()


def read_pomdp(path: str | os.PathLike[str]) -> TabularPOMDP:
    """Read a ``.pomdp`` file (gzip-compressed files are unpacked in memory).

    Args:
        path: the file; gzip is recognised by its magic bytes, whatever the name.

    Returns:
        The model, as :func:`parse_pomdp` returns it.

    Raises:
        ModelFileError: the file cannot be read or is malformed.
    """

    source = str(path)
    # a parse takes many times the text's size: a file above 1/20 of the memory budget is
    # refused before reading, a gzip file once 1/20 of the budget has been decompressed (a
    # chunk at a time: a gzip bomb is never unpacked whole), and a folder, FIFO or device
    # (/dev/zero) is not read at all
    data = read_maybe_gzip(path, max_bytes=memory_budget_bytes() // 20, what=".pomdp",
                           error=ModelFileError, limit_note=" (1/20 of the memory budget, "
                           "UASCMA_MEMORY_BUDGET)")
    # latin-1 never fails; a non-ASCII byte outside a comment is then refused as a bad token
    return parse_pomdp(data.decode("latin-1"), source=source)


# ---- writer ----------------------------------------------------------------------------------


def _float(x: float) -> str:
    """``repr`` of ``x`` with a decimal point, as the format requires (``1e-05`` -> ``1.0e-05``)."""
    text = repr(float(x))
    if "e" in text and "." not in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def _default_names(names: Sequence[str]) -> bool:
    return all(name == str(i) for i, name in enumerate(names))


def _check_names(kind: str, names: Sequence[str]) -> None:
    if not names:
        raise ModelConsistencyError(f"cannot write a .pomdp file with no {kind}")
    if _default_names(names):
        return
    for name in names:
        if not isinstance(name, str) or not _NAME_RE.match(name) or name in _RESERVED:
            raise ModelConsistencyError(
                f"cannot write {kind[:-1]} name {name!r} to a .pomdp file: a name must start "
                f"with a letter, hold only letters, digits, '_' and '-', and not be a keyword")
    if len(set(names)) != len(names):
        raise ModelConsistencyError(f"{kind} names are not unique")


def _check_distribution(what: str, matrix: sparse.csr_array | np.ndarray, shape: tuple) -> None:
    m = sparse.csr_array(matrix)
    if m.shape != shape:
        raise ModelConsistencyError(f"{what} has shape {m.shape}, expected {shape}")
    if m.nnz and (not np.all(np.isfinite(m.data)) or m.data.min() < 0 or m.data.max() > 1):
        raise ModelConsistencyError(f"{what} has a probability outside [0, 1]")
    sums = np.asarray(m.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROUNDING_TOLERANCE)
    if len(bad):
        raise ModelConsistencyError(f"{what}: row {int(bad[0])} sums to {sums[bad[0]]:.10g}")


def format_pomdp(pomdp: TabularPOMDP) -> str:
    """The text of ``pomdp`` as a Cassandra ``.pomdp`` file, exact to the last bit of every float.

    Args:
        pomdp: the model; names must be valid ``.pomdp`` names (or ``"0"``, ``"1"``, ...).

    Returns:
        The file's contents, ending with a newline.

    Raises:
        ModelConsistencyError: a name cannot be written, or an array is not a valid model.
    """
    n_s, n_a, n_o = pomdp.n_states, pomdp.n_actions, pomdp.n_observations
    _check_names("states", pomdp.states)
    _check_names("actions", pomdp.actions)
    _check_names("observations", pomdp.observation_names)
    if not 0.0 <= pomdp.discount < 1.0:
        raise ModelConsistencyError(f"discount {pomdp.discount} is not in [0, 1)")
    if len(pomdp.transitions) != n_a or len(pomdp.observations) != n_a:
        raise ModelConsistencyError("need one T and one O matrix per action")
    for a in range(n_a):
        _check_distribution(f"T[{pomdp.actions[a]}]", pomdp.transitions[a], (n_s, n_s))
        _check_distribution(f"O[{pomdp.actions[a]}]", pomdp.observations[a], (n_s, n_o))
    rewards = np.asarray(pomdp.rewards, dtype=float)
    if rewards.shape != (n_s, n_a) or not np.all(np.isfinite(rewards)):
        raise ModelConsistencyError(f"rewards must be finite with shape {(n_s, n_a)}")
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    _check_distribution("initial belief", b0.reshape(1, -1), (1, n_s))

    def listing(names: Sequence[str]) -> str:
        return str(len(names)) if _default_names(names) else " ".join(names)

    s_name = list(pomdp.states)
    a_name = list(pomdp.actions)
    o_name = list(pomdp.observation_names)
    out = [
        "# POMDP in Cassandra's .pomdp format, written by uascma.",
        "# Rewards are the expected immediate rewards R(s, a).",
    ]
    if not np.all(pomdp.available):
        out.append("# The model's action mask is not representable here and was not written.")
    if pomdp.terminal:
        out.append("# Terminal states (not representable here): "
                   + " ".join(s_name[i] for i in pomdp.terminal))
    out += [
        "",
        f"discount: {_float(pomdp.discount)}",
        "values: reward",
        f"states: {listing(s_name)}",
        f"actions: {listing(a_name)}",
        f"observations: {listing(o_name)}",
        "",
        "start:",
        " ".join(_float(p) for p in b0),
        "",
    ]
    for key, matrices, col_name in (("T", pomdp.transitions, s_name),
                                    ("O", pomdp.observations, o_name)):
        for a in range(n_a):
            m = sparse.csr_array(pomdp.transitions[a] if key == "T" else matrices[a])
            m.sort_indices()
            indptr, indices, data = m.indptr, m.indices, m.data
            n_cols = m.shape[1]
            for r in range(n_s):
                lo, hi = indptr[r], indptr[r + 1]
                cols, vals = indices[lo:hi], data[lo:hi]
                nonzero = vals != 0.0
                cols, vals = cols[nonzero], vals[nonzero]
                if 3 * len(cols) > n_cols and n_cols > 3:
                    row = np.zeros(n_cols)
                    row[cols] = vals
                    out.append(f"{key}: {a_name[a]} : {s_name[r]}")
                    out.append(" ".join(_float(p) for p in row))
                else:
                    prefix = f"{key}: {a_name[a]} : {s_name[r]} : "
                    out.extend(f"{prefix}{col_name[c]} {_float(p)}"
                               for c, p in zip(cols.tolist(), vals.tolist(), strict=True))
            out.append("")
    for a in range(n_a):
        for s in np.flatnonzero(rewards[:, a]).tolist():
            out.append(f"R: {a_name[a]} : {s_name[s]} : * : * {_float(rewards[s, a])}")
    out.append("")
    return "\n".join(out)


def write_pomdp(pomdp: TabularPOMDP, path: str | os.PathLike[str]) -> None:
    """Write ``pomdp`` to ``path`` atomically (a temporary file in the same folder, then rename).

    Args:
        pomdp: the model (see :func:`format_pomdp` for what can be written).
        path: the destination; a name ending in ``.gz`` is written gzip-compressed.

    Raises:
        ModelConsistencyError: the model cannot be written.
        ModelFileError: the file cannot be written.
    """
    data = format_pomdp(pomdp).encode("ascii")
    if Path(path).suffix == ".gz":
        data = gzip.compress(data, mtime=0)
    try:
        atomic_write_bytes(path, data)
    except FileWriteError as exc:  # a refused target, a full disk: the file is left as it was
        raise ModelFileError(str(exc).removeprefix(f"{path}: "), path=str(path)) from exc
