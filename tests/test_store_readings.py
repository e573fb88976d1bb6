"""Both readings of a safe flight in the campaign store: a store of the schema before them (its
``safe`` column meant "no failure") is migrated by the writer and derived, unchanged, by a
reader; every stored row keeps ``safe == no_failure and not terminated``."""

from __future__ import annotations

import hashlib
import sqlite3

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uascma.campaign.store import SCHEMA_VERSION, ResultStore, StoreError, open_existing
from uascma.campaign.summary import cell_summaries
from uascma.claims.table import CellTable
from uascma.readings import outcomes

#: the runs table as stores were written before ``no_failure`` (schema version 0)
OLD_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    cell TEXT NOT NULL, run INTEGER NOT NULL, policy TEXT NOT NULL, p_obs REAL NOT NULL,
    battery TEXT NOT NULL, status TEXT NOT NULL, completed_original INTEGER,
    landed_emergency INTEGER, terminated INTEGER, failed INTEGER, safe INTEGER, steps INTEGER,
    reward REAL, p_minmax REAL, error TEXT, extra TEXT, PRIMARY KEY (cell, run));
CREATE TABLE transitions (cell TEXT NOT NULL, run INTEGER NOT NULL, s INTEGER NOT NULL,
    a INTEGER NOT NULL, s2 INTEGER NOT NULL, n INTEGER NOT NULL, PRIMARY KEY (cell, run, s, a, s2));
CREATE TABLE observations (cell TEXT NOT NULL, run INTEGER NOT NULL, s INTEGER NOT NULL,
    o INTEGER NOT NULL, n INTEGER NOT NULL, PRIMARY KEY (cell, run, s, o));
"""

#: (completed, landed, terminated, failed) of the old rows: every end of a run, and one still
#: flying at the step limit
ENDS = [(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1), (0, 0, 0, 0)]


def old_store(folder, ends=ENDS) -> list[tuple[int, int, int]]:
    """An old-format store (by SQL) of one cell's runs with the ``ends`` and one run that
    raised; returns each ok run's (run, old safe, terminated)."""
    folder.mkdir()
    db = sqlite3.connect(folder / ResultStore.FILE)
    db.executescript(OLD_SCHEMA)
    rows = []
    for i, (c, land, term, fail) in enumerate(ends):
        db.execute("INSERT INTO runs VALUES ('noop|0.9|P', ?, 'noop', 0.9, 'P', 'ok', ?, ?, ?, "
                   "?, ?, 10, 1.5, 0.9, NULL, NULL)", (i, c, land, term, fail, int(not fail)))
        rows.append((i, int(not fail), term))
    db.execute("INSERT INTO runs (cell, run, policy, p_obs, battery, status, error) VALUES "
               "('noop|0.9|P', ?, 'noop', 0.9, 'P', 'error', 'Traceback ...')", (len(ends),))
    db.commit()
    db.close()
    return rows


def _digest(folder) -> str:
    return hashlib.sha256((folder / ResultStore.FILE).read_bytes()).hexdigest()


def _schema(folder) -> tuple[int, set[str]]:
    db = sqlite3.connect(f"file:{folder / ResultStore.FILE}?mode=ro", uri=True)
    try:
        version = db.execute("PRAGMA user_version").fetchone()[0]
        return version, {r[1] for r in db.execute("PRAGMA table_info(runs)")}
    finally:
        db.close()


def _expected(old: list[tuple[int, int, int]]) -> dict[int, tuple[int, int]]:
    """Per run: (safe, no_failure) the migration gives an old row."""
    return {run: (int(safe and not term), safe) for run, safe, term in old}


def test_a_reader_derives_both_readings_of_an_old_store_without_writing(tmp_path):
    folder = tmp_path / "old"
    old = old_store(folder)
    before = _digest(folder)
    with open_existing(folder) as store:
        rows = [r for r in store.rows() if r["status"] == "ok"]
        got = {r["run"]: (r["safe"], r["no_failure"]) for r in rows}
        a = dict(zip(store.OUTCOMES, store.outcomes("noop|0.9|P").T, strict=True))
        summary, = cell_summaries(store)
        table = CellTable.from_store(store)
    assert got == _expected(old)
    # the terminated run: no failure, not safe in the paper's reading
    assert got[2] == (0, 1)
    assert list(a["safe"]) == [1, 1, 0, 0, 1] and list(a["no_failure"]) == [1, 1, 1, 0, 1]
    assert summary["safe_rate"] == pytest.approx(3 / 5)
    assert summary["no_failure_rate"] == pytest.approx(4 / 5)
    cell = table.get("noop", 0.9, "P")
    assert (cell.safe, cell.no_failure) == (3, 4)
    assert table.under("no_failure").get("noop", 0.9, "P").safety.value == pytest.approx(0.8)
    # nothing written: the file, its version and its columns as they were
    assert _digest(folder) == before
    assert _schema(folder) == (0, {"cell", "run", "policy", "p_obs", "battery", "status",
                                   "completed_original", "landed_emergency", "terminated",
                                   "failed", "safe", "steps", "reward", "p_minmax", "error",
                                   "extra"})


