"""The probability tables of the ``.pomdp`` reader: ``T`` and ``O`` filled entry by entry, then
built into one sparse matrix per action with every row checked to sum to 1.

Later entries override earlier ones element by element (last writer wins). A row whose sum is
off 1 by rounding in the file (at most :data:`ROUNDING_TOLERANCE`) is divided by its sum; a
larger deviation, or a row no entry sets, is a :class:`~uascma.errors.ModelFileError` naming the
line that last set the row.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import sparse

from uascma.errors import ModelFileError
from uascma.pomdp.tabular import PROBABILITY_TOLERANCE
from uascma.validate import check_size

#: Largest deviation of a probability sum from 1 that is treated as rounding in the file and
#: renormalised; beyond it the file is refused.
ROUNDING_TOLERANCE = 1e-4


def beyond_rounding(deviation: float) -> bool:
    """Whether a probability sum off 1 by ``deviation`` is more than rounding in the file."""
    # the slack keeps 0.3333 * 3 (off by 1e-4 plus a float ulp) on the tolerated side
    return deviation > ROUNDING_TOLERANCE * (1.0 + 1e-9)


class RowTable:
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
        """One element ``P[a][r, c] = p`` (-1: every action, row or column), set at ``line``."""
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
        """Row ``r`` of ``P[a]`` (-1: every action or row): a constant or a full vector."""
        for ai in self._actions(a):
            base, extra, lines = self.base[ai], self.extra[ai], self.line[ai]
            for ri in self._rows(r):
                base[ri] = values
                extra.pop(ri, None)
                lines[ri] = line

    def set_matrix(self, a: int, values: float | np.ndarray | str, line: int) -> None:
        """The whole of ``P[a]`` (-1: every action): a constant, a matrix, or ``"identity"``."""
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
                    if beyond_rounding(deviation):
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


__all__ = ["ROUNDING_TOLERANCE", "RowTable", "beyond_rounding"]
