"""Conditional probability tables: the factors of the dynamic decision network.

A factor gives ``P(child | parents)`` as rows keyed by the parents' values joined with ``|``.
A key part may be ``*`` (any value). Rows apply in the order they are written and a later row
overrides an earlier one for the parent combinations it matches (the semantics of the Cassandra
``.pomdp`` format), so a table can state a general rule and then its exceptions. After the rows
are applied every parent combination must be covered.

Two kinds of factor:

- a *distribution* factor gives, per row, a probability for every value of the child
  (``{MM0 = 0.995, MM1 = 0.005}``), summing to 1;
- an *event* factor gives, per row, the probability of one event happening in the step (a
  completion, a failure), a single number in [0, 1].
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

#: Tolerance on a row's sum.
ROW_SUM_TOLERANCE = 1e-9


class FactorError(ValueError):
    """A factor's rows are malformed; the message names the row key and the problem."""

    def __init__(self, message: str, key: str | None = None):
        self.row_key = key
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Factor:
    """A validated conditional probability table.

    Attributes:
        name: the factor's name in the config (``motor_margin``).
        parents: parent variable names, in key order.
        parent_values: the domain of each parent.
        child_values: the domain of the child, or ``None`` for an event factor.
        table: dense array of shape ``(*parent sizes, child size)`` for a distribution factor or
            ``(*parent sizes,)`` for an event factor.
        source: where the numbers come from (paper table, assumption and reason).
        rows: the rows as written, in order, for export and display.
    """

    name: str
    parents: tuple[str, ...]
    parent_values: tuple[tuple[str, ...], ...]
    child_values: tuple[str, ...] | None
    table: np.ndarray
    source: str
    rows: tuple[tuple[str, object], ...]

    @property
    def is_event(self) -> bool:
        return self.child_values is None

    def lookup(self, **parents: str) -> np.ndarray | float:
        """The row for these parent values: a distribution array, or the event probability."""
        index = tuple(
            values.index(parents[name])
            for name, values in zip(self.parents, self.parent_values, strict=True)
        )
        row = self.table[index]
        return float(row) if self.is_event else row

    @classmethod
    def from_rows(
        cls,
        name: str,
        parents: Sequence[str],
        parent_values: Sequence[Sequence[str]],
        child_values: Sequence[str] | None,
        rows: Mapping[str, object],
        source: str,
    ) -> Factor:
        """Build a factor from ``{key: row}``; raises :class:`FactorError` naming the bad row."""
        parents = tuple(parents)
        domains = tuple(tuple(v) for v in parent_values)
        child = None if child_values is None else tuple(child_values)
        shape = tuple(len(d) for d in domains)
        table = np.full(shape + (() if child is None else (len(child),)), np.nan)
        covered = np.zeros(shape, dtype=bool)
        key_form = "|".join(parents)
        for key, row in rows.items():
            if not isinstance(key, str):
                raise FactorError(f"row key {key!r} must be a string", key=str(key))
            parts = [p.strip() for p in key.split("|")]
            if len(parts) != len(parents):
                raise FactorError(
                    f"row key {key!r} must have {len(parents)} part(s) of the form {key_form!r}",
                    key=key,
                )
            selections: list[Sequence[int]] = []
            for part, parent, domain in zip(parts, parents, domains, strict=True):
                if part == "*":
                    selections.append(range(len(domain)))
                elif part in domain:
                    selections.append([domain.index(part)])
                else:
                    raise FactorError(
                        f"row key {key!r}: {parent} must be one of {', '.join(domain)} or '*', "
                        f"not {part!r}",
                        key=key,
                    )
            values = cls._row_values(key, row, child)
            for index in itertools.product(*selections):
                table[index] = values
                covered[index] = True
        if not covered.all():
            first = np.argwhere(~covered)[0]
            combo = "|".join(domains[i][j] for i, j in enumerate(first))
            n_missing = int((~covered).sum())
            raise FactorError(
                f"no row covers {combo!r} ({n_missing} parent combination(s) uncovered; "
                f"add a row for it or a '*' row)",
                key=None,  # the rows table is at fault, not a row of it (none names this combo)
            )
        return cls(name, parents, domains, child, table, source, tuple(rows.items()))

    @staticmethod
    def _row_values(key: str, row: object, child: tuple[str, ...] | None) -> np.ndarray | float:
        if child is None:
            p = _probability(row, key)
            return p
        if not isinstance(row, Mapping):
            raise FactorError(
                f"row {key!r} must be a table {{{', '.join(f'{c} = p' for c in child)}}}", key=key
            )
        unknown = [k for k in row if k not in child]
        if unknown:
            raise FactorError(
                f"row {key!r}: unknown value {unknown[0]!r} (expected {', '.join(child)})",
                key=key,
            )
        missing = [c for c in child if c not in row]
        if missing:
            raise FactorError(f"row {key!r}: missing probability for {missing[0]!r}", key=key)
        values = np.array([_probability(row[c], f"{key}.{c}") for c in child])
        total = float(values.sum())
        if abs(total - 1.0) > ROW_SUM_TOLERANCE:
            raise FactorError(f"row {key!r} sums to {total:.12g}, not 1", key=key)
        return values


def _probability(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FactorError(f"{where}: probability must be a number, not {value!r}", key=where)
    p = float(value)
    if not math.isfinite(p) or p < 0.0 or p > 1.0:
        raise FactorError(f"{where}: probability {value!r} is outside [0, 1]", key=where)
    return p
