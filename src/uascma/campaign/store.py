"""The campaign result store: one SQLite database in WAL mode per campaign folder.

Why SQLite: every finished task's runs go in with one transaction, so a killed campaign leaves
either all of a task's rows or none (no half-written part files, no manifest to keep in step);
the primary key ``(cell, run)`` makes a duplicate impossible rather than merely unlikely; WAL
lets ``uascma campaign status`` read while the campaign writes; and it is in the standard
library. Only the coordinating process writes; workers return their rows to it.

The ``meta`` table holds the campaign spec, its digest, the package version and the model
config's hash, so that a resumed campaign can refuse a changed spec. A run may carry
simulator-specific details (``extra``, JSON: the high-fidelity run's wind, fault draw, exit
status, ...) and the abstract transitions it went through: the ``transitions`` table counts, per
run, how often each ``(s, a, s')`` (state and action indices of :mod:`uascma.model.states`)
occurred; they are written in the run's transaction, so a run's counts are complete or absent.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uascma.errors import UascmaError

#: Per-run columns, in table order (after ``cell`` and ``run``).
RUN_COLUMNS: tuple[str, ...] = (
    "policy", "p_obs", "battery", "status", "completed_original", "landed_emergency",
    "terminated", "failed", "safe", "steps", "reward", "p_minmax", "error", "extra",
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    cell TEXT NOT NULL,
    run INTEGER NOT NULL,
    policy TEXT NOT NULL,
    p_obs REAL NOT NULL,
    battery TEXT NOT NULL,
    status TEXT NOT NULL,          -- 'ok' or 'error'
    completed_original INTEGER,
    landed_emergency INTEGER,
    terminated INTEGER,
    failed INTEGER,
    safe INTEGER,
    steps INTEGER,
    reward REAL,
    p_minmax REAL,
    error TEXT,                    -- the traceback of a run that raised
    extra TEXT,                    -- JSON: simulator-specific details of the run, or NULL
    PRIMARY KEY (cell, run)
);
CREATE TABLE IF NOT EXISTS transitions (
    cell TEXT NOT NULL,
    run INTEGER NOT NULL,
    s INTEGER NOT NULL,            -- state index (uascma.model.states.STATE_NAMES)
    a INTEGER NOT NULL,            -- action index (uascma.model.states.ACTIONS)
    s2 INTEGER NOT NULL,           -- next state index
    n INTEGER NOT NULL,            -- how many times the run went s -a-> s2
    PRIMARY KEY (cell, run, s, a, s2)
);
CREATE TABLE IF NOT EXISTS observations (
    cell TEXT NOT NULL,
    run INTEGER NOT NULL,
    s INTEGER NOT NULL,            -- state index the observation was made in
    o INTEGER NOT NULL,            -- observation index (uascma.model.pomdp.OBSERVATION_NAMES)
    n INTEGER NOT NULL,            -- how many times (estimated-mode hifi flights; issue 17)
    PRIMARY KEY (cell, run, s, o)
);
"""


