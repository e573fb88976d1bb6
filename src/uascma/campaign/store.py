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

Each run carries both readings of a safe flight (:mod:`uascma.readings`): ``safe``, the paper's
"terminate action avoided, landing successful", and ``no_failure``, the run did not fail (a
Terminate is not a failure). A store written before the two were stored apart (schema version
below :data:`SCHEMA_VERSION`, no ``no_failure`` column) held the second under the name ``safe``:
the writer migrates it when it opens it (one transaction: ``no_failure`` = the old ``safe``,
``safe`` = the old ``safe`` and not ``terminated``); a reader derives the same values without
writing (a temporary view over the stored table).

Nothing read is taken on trust: every open checks the file's integrity (``PRAGMA quick_check``),
and the readers (:func:`open_existing`, read-only: a folder the reader cannot write is read as an
immutable snapshot when no run holds its lock) check every row's columns and, for a campaign,
the rows against its spec (:meth:`ResultStore.check_rows`), so that a damaged or hand-edited
store is one error naming the culprit rather than a wrong table (docs/campaigns.md, "Hostile
conditions").
"""

from __future__ import annotations

import bisect
import contextlib
import json
import logging
import os
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uascma.campaign.spec import SIMULATORS, CampaignSpec, parse_spec
from uascma.errors import ConfigError, UascmaError

logger = logging.getLogger(__name__)

#: Per-run columns, in table order (after ``cell`` and ``run``).
RUN_COLUMNS: tuple[str, ...] = (
    "policy", "p_obs", "battery", "status", "completed_original", "landed_emergency",
    "terminated", "failed", "safe", "no_failure", "steps", "reward", "p_minmax", "error", "extra",
)

#: Each table's columns as :meth:`ResultStore.iter_table` returns them, and its key (the order).
TABLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "runs": ("cell", "run", *RUN_COLUMNS),
    "transitions": ("cell", "run", "s", "a", "s2", "n"),
    "observations": ("cell", "run", "s", "o", "n"),
}
TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "runs": ("cell", "run"),
    "transitions": ("cell", "run", "s", "a", "s2"),
    "observations": ("cell", "run", "s", "o"),
}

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
    safe INTEGER,                  -- the paper's reading: no_failure and not terminated
    no_failure INTEGER,            -- the run did not end in FL (a Terminate is not a failure)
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
    n INTEGER NOT NULL,            -- how many times (estimated-mode hifi flights)
    PRIMARY KEY (cell, run, s, o)
);
"""


#: Statuses a stored run may have: it finished (``ok``) or raised (``error``, with its traceback).
STATUSES: tuple[str, ...] = ("ok", "error")

#: Outcome flags (0 or 1) of a run.
FLAG_COLUMNS: tuple[str, ...] = ("completed_original", "landed_emergency", "terminated",
                                 "failed", "safe", "no_failure")

#: The store's schema version (SQLite's ``user_version``): 2 stores both readings of a safe
#: flight (``safe`` and ``no_failure``); a store below it (0: written before the version was
#: recorded) is migrated on open (:meth:`ResultStore._migrate`).
SCHEMA_VERSION = 2

#: The readings of an old store's runs (``safe`` there meant no failure): the columns of the
#: ``runs`` table as this version stores them, as SQL over the old table.
_OLD_RUN_COLUMNS: dict[str, str] = {
    "safe": "CASE WHEN safe IS NULL OR terminated IS NULL THEN NULL "
            "ELSE (safe = 1 AND terminated = 0) END",
    "no_failure": "safe",
}

#: What every stored value must be, as an SQL condition per column (true for a sound row); a
#: read checks them all in one pass (:meth:`ResultStore.check_rows`) and names the first
#: damaged value. A campaign's ``ok`` runs must moreover carry every outcome column
#: (:data:`OUTCOME_COLUMNS`).
_COLUMN_RULES: tuple[tuple[str, str, str], ...] = (
    ("run", "typeof(run) = 'integer' AND run >= 0", "a whole number >= 0"),
    ("policy", "typeof(policy) = 'text'", "text"),
    ("p_obs", "typeof(p_obs) IN ('real', 'integer') AND p_obs >= 0 AND p_obs <= 1",
     "a real in [0, 1]"),
    ("battery", "typeof(battery) = 'text'", "text"),
    ("status", "status IN ('ok', 'error')", "one of " + ", ".join(STATUSES)),
    *((c, f"{c} IS NULL OR (typeof({c}) = 'integer' AND {c} IN (0, 1))", "0 or 1")
      for c in FLAG_COLUMNS),
    ("steps", "steps IS NULL OR (typeof(steps) = 'integer' AND steps >= 0)",
     "a whole number >= 0"),
    ("reward", "reward IS NULL OR (typeof(reward) IN ('real', 'integer') "
     "AND reward > -9e999 AND reward < 9e999)", "a finite real"),
    ("p_minmax", "p_minmax IS NULL OR (typeof(p_minmax) IN ('real', 'integer') "
     "AND p_minmax >= 0 AND p_minmax <= 1)", "a real in [0, 1]"),
    ("safe", "safe IS NULL OR no_failure IS NULL OR terminated IS NULL "
     "OR safe = (no_failure = 1 AND terminated = 0)",
     "no_failure and not terminated (the paper's reading)"),
    ("error", "error IS NULL OR typeof(error) = 'text'", "text"),
    ("extra", "extra IS NULL OR typeof(extra) = 'text'", "JSON text"),
)

#: The columns every ``ok`` run of a campaign (a ``tmat`` or ``hifi`` spec) carries.
OUTCOME_COLUMNS: tuple[str, ...] = (*FLAG_COLUMNS, "steps", "reward", "p_minmax")


class ResultStore:
    """The runs of one campaign, in ``DIR/results.sqlite``.

    ``readonly``: open an existing store for reading only (SQLite's ``mode=ro``; a folder the
    reader cannot write, where SQLite cannot create the write-ahead log's index, is read as an
    immutable snapshot when no run holds the folder's lock, with a notice on stderr). The
    writer creates the folder and the store. Either checks the file's integrity first
    (``PRAGMA quick_check``): a damaged store is one :class:`StoreError` and is left as it is,
    unless the writer is told to ``discard_damaged`` it (``--force-new``).
    """

    FILE = "results.sqlite"

    def __init__(self, folder: str | Path, *, readonly: bool = False,
                 discard_damaged: bool = False):
        self.folder = Path(folder)
        self.path = self.folder / self.FILE
        self.readonly = readonly
        #: how the store was opened when that is worth saying (a read-only snapshot), or None
        self.notice: str | None = None
        if readonly:
            self._db = self._connect_readonly()
            self._check_integrity()
            self._read_old_schema()
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and not self.path.is_file():
            raise StoreError(f"{self.path}: is not a file (a campaign's result store is)")
        existed = self.path.exists() and self.path.stat().st_size > 0
        self._db = self._connect(self.path)
        if existed:
            try:
                self._check_integrity()
            except StoreError:
                if not discard_damaged:
                    raise
                self._db.close()
                for suffix in ("", "-wal", "-shm"):
                    Path(f"{self.path}{suffix}").unlink(missing_ok=True)
                self._db = self._connect(self.path)
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
            self._migrate()
        except sqlite3.Error as exc:
            self._db.close()
            raise StoreError(f"{self.path}: not a usable campaign result store ({exc}); move it "
                             "away or use another --out folder") from None

    def _schema_version(self) -> int:
        """The stored schema version; a :class:`StoreError` for one newer than this version
        reads (the store was written by a later uascma)."""
        version = int(self._db.execute("PRAGMA main.user_version").fetchone()[0])
        if version > SCHEMA_VERSION:
            self._db.close()
            raise StoreError(f"{self.path}: written with store schema version {version}, newer "
                             f"than this uascma reads ({SCHEMA_VERSION}); use the uascma that "
                             "wrote it")
        return version

    def _run_columns(self) -> set[str]:
        return {row[1] for row in self._db.execute("PRAGMA main.table_info(runs)")}

    def _migrate(self) -> None:
        """Bring an older store to :data:`SCHEMA_VERSION` in one transaction (all or nothing):
        the ``extra`` column of a store written before runs had details, and the two readings
        of a safe flight of a store that held only ``safe`` meaning "no failure"
        (``no_failure`` = the old ``safe``, ``safe`` = the old ``safe`` and not
        ``terminated``)."""
        version = self._schema_version()
        columns = self._run_columns()
        if version == SCHEMA_VERSION and "no_failure" in columns:
            return
        self._db.execute("BEGIN IMMEDIATE")
        try:
            if "extra" not in columns:  # a store written before runs had details
                self._db.execute("ALTER TABLE runs ADD COLUMN extra TEXT")
            if "no_failure" not in columns:
                self._db.execute("ALTER TABLE runs ADD COLUMN no_failure INTEGER")
                self._db.execute(f"UPDATE runs SET no_failure = {_OLD_RUN_COLUMNS['no_failure']}, "
                                 f"safe = {_OLD_RUN_COLUMNS['safe']}")
            self._db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            self._db.commit()
        except BaseException:
            self._db.rollback()
            raise

    def _read_old_schema(self) -> None:
        """Read a store of an older schema as this version stores it, without writing: a
        temporary view named ``runs`` (which every query then reads before the stored table)
        derives the columns the old store lacks (:meth:`_migrate` writes the same values)."""
        try:
            version = self._schema_version()
            columns = self._run_columns()
            if not columns or (version == SCHEMA_VERSION and "no_failure" in columns):
                return
            derived = dict(_OLD_RUN_COLUMNS) if "no_failure" not in columns else {}
            if "extra" not in columns:
                derived["extra"] = "NULL"
            select = ", ".join(f"{derived[c]} AS {c}" if c in derived else c
                               for c in ("cell", "run", *RUN_COLUMNS))
            self._db.execute(f"CREATE TEMP VIEW runs AS SELECT {select} FROM main.runs")
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise self._damaged(exc) from None

    def _connect(self, target: str | Path, *, uri: bool = False) -> sqlite3.Connection:
        try:
            return sqlite3.connect(target, timeout=30.0, uri=uri)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the result store: {exc}") from None

    def _connect_readonly(self) -> sqlite3.Connection:
        if not self.path.is_file():
            raise StoreError(f"{self.path}: no result store here (not a file)")
        if not os.access(self.path, os.R_OK):
            raise StoreError(f"{self.path}: cannot read the result store (permission denied)")
        uri = self.path.resolve().as_uri()
        db = self._connect(f"{uri}?mode=ro", uri=True)
        try:
            db.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            return db
        except sqlite3.DatabaseError as exc:
            db.close()
            if os.access(self.folder, os.W_OK):  # not the folder's fault: damage, or no access
                raise self._damaged(exc) from None
        # SQLite cannot create the write-ahead log's index beside a store in a folder it may
        # not write: read the file as it is, provided no run is writing it
        from uascma.lock import held_elsewhere

        if held_elsewhere(self.folder):
            raise StoreError(f"{self.path}: cannot be read from here: its folder is not "
                             "writable and a campaign run is writing the store; read it when "
                             "the run has finished")
        wal = Path(f"{self.path}-wal")
        unread = wal.stat().st_size if wal.is_file() else 0
        self.notice = (f"{self.folder} is not writable: {self.FILE} read as an immutable "
                       "snapshot" + (f" (its write-ahead log, {unread:,} bytes of the last "
                                     "transactions, is not read)" if unread else ""))
        _notify(self.notice)
        return self._connect(f"{uri}?immutable=1", uri=True)

    def _damaged(self, exc: BaseException | str) -> StoreError:
        return StoreError(f"{self.path}: the result store is damaged ({exc}); nothing was "
                          "changed: restore it from a copy, or start the campaign again with "
                          "--force-new (which discards it)")

    def _check_integrity(self) -> None:
        """``PRAGMA quick_check`` (the file's structure, without the cost of matching every
        index to its table): :class:`StoreError` naming the file if it is damaged."""
        try:
            found = [row[0] for row in self._db.execute("PRAGMA quick_check(5)")]
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise self._damaged(exc) from None
        if found != ["ok"]:
            self._db.close()
            raise self._damaged("; ".join(str(f) for f in found))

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

    def meta_mismatches(self, expected: dict[str, Any]) -> list[str]:
        """The keys of ``expected`` whose stored value differs (a key stored by no run counts
        as ``None``): what a resume compares, key by key, before it adds runs."""
        meta = self.meta()
        return [key for key, value in expected.items() if meta.get(key) != value]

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

    def add_runs(self, cell: str, rows: Sequence[dict[str, Any]], *,
                 replace: range | None = None) -> None:
        """Insert one task's runs in a single transaction (all or nothing).

        ``replace``: first delete the cell's runs in this range (and their transitions and
        observations), in the same transaction: a task found partly stored is written again
        whole.

        A row's ``extra`` (a dict) is stored as JSON; its ``transitions`` (optional, a list of
        ``(s, a, s2, n)``) go to the ``transitions`` table, its ``observations`` (optional, a
        list of ``(s, o, n)``: the observation made in each state) to the ``observations`` table.
        """
        columns = ("cell", "run", *RUN_COLUMNS)
        values: list[tuple[Any, ...]] = []
        counts: list[tuple[Any, ...]] = []
        seen: list[tuple[Any, ...]] = []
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
            if replace is not None:
                for table in ("transitions", "observations", "runs"):
                    self._db.execute(f"DELETE FROM {table} WHERE cell = ? AND run >= ? "
                                     "AND run < ?", (cell, replace.start, replace.stop))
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

    def check_rows(self, *, runs_per_cell: int | None = None,
                   cells: dict[str, tuple[str, float, str]] | None = None) -> None:
        """Refuse stored rows a hand edit or damage made wrong, naming the first one (cell,
        run, column, value) in one :class:`StoreError`.

        Always: every column's type and range (:data:`_COLUMN_RULES`). With ``runs_per_cell``
        (a campaign): run indices below it, no more runs per cell than that, no run twice, and
        every ``ok`` run carrying its outcome (:data:`OUTCOME_COLUMNS`). With ``cells`` (the
        campaign's cells, each ``(policy, p_obs, battery)``): no cell outside the spec, and each
        row's policy, P_o and battery those of its cell.
        """
        rules = list(_COLUMN_RULES)
        if runs_per_cell is not None:
            rules.insert(1, ("run", f"run < {int(runs_per_cell)}",
                             f"a run index below the spec's runs_per_cell {runs_per_cell}"))
            rules += [(c, f"status != 'ok' OR {c} IS NOT NULL", "present in a run that ended "
                       "'ok'") for c in OUTCOME_COLUMNS]
        cases = " ".join(f"WHEN NOT coalesce(({cond}), 0) THEN {i}"
                         for i, (_, cond, _) in enumerate(rules))
        try:
            bad = self._db.execute(f"SELECT cell, run, CASE {cases} END AS rule FROM runs "
                                   "WHERE rule IS NOT NULL LIMIT 1").fetchone()
            if bad is not None:
                column, _, expected = rules[bad[2]]
                value = self._db.execute(f"SELECT {column} FROM runs WHERE cell IS ? AND "
                                         "run IS ?", bad[:2]).fetchone()[0]
                raise StoreError(f"{self.path}: damaged row: cell {bad[0]!r}, run {bad[1]!r}, "
                                 f"column {column} = {_shown(value)} (expected {expected}); "
                                 "restore the store from a copy, or start the campaign again "
                                 "with --force-new")
            if runs_per_cell is not None:
                self._check_counts(runs_per_cell)
            if cells is not None:
                self._check_cells(cells)
        except sqlite3.DatabaseError as exc:
            raise self._damaged(exc) from None

    def _check_counts(self, runs_per_cell: int) -> None:
        twice = self._db.execute("SELECT cell, run, COUNT(*) FROM runs GROUP BY cell, run "
                                 "HAVING COUNT(*) > 1 LIMIT 1").fetchone()
        if twice is not None:
            raise StoreError(f"{self.path}: damaged store: cell {twice[0]!r} holds run "
                             f"{twice[1]} {twice[2]} times; restore the store from a copy, or "
                             "start the campaign again with --force-new")
        over = self._db.execute("SELECT cell, COUNT(*) FROM runs GROUP BY cell HAVING "
                                "COUNT(*) > ? LIMIT 1", (runs_per_cell,)).fetchone()
        if over is not None:
            raise StoreError(f"{self.path}: damaged store: cell {over[0]!r} holds {over[1]} "
                             f"runs, more than the spec's runs_per_cell {runs_per_cell}; "
                             "restore the store from a copy, or start the campaign again with "
                             "--force-new")

    def _check_cells(self, cells: dict[str, tuple[str, float, str]]) -> None:
        for cell, policy, p_obs, battery in self._db.execute(
                "SELECT DISTINCT cell, policy, p_obs, battery FROM runs"):
            if cell not in cells:
                raise StoreError(f"{self.path}: damaged store: cell {cell!r} is not one of the "
                                 "campaign's (its spec's policies x p_obs x batteries); "
                                 "restore the store from a copy, or start the campaign again "
                                 "with --force-new")
            for column, value, want in zip(("policy", "p_obs", "battery"),
                                           (policy, p_obs, battery), cells[cell], strict=True):
                if value != want:
                    run = self._db.execute(f"SELECT run FROM runs WHERE cell = ? AND {column} "
                                           "IS NOT ? ORDER BY run LIMIT 1",
                                           (cell, want)).fetchone()[0]
                    raise StoreError(f"{self.path}: damaged row: cell {cell!r}, run {run}, "
                                     f"column {column} = {_shown(value)} (expected "
                                     f"{_shown(want)}, the cell's); restore the store from a "
                                     "copy, or start the campaign again with --force-new")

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

    #: the columns of :meth:`outcomes`, in order
    OUTCOMES: tuple[str, ...] = ("run", "completed_original", "safe", "no_failure", "reward",
                                 "terminated")

    def outcomes(self, cell: str) -> np.ndarray:
        """A cell's finished runs one by one, as an ``(n, 6)`` float array of the columns
        :data:`OUTCOMES`: run index, completed (0/1), safe (0/1, the paper's reading), no
        failure (0/1), reward and terminated (0/1), ordered by run (what the paired tests of
        the claims ledger read)."""
        rows = self._db.execute(
            f"SELECT {', '.join(self.OUTCOMES)} FROM runs WHERE cell = ? AND status = 'ok' "
            "ORDER BY run", (cell,)).fetchall()
        return np.array(rows, dtype=float).reshape(-1, len(self.OUTCOMES))

    @contextlib.contextmanager
    def snapshot(self) -> Iterator[None]:
        """Read inside one transaction: every query in the block sees the store as it was when
        the block's first query ran, while a campaign run may go on writing (WAL)."""
        self._db.execute("BEGIN")
        try:
            yield
        finally:
            self._db.rollback()

    def run_ranges(self) -> dict[str, list[tuple[int, int]]]:
        """Per cell, the stored run indices as ascending half-open ranges ``(lo, hi)`` of
        consecutive runs (one query; a complete cell is one range)."""
        out: dict[str, list[tuple[int, int]]] = {}
        for cell, lo, hi in self._db.execute(
                "SELECT cell, MIN(run), MAX(run) + 1 FROM (SELECT cell, run, run - ROW_NUMBER() "
                "OVER (PARTITION BY cell ORDER BY run) AS island FROM runs) "
                "GROUP BY cell, island ORDER BY cell, MIN(run)"):
            out.setdefault(cell, []).append((lo, hi))
        return out

    def iter_table(self, table: str, cell: str, runs: range, *, batch: int = 65536
                   ) -> Iterator[list[tuple[Any, ...]]]:
        """The rows of one cell's runs in ``runs`` from ``table`` (``runs``, ``transitions`` or
        ``observations``), in :data:`TABLE_COLUMNS` order (``extra`` as its stored JSON text),
        ordered, ``batch`` rows at a time: memory bounded whatever the cell's size."""
        columns = TABLE_COLUMNS[table]
        cur = self._db.execute(
            f"SELECT {', '.join(columns)} FROM {table} WHERE cell = ? AND run >= ? AND run < ? "
            f"ORDER BY {', '.join(TABLE_KEYS[table])}", (cell, runs.start, runs.stop))
        while True:
            rows = cur.fetchmany(batch)
            if not rows:
                return
            yield rows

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


def _shown(value: Any) -> str:
    """A stored value as an error shows it (NULL, a number, text cut to 40 characters)."""
    if value is None:
        return "NULL"
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:40] + "...")
    if isinstance(value, bytes):
        return f"a blob of {len(value)} bytes"
    return repr(value)