def test_the_writer_migrates_an_old_store_once(tmp_path):
    folder = tmp_path / "old"
    old = old_store(folder)
    with open_existing(folder) as store:
        derived = store.rows()
    with ResultStore(folder) as store:
        migrated = store.rows()
    version, columns = _schema(folder)
    assert version == SCHEMA_VERSION and "no_failure" in columns
    assert migrated == derived
    assert {r["run"]: (r["safe"], r["no_failure"]) for r in migrated
            if r["status"] == "ok"} == _expected(old)
    error_run = [r for r in migrated if r["status"] == "error"]
    assert error_run and error_run[0]["safe"] is None and error_run[0]["no_failure"] is None
    # opening again changes nothing (the old "safe" is not read as "no failure" twice)
    before = _digest(folder)
    with ResultStore(folder) as store:
        assert store.rows() == migrated
    with open_existing(folder) as store:
        assert store.rows() == migrated
    assert _digest(folder) == before


def test_a_failed_migration_leaves_the_old_store_as_it_was(tmp_path, monkeypatch):
    import uascma.campaign.store as store_module

    folder = tmp_path / "old"
    old_store(folder)
    # a migration that breaks after its first statement: the transaction is rolled back whole
    monkeypatch.setitem(store_module._OLD_RUN_COLUMNS, "safe", "no_such_column")
    with pytest.raises(StoreError, match="not a usable campaign result store"):
        ResultStore(folder)
    assert _schema(folder)[0] == 0 and "no_failure" not in _schema(folder)[1]
    monkeypatch.undo()
    with ResultStore(folder) as store:
        assert len(store.rows()) == len(ENDS) + 1


def test_a_store_of_a_newer_schema_is_refused(tmp_path, capsys):
    from uascma.cli import main

    folder = tmp_path / "new"
    with ResultStore(folder):
        pass
    db = sqlite3.connect(folder / ResultStore.FILE)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.commit()
    db.close()
    for open_it in (ResultStore, open_existing):
        with pytest.raises(StoreError, match="newer than this uascma reads"):
            open_it(folder)
    assert main(["campaign", "status", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uascma: error: ") and "newer" in err and "Traceback" not in err


def test_a_row_breaking_the_readings_invariant_is_refused(tmp_path):
    folder = tmp_path / "c"
    with ResultStore(folder) as store:
        flags = outcomes(failed=False, terminated=True)
        store.add_runs("noop|0.9|P", [{"run": 0, "policy": "noop", "p_obs": 0.9, "battery": "P",
                                       "status": "ok", "completed_original": 0,
                                       "landed_emergency": 0, "terminated": 1, "failed": 0,
                                       **{k: int(v) for k, v in flags.items()}, "steps": 3,
                                       "reward": 0.0, "p_minmax": 1.0}])
    with open_existing(folder):
        pass
    db = sqlite3.connect(folder / ResultStore.FILE)
    db.execute("UPDATE runs SET safe = 1")  # a terminated flight is not safe: a hand edit
    db.commit()
    db.close()
    with pytest.raises(StoreError, match=r"column safe = 1 \(expected no_failure and not "
                                         r"terminated"):
        open_existing(folder)


#: one run's end: completed, landed at an emergency site, terminated, failed, or still flying
END = st.sampled_from(ENDS)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ends=st.lists(END, min_size=1, max_size=30), old=st.booleans())
def test_stored_rows_keep_safe_equal_to_no_failure_and_not_terminated(tmp_path_factory, ends,
                                                                      old):
    folder = tmp_path_factory.mktemp("prop") / "c"
    if old:  # an old store, read and then migrated
        old_store(folder, ends)
        with open_existing(folder) as store:
            readings = [store.rows()]
        with ResultStore(folder) as store:
            readings.append(store.rows())
    else:  # a store written now, each row's flags from uascma.readings
        with ResultStore(folder) as store:
            store.add_runs("noop|0.9|P", [
                {"run": i, "policy": "noop", "p_obs": 0.9, "battery": "P", "status": "ok",
                 "completed_original": c, "landed_emergency": land, "terminated": term,
                 "failed": fail, **{k: int(v) for k, v in
                                    outcomes(failed=fail, terminated=term).items()},
                 "steps": 1, "reward": 0.0, "p_minmax": 1.0}
                for i, (c, land, term, fail) in enumerate(ends)])
        with open_existing(folder) as store:
            readings = [store.rows()]
    for rows in readings:
        ok = [r for r in rows if r["status"] == "ok"]
        assert len(ok) == len(ends)
        for r, (_, _, term, fail) in zip(ok, ends, strict=True):
            assert r["no_failure"] == int(not fail)
            assert r["safe"] == int(r["no_failure"] and not r["terminated"])
            assert r["terminated"] == term
        safe = np.array([r["safe"] for r in ok])
        assert safe.sum() == sum(not f and not t for _, _, t, f in ends)