class ResultStore:
    """The runs of one campaign, in ``DIR/results.sqlite``."""

    FILE = "results.sqlite"

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / self.FILE
        if self.path.exists() and not self.path.is_file():
            raise StoreError(f"{self.path}: is not a file (a campaign's result store is)")
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the result store: {exc}") from None
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
            columns = {row[1] for row in self._db.execute("PRAGMA table_info(runs)")}
            if "extra" not in columns:  # a store written before runs had details
                self._db.execute("ALTER TABLE runs ADD COLUMN extra TEXT")
            self._db.commit()
        except sqlite3.Error as exc:
            self._db.close()
            raise StoreError(f"{self.path}: not a usable campaign result store ({exc}); move it "
                             "away or use another --out folder") from None

    def close(self) -> None:
        """Close the database connection."""
        self._db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- meta -----------------------------------------------------------------------------

    def meta(self) -> dict[str, Any]:
        """The campaign's stored metadata (empty for a new folder)."""
        try:
            rows = self._db.execute("SELECT key, value FROM meta").fetchall()
            return {k: json.loads(v) for k, v in rows}
        except (sqlite3.Error, ValueError, TypeError) as exc:
            raise StoreError(f"{self.path}: the campaign metadata is corrupt ({exc})") from None

    def campaign_meta(self) -> dict[str, Any]:
        """The metadata of a started campaign (with its ``spec``), or :class:`StoreError`."""
        meta = self.meta()
        if not isinstance(meta.get("spec"), dict):
            raise StoreError(f"{self.path}: holds no campaign (no spec stored; an empty or "
                             "foreign database)")
        return meta

    def set_meta(self, values: dict[str, Any]) -> None:
        """Store metadata entries (JSON values), replacing existing keys, in one transaction."""
        with self._db:
            self._db.executemany("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                                 [(k, json.dumps(v, allow_nan=False))
                                  for k, v in values.items()])

    def clear(self) -> None:
        """Forget every run and the metadata (``--force-new``)."""
        with self._db:
            self._db.execute("DELETE FROM runs")
            self._db.execute("DELETE FROM transitions")
            self._db.execute("DELETE FROM observations")
            self._db.execute("DELETE FROM meta")

    # -- runs -----------------------------------------------------------------------------

    def add_runs(self, cell: str, rows: Sequence[dict[str, Any]]) -> None:
        """Insert one task's runs in a single transaction (all or nothing).

        A row's ``extra`` (a dict) is stored as JSON; its ``transitions`` (optional, a list of
        ``(s, a, s2, n)``) go to the ``transitions`` table, its ``observations`` (optional, a
        list of ``(s, o, n)``: the observation made in each state) to the ``observations`` table.
        """
        columns = ("cell", "run", *RUN_COLUMNS)
        values = []
        counts = []
        seen = []
        for r in rows:
            run = int(r["run"])
            extra = r.get("extra")
            values.append((cell, run, *(r.get(c) for c in RUN_COLUMNS[:-1]),
                           None if extra is None else json.dumps(extra, sort_keys=True,
                                                                 allow_nan=False)))
            counts.extend((cell, run, int(s), int(a), int(s2), int(n))
                          for s, a, s2, n in r.get("transitions") or ())
            seen.extend((cell, run, int(s), int(o), int(n))
                        for s, o, n in r.get("observations") or ())
        placeholders = ", ".join("?" for _ in columns)
        with self._db:
            self._db.executemany(
                f"INSERT INTO runs ({', '.join(columns)}) VALUES ({placeholders})", values)
            self._db.executemany(
                "INSERT INTO transitions (cell, run, s, a, s2, n) VALUES (?, ?, ?, ?, ?, ?)",
                counts)
            self._db.executemany(
                "INSERT INTO observations (cell, run, s, o, n) VALUES (?, ?, ?, ?, ?)", seen)

    def remove_runs(self, cell: str, runs: Sequence[int]) -> None:
        """Delete these runs of ``cell`` (and their transitions) in one transaction, so that a
        resumed job can evaluate them again (the robustness sweep retries models that raised)."""
        keys = [(cell, int(r)) for r in runs]
        with self._db:
            self._db.executemany("DELETE FROM transitions WHERE cell = ? AND run = ?", keys)
            self._db.executemany("DELETE FROM observations WHERE cell = ? AND run = ?", keys)
            self._db.executemany("DELETE FROM runs WHERE cell = ? AND run = ?", keys)

    def done_runs(self) -> set[tuple[str, int]]:
        """The (cell, run) pairs already stored."""
        return set(self._db.execute("SELECT cell, run FROM runs").fetchall())

    def rows(self, where: str = "", params: Iterable[Any] = ()) -> list[dict[str, Any]]:
        """Every stored run as a dict, ordered by cell and run."""
        cur = self._db.execute(
            f"SELECT cell, run, {', '.join(RUN_COLUMNS)} FROM runs {where} ORDER BY cell, run",
            tuple(params))
        names = [d[0] for d in cur.description]
        out = [dict(zip(names, row, strict=True)) for row in cur.fetchall()]
        for row in out:
            if row["extra"] is not None:
                try:
                    row["extra"] = json.loads(row["extra"])
                except ValueError as exc:
                    raise StoreError(f"{self.path}: run {row['cell']}#{row['run']} has corrupt "
                                     f"details ({exc})") from None
        return out

    def transitions(self) -> list[tuple[str, int, int, int, int, int]]:
        """Every stored ``(cell, run, s, a, s2, n)``, ordered."""
        return self._db.execute("SELECT cell, run, s, a, s2, n FROM transitions "
                                "ORDER BY cell, run, s, a, s2").fetchall()

    def transition_counts(self, n_states: int, n_actions: int, *, policy: str | None = None,
                          battery: str | None = None, p_obs: float | None = None) -> np.ndarray:
        """Counts ``N[a, s, s2]`` summed over the stored runs (status ``ok``), optionally of one
        policy, battery health or P_o only."""
        where, params = ["r.status = 'ok'"], []
        for column, value in (("policy", policy), ("battery", battery), ("p_obs", p_obs)):
            if value is not None:
                where.append(f"r.{column} = ?")
                params.append(value)
        counts = np.zeros((n_actions, n_states, n_states), dtype=np.int64)
        cur = self._db.execute(
            "SELECT t.a, t.s, t.s2, SUM(t.n) FROM transitions t JOIN runs r "
            "ON r.cell = t.cell AND r.run = t.run WHERE " + " AND ".join(where)
            + " GROUP BY t.a, t.s, t.s2", params)
        for a, s, s2, n in cur:
            counts[a, s, s2] = n
        return counts

    def observation_counts(self, n_states: int, n_observations: int, *,
                           policy: str | None = None, battery: str | None = None,
                           p_obs: float | None = None) -> np.ndarray:
        """Counts ``C[s, o]`` of the observations made in each state, summed over the stored
        runs (status ``ok``), optionally of one policy, battery health or P_o only."""
        where, params = ["r.status = 'ok'"], []
        for column, value in (("policy", policy), ("battery", battery), ("p_obs", p_obs)):
            if value is not None:
                where.append(f"r.{column} = ?")
                params.append(value)
        counts = np.zeros((n_states, n_observations), dtype=np.int64)
        cur = self._db.execute(
            "SELECT t.s, t.o, SUM(t.n) FROM observations t JOIN runs r "
            "ON r.cell = t.cell AND r.run = t.run WHERE " + " AND ".join(where)
            + " GROUP BY t.s, t.o", params)
        for s, o, n in cur:
            counts[s, o] = n
        return counts

    def counts(self) -> dict[str, dict[str, int]]:
        """Per cell: runs stored, and how many of them raised."""
        out = {}
        for cell, n, errors in self._db.execute(
                "SELECT cell, COUNT(*), SUM(status = 'error') FROM runs GROUP BY cell"):
            out[cell] = {"runs": n, "errors": int(errors or 0)}
        return out


class StoreError(UascmaError):
    """A campaign folder's result store is missing, corrupt or not a campaign's."""


def open_existing(folder: str | Path) -> ResultStore:
    """Open a campaign folder that must already hold a store."""
    if not Path(folder).is_dir():
        raise StoreError(f"{folder}: not a campaign folder (no such folder)")
    if not (Path(folder) / ResultStore.FILE).exists():
        raise StoreError(f"{folder}: not a campaign folder (no {ResultStore.FILE})")
    return ResultStore(folder)