def _notify(line: str) -> None:
    """A notice: an info record (the command line prints it on stderr)."""
    logger.info("%s", line)


def open_existing(folder: str | Path) -> ResultStore:
    """Open a folder that must already hold a store, for reading only.

    The file's integrity is checked, and its rows (:meth:`ResultStore.check_rows`; a
    campaign's against its stored spec): a damaged or hand-edited store is one
    :class:`StoreError`, before anything is computed from it.
    """
    if not Path(folder).is_dir():
        raise StoreError(f"{folder}: not a campaign folder (no such folder)")
    if not (Path(folder) / ResultStore.FILE).exists():
        raise StoreError(f"{folder}: not a campaign folder (no {ResultStore.FILE})")
    store = ResultStore(folder, readonly=True)
    try:
        spec = campaign_spec_of(store.meta())
        if spec is None:
            store.check_rows()
        else:
            store.check_rows(runs_per_cell=spec.runs_per_cell, cells=spec_cells(spec))
    except BaseException:
        store.close()
        raise
    return store


def runs_within(ranges: Sequence[tuple[int, int]], runs: range) -> int:
    """How many of ``runs`` the ascending, disjoint half-open ``ranges`` (a cell's
    :meth:`ResultStore.run_ranges`) hold."""
    i = bisect.bisect_right(ranges, runs.start, key=lambda r: r[1])
    count = 0
    while i < len(ranges) and ranges[i][0] < runs.stop:
        lo, hi = ranges[i]
        count += min(hi, runs.stop) - max(lo, runs.start)
        i += 1
    return count


def cell_name(policy: str, p_obs: float, battery: str) -> str:
    """A cell's name in the store: ``policy|p_obs|battery``."""
    return f"{policy}|{p_obs:g}|{battery}"


def campaign_spec_of(meta: dict[str, Any]) -> CampaignSpec | None:
    """The campaign spec a store's metadata holds (None for another job's store, such as the
    robustness sweep's, or a spec that is not a whole campaign spec: the rows are then checked
    without it, and a command that needs the spec says what is wrong with it)."""
    data = meta.get("spec")
    if meta.get("kind") is not None or not isinstance(data, dict) \
            or data.get("simulator") not in SIMULATORS:
        return None
    try:
        return parse_spec(data)
    except ConfigError:
        return None


def spec_cells(spec: CampaignSpec) -> dict[str, tuple[str, float, str]]:
    """The campaign's cells by name (``policy|p_obs|battery``, as the runner names them), each
    ``(policy, p_obs, battery)``."""
    return {cell_name(policy, p, battery): (policy, p, battery)
            for battery in spec.batteries for p in spec.p_obs for policy in spec.policies}
