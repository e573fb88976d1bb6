"""The per-cell summary table the claim predicates read: policy x P_o x battery health ->
completion, safety, reward (mean, SEM), P_MinMax and run counts.

Any model's results fit: a campaign store (:meth:`CellTable.from_campaign`), the summaries of a
transition-matrix sweep or of :func:`uascma.campaign.summary.cell_summaries` (same dict form,
:meth:`CellTable.from_summaries`), or exact values (``runs=None``: an absorbing-chain
probability has no sampling error).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from uascma.campaign.store import ResultStore, open_existing
from uascma.campaign.summary import cell_summaries
from uascma.claims.decide import INCONCLUSIVE, Decision, Estimate
from uascma.readings import NAMES, check_reading, safe_count


@dataclass(frozen=True)
class PMinMax:
    """P_MinMax over a cell's runs (the paper's Eq. 10): mean, sample std, minimum."""

    mean: float
    std: float
    min: float


@dataclass(frozen=True, eq=False)
class RunOutcomes:
    """A cell's runs one by one: the run index and each run's outcomes. Every policy of a
    campaign flies run ``r`` from the same draw (common random numbers: the master seed and
    ``r``), so two cells' outcomes are paired by run index and a test compares them pair by
    pair (:mod:`uascma.claims.stats`)."""

    run: np.ndarray
    completed: np.ndarray
    #: safe in the paper's reading (no Terminate, no failure; :mod:`uascma.readings`)
    safe: np.ndarray
    reward: np.ndarray
    #: the runs that ended by the Terminate action (parachute), when known
    terminated: np.ndarray | None = None
    #: the runs that did not fail (a Terminate is not a failure), when known
    no_failure: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.run)
        known = tuple(a for a in (self.terminated, self.no_failure) if a is not None)
        if any(len(a) != n for a in (self.completed, self.safe, self.reward, *known)):
            raise ValueError("run outcomes of unequal lengths")
        if len(np.unique(self.run)) != n:
            raise ValueError("run outcomes with a repeated run index")

    def __len__(self) -> int:
        return len(self.run)

    @classmethod
    def from_records(cls, records: Any) -> RunOutcomes:
        """From a simulator's per-run records (anything with the arrays ``run``,
        ``completed_original``, ``safe``, ``reward`` and optionally ``terminated`` and
        ``no_failure``, as :class:`uascma.tmat.simulator.RunRecords` has): the runs of a cell
        simulated in process, paired with the other cells simulated from the same seed."""
        term = getattr(records, "terminated", None)
        no_failure = getattr(records, "no_failure", None)
        return cls(np.asarray(records.run, dtype=np.int64),
                   np.asarray(records.completed_original, dtype=np.int8),
                   np.asarray(records.safe, dtype=np.int8),
                   np.asarray(records.reward, dtype=float),
                   None if term is None else np.asarray(term, dtype=np.int8),
                   None if no_failure is None else np.asarray(no_failure, dtype=np.int8))

    def in_reading(self, reading: str) -> np.ndarray | None:
        """The runs safe in ``reading`` (:data:`READINGS`), ``None`` when not recorded."""
        return self.safe if check_reading(reading) == "safe" else self.no_failure


@dataclass(frozen=True)
class Cell:
    """One cell's summary. ``runs`` is ``None`` for exact values (then ``completed``, ``safe``
    and ``no_failure`` hold the probabilities, not counts, and ``reward_sem`` is 0).
    ``outcomes``, when present, holds the runs one by one (a campaign store's cells have them;
    a summary does not), which lets the tests pair two cells' runs.

    Both readings of a safe flight (:mod:`uascma.readings`): ``safe``, the paper's (no
    Terminate, no failure), and ``no_failure`` (``None`` when not recorded); ``reading`` names
    the one :attr:`safety` reports (:meth:`CellTable.under` sets it)."""

    policy: str
    p_obs: float
    battery: str
    runs: int | None
    completed: float
    #: ``None`` when a summary records neither it nor the terminated flights
    safe: float | None
    reward_mean: float
    reward_sem: float
    p_minmax: PMinMax | None = None
    outcomes: RunOutcomes | None = field(default=None, compare=False, repr=False)
    #: flights ended by the Terminate action (a count, or a probability when ``runs`` is
    #: ``None``); ``None`` when unknown
    terminated: float | None = None
    #: flights that did not fail (a count, or a probability when ``runs`` is ``None``);
    #: ``None`` when unknown
    no_failure: float | None = None
    #: the reading of a safe flight :attr:`safety` reports: ``safe`` or ``no_failure``
    reading: str = "safe"

    @property
    def safety_count(self) -> float:
        """The flights safe in the cell's :attr:`reading` (a count, or a probability when
        ``runs`` is ``None``)."""
        value = self.safe if self.reading == "safe" else self.no_failure
        if value is None:
            raise ValueError(f"cell {self.key} does not record its {self.reading!r} flights")
        return value

    @property
    def key(self) -> tuple[str, float, str]:
        """``(policy, P_o, battery)``."""
        return self.policy, self.p_obs, self.battery

    def _runs(self, values: np.ndarray | None) -> dict[str, Any]:
        if self.outcomes is None or values is None:
            return {"cell": self.key}
        return {"cell": self.key, "values": values, "run_ids": self.outcomes.run}

    @property
    def completion(self) -> Estimate:
        """The original-plan completion rate with its 95 % Wilson interval."""
        if self.runs is None:
            return Estimate.exactly(self.completed, cell=self.key)
        return Estimate.rate(round(self.completed), self.runs, **self._runs(
            None if self.outcomes is None else self.outcomes.completed))

    @property
    def safety(self) -> Estimate:
        """The safe-flight rate in the cell's :attr:`reading` with its 95 % Wilson interval."""
        if self.runs is None:
            return Estimate.exactly(self.safety_count, cell=self.key)
        return Estimate.rate(round(self.safety_count), self.runs, **self._runs(
            None if self.outcomes is None else self.outcomes.in_reading(self.reading)))

    def reward(self, k: float = 2.0) -> Estimate:
        """Mean undiscounted reward with ``k`` SEM either side."""
        if self.runs is None:
            return Estimate.exactly(self.reward_mean, cell=self.key)
        return Estimate.mean(self.reward_mean, self.reward_sem, self.runs, k, **self._runs(
            None if self.outcomes is None else self.outcomes.reward))

    def metric(self, name: str) -> Estimate:
        """``completion``, ``safety`` or ``reward`` (2 SEM) by name."""
        if name == "reward":
            return self.reward()
        if name not in ("completion", "safety"):
            raise ValueError(f"unknown metric {name!r}")
        rate: Estimate = getattr(self, name)
        return rate

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the rates with their intervals, reward, P_MinMax."""
        c, s = self.completion, self.safety
        return {"policy": self.policy, "p_obs": self.p_obs, "battery": self.battery,
                "runs": self.runs, "completion": c.value, "completion_ci": [c.low, c.high],
                "safety": s.value, "safety_ci": [s.low, s.high],
                "reward_mean": self.reward_mean, "reward_sem": self.reward_sem,
                "p_minmax": None if self.p_minmax is None else vars(self.p_minmax)}


#: the two readings of "safe" (:mod:`uascma.readings`, where they are defined): ``safe``, the
#: paper's "terminate action avoided, landing successful" (no Terminate, no failure);
#: ``no_failure``, a flight that did not fail (a Terminate under parachute is not a failure)
READINGS: tuple[str, ...] = NAMES


def _read_as(cell: Cell, reading: str) -> Cell | None:
    """The cell read in ``reading``, or ``None`` when it does not record that reading (its
    count, or its runs' column when it has its runs one by one)."""
    count = cell.safe if reading == "safe" else cell.no_failure
    if count is None or (cell.outcomes is not None
                         and cell.outcomes.in_reading(reading) is None):
        return None
    return cell if cell.reading == reading else replace(cell, reading=reading)


def _key(policy: str, p_obs: float, battery: str) -> tuple[str, float, str]:
    return policy, round(float(p_obs), 9), battery


class MissingCell(LookupError):
    """A cell a claim needs is not in the table (the claim is then inconclusive)."""


def part(label: str, fn: Callable[..., Decision]) -> tuple[str, Decision]:
    """A labelled part of a claim; a missing cell (:meth:`CellTable.require`) makes it
    inconclusive instead of raising. ``fn`` is called with no argument (a lambda's defaults
    bind the loop's values, hence ``...``)."""
    try:
        return label, fn()
    except MissingCell as exc:
        return label, Decision(INCONCLUSIVE, {"missing": str(exc)})


class CellTable:
    """Cells keyed by (policy, P_o, battery). P_o values match to 9 decimals."""

    def __init__(self, cells: Iterable[Cell]):
        self._cells: dict[tuple[str, float, str], Cell] = {}
        for c in cells:
            self._cells[_key(c.policy, c.p_obs, c.battery)] = c

    def __len__(self) -> int:
        return len(self._cells)

    def __iter__(self) -> Iterator[Cell]:
        return iter(self._cells.values())

    def get(self, policy: str, p_obs: float, battery: str) -> Cell | None:
        """The cell, or ``None`` when the table does not hold it (or it has no runs)."""
        return self._cells.get(_key(policy, p_obs, battery))

    def require(self, policy: str, p_obs: float, battery: str) -> Cell:
        """The cell, or :class:`MissingCell` when the table does not hold it (a claim's part
        that needs it is then inconclusive: :func:`part`)."""
        c = self.get(policy, p_obs, battery)
        if c is None:
            raise MissingCell(f"{policy} P_o {p_obs:g} {battery}")
        return c

    @property
    def policies(self) -> tuple[str, ...]:
        return tuple(sorted({k[0] for k in self._cells}))

    @property
    def p_obs(self) -> tuple[float, ...]:
        """The P_o values, highest first."""
        return tuple(sorted({k[1] for k in self._cells}, reverse=True))

    @property
    def batteries(self) -> tuple[str, ...]:
        return tuple(b for b in "GMP" if any(k[2] == b for k in self._cells))

    def total_runs(self) -> int:
        """Runs over every sampled cell."""
        return sum(c.runs or 0 for c in self)

    def under(self, reading: str) -> CellTable:
        """The table with its safety in ``reading`` (:data:`READINGS`): each cell's
        :attr:`Cell.safety` reads the column of that name (a campaign's ``safe``, the paper's
        reading, or ``no_failure``). Cells that do not record the reading are left out (a
        claim reading them is then inconclusive)."""
        check_reading(reading)
        cells = [_read_as(c, reading) for c in self]
        if all(a is b for a, b in zip(cells, self, strict=True)):
            return self
        return CellTable(c for c in cells if c is not None)

    @classmethod
    def from_summaries(cls, rows: Sequence[Mapping[str, Any]]) -> CellTable:
        """From per-cell summary dicts (``cell_summaries``, ``uascma tmat run --json``): keys
        ``policy, p_obs, battery, runs, completion_rate, safe_rate, no_failure_rate,
        mean_reward, reward_sem`` and optionally ``termination_rate`` and ``p_minmax``
        ``{mean, std, min}``. Cells without runs are left out.

        A summary written before the two readings were named (its ``safety_rate`` counted the
        flights that did not fail) is read as its ``no_failure_rate``, and its ``safe`` flights
        derived from its ``termination_rate`` (:func:`uascma.readings.safe_from`); without
        one, the cell does not record the paper's reading."""
        cells = []
        for r in rows:
            n = int(r["runs"])
            if n <= 0:
                continue
            pmm = r.get("p_minmax")
            term = r.get("termination_rate")
            terminated = None if term is None else round(float(term) * n)
            no_failure = round(float(r.get("no_failure_rate", r.get("safety_rate"))) * n)
            if "safe_rate" in r:
                safe: int | None = round(float(r["safe_rate"]) * n)
            else:
                safe = None if terminated is None else safe_count(no_failure, terminated)
            cells.append(Cell(
                policy=r["policy"], p_obs=float(r["p_obs"]), battery=r["battery"], runs=n,
                completed=round(float(r["completion_rate"]) * n),
                safe=safe,
                reward_mean=float(r["mean_reward"]), reward_sem=float(r["reward_sem"]),
                p_minmax=None if pmm is None else PMinMax(float(pmm["mean"]), float(pmm["std"]),
                                                          float(pmm["min"])),
                terminated=terminated, no_failure=no_failure))
        return cls(cells)

    @classmethod
    def from_store(cls, store: ResultStore) -> CellTable:
        """From an open campaign store: every cell's summary and its runs one by one
        (:class:`RunOutcomes`, for the paired tests), read a cell at a time."""
        cells = []
        for summary in cell_summaries(store):
            for cell in cls.from_summaries([summary]):
                a = dict(zip(store.OUTCOMES, store.outcomes(summary["cell"]).T, strict=True))
                out = RunOutcomes(a["run"].astype(np.int64),
                                  a["completed_original"].astype(np.int8),
                                  a["safe"].astype(np.int8), a["reward"],
                                  a["terminated"].astype(np.int8),
                                  a["no_failure"].astype(np.int8))
                cells.append(replace(cell, outcomes=out) if len(out) == cell.runs else cell)
        return cls(cells)

    @classmethod
    def from_campaign(cls, folder: str | Path) -> CellTable:
        """From a campaign folder's ``results.sqlite`` (:func:`~uascma.campaign.store.open_existing`
        raises a one-line error for a folder that is not one), with the runs one by one."""

        with open_existing(folder) as store:
            return cls.from_store(store)


def pooled_p_minmax(cells: Sequence[Cell]) -> tuple[PMinMax, int] | None:
    """P_MinMax over the union of the cells' runs, from each cell's (n, mean, std, min): the
    pooled mean, the pooled sample standard deviation (exact: within-cell plus between-cell sums
    of squares) and the smallest minimum; with the total run count. ``None`` without data."""
    data = [(c.runs, c.p_minmax) for c in cells if c.runs and c.p_minmax is not None]
    if not data:
        return None
    n_total = sum(n for n, _ in data)
    mean = sum(n * p.mean for n, p in data) / n_total
    ss = sum((n - 1) * p.std ** 2 + n * (p.mean - mean) ** 2 for n, p in data)
    std = math.sqrt(ss / (n_total - 1)) if n_total > 1 else 0.0
    return PMinMax(mean, std, min(p.min for _, p in data)), n_total


__all__ = ["READINGS", "Cell", "CellTable", "MissingCell", "PMinMax", "RunOutcomes", "part",
           "pooled_p_minmax"]
