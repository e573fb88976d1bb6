"""``uascma campaign export``: the store's rows as Parquet, read back unchanged by pandas, polars
and DuckDB; incremental through its manifest; a changed store refused; a killed export leaving
no half-written part; bad input one error line; the scale benchmark's quick run."""

from __future__ import annotations

import json
import os
import re
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pd = pytest.importorskip("pandas")
pl = pytest.importorskip("polars")
duckdb = pytest.importorskip("duckdb")

from uascma.campaign.export import MANIFEST, SCHEMAS, TABLES  # noqa: E402
from uascma.campaign.store import TABLE_COLUMNS, ResultStore, open_existing  # noqa: E402
from uascma.cli import main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

TMAT_SPEC = """
name = "export-test"
simulator = "tmat"
policies = ["true-mdp", "noop"]
p_obs = [1.0, 0.8]
batteries = ["G"]
runs_per_cell = 30
master_seed = {seed}

[tmat]
steps = 30
runs_per_task = 10
"""

HIFI_SPEC = """
name = "export-hifi"
simulator = "hifi"
policies = ["true-mdp"]
p_obs = [0.9]
batteries = ["M"]
runs_per_cell = 2
master_seed = 11

[hifi]
wind_speed_m_s = [2.0, 8.0]
wind_from_deg = [0.0, 360.0]
medium_fades = ["capacity", "power"]
observation = "estimated"
runs_per_task = 1
"""


def run_campaign(tmp_path: Path, name: str = "camp", seed: int = 5,
                 spec_text: str = TMAT_SPEC) -> Path:
    spec = tmp_path / f"{name}.toml"
    spec.write_text(spec_text.format(seed=seed))
    folder = tmp_path / name
    assert main(["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"]) == 0
    return folder


def export(*args: str) -> int:
    return main(["campaign", "export", *map(str, args)])


def stored(folder: Path, table: str = "runs") -> list[tuple]:
    """The store's rows as SQLite holds them, ordered by their key."""
    db = sqlite3.connect(folder / "results.sqlite")
    try:
        key = {"runs": "cell, run", "transitions": "cell, run, s, a, s2",
               "observations": "cell, run, s, o"}[table]
        return db.execute(f"SELECT {', '.join(TABLE_COLUMNS[table])} FROM {table} "
                          f"ORDER BY {key}").fetchall()
    finally:
        db.close()


def _clean(value):
    if value is None or (isinstance(value, float) and value != value):
        return None
    return value.item() if hasattr(value, "item") else value


def as_store_rows(records: list[tuple], table: str) -> list[tuple]:
    """Exported rows in the store's column order (the counts tables' files add the cell's
    policy, P_o and battery, which the store keeps in ``runs``)."""
    names = [f[0] for f in SCHEMAS[table]]
    idx = [names.index(c) for c in TABLE_COLUMNS[table]]
    return sorted(tuple(_clean(r[i]) for i in idx) for r in records)


def read_pandas(out: Path, table: str) -> list[tuple]:
    df = pd.read_parquet(out / table)
    return as_store_rows(list(df.itertuples(index=False, name=None)), table)


def read_polars(out: Path, table: str) -> list[tuple]:
    return as_store_rows(pl.read_parquet(out / table / "*.parquet").rows(), table)


def read_duckdb(out: Path, table: str) -> list[tuple]:
    return as_store_rows(duckdb.sql(f"SELECT * FROM read_parquet('{out / table}/*.parquet')")
                         .fetchall(), table)


def listing(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != ".lock"}


@pytest.fixture
def campaign(tmp_path) -> Path:
    return run_campaign(tmp_path)


def test_pandas_polars_and_duckdb_read_the_stores_runs_unchanged(campaign, capsys):
    assert export(campaign, "--format", "parquet") == 0
    out = campaign / "export"
    assert "export 1: 120 new runs of 4 cells" in capsys.readouterr().out
    want = sorted(stored(campaign))
    assert len(want) == 120
    assert read_pandas(out, "runs") == want
    assert read_polars(out, "runs") == want
    assert read_duckdb(out, "runs") == want
    # one file per cell, each with the schema's types
    parts = sorted(p.name for p in (out / "runs").iterdir())
    assert parts == ["e000001-noop-p0.8-G.parquet", "e000001-noop-p1-G.parquet",
                     "e000001-true-mdp-p0.8-G.parquet", "e000001-true-mdp-p1-G.parquet"]
    assert not (out / "transitions").exists()  # a tmat campaign stores no counts
    types = duckdb.sql(f"SELECT * FROM read_parquet('{out}/runs/*.parquet')").types
    assert [str(t) for t in types[:6]] == ["VARCHAR", "BIGINT", "VARCHAR", "DOUBLE", "VARCHAR",
                                           "VARCHAR"]
    # a cell is a filter on typed columns
    n = duckdb.sql(f"SELECT COUNT(*) FROM read_parquet('{out}/runs/*.parquet') WHERE "
                   "policy = 'noop' AND p_obs = 0.8 AND battery = 'G'").fetchall()[0][0]
    assert n == 30


def test_every_column_carries_its_unit_and_meaning_and_every_file_the_campaign(campaign):
    assert export(campaign) == 0
    with open_existing(campaign) as store:
        meta = store.campaign_meta()
    for part in (campaign / "export" / "runs").iterdir():
        schema = pq.read_schema(part)
        assert schema.names == [f[0] for f in SCHEMAS["runs"]]
        for name, kind, unit, doc in SCHEMAS["runs"]:
            field = schema.field(name)
            assert str(field.type) == kind.replace("float64", "double")
            assert field.metadata[b"unit"].decode() == unit
            assert field.metadata[b"description"].decode() == doc and doc
        kv = schema.metadata
        assert kv[b"uascma.table"] == b"runs"
        campaign_meta = json.loads(kv[b"uascma.campaign"])
        assert campaign_meta == meta
        assert campaign_meta["numerics"]["numba"] and campaign_meta["spec"]["name"] == \
            "export-test"
        info = json.loads(kv[b"uascma.part"])
        assert info["export"] == 1 and info["runs"] == [[0, 30]]
    assert [f[0] for f in SCHEMAS["runs"]] == list(TABLE_COLUMNS["runs"])


def test_a_resumed_campaign_exports_only_what_is_new(campaign, tmp_path, capsys):
    # the campaign as a killed run leaves it: two tasks not stored yet
    with ResultStore(campaign) as store:
        store.remove_runs("noop|0.8|G", range(10, 20))
        store.remove_runs("true-mdp|1|G", range(20, 30))
    out = tmp_path / "parquet"
    assert export(campaign, "--out", out) == 0
    assert "export 1: 100 new runs" in capsys.readouterr().out
    first = listing(out)
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["cells"]["noop|0.8|G"] == [[0, 10], [20, 30]]
    assert manifest["cells"]["true-mdp|1|G"] == [[0, 20]]

    assert main(["campaign", "run", str(tmp_path / "camp.toml"), "--out", str(campaign),
                 "--workers", "1"]) == 0
    capsys.readouterr()
    assert export(campaign, "--out", out) == 0
    assert "export 2: 20 new runs of 2 cells" in capsys.readouterr().out
    second = listing(out)
    new = sorted(set(second) - set(first))
    assert new == ["runs/e000002-noop-p0.8-G.parquet", "runs/e000002-true-mdp-p1-G.parquet"]
    assert all(second[k] == v for k, v in first.items() if k != MANIFEST)  # parts untouched
    runs = pq.read_table(out / new[0]).column("run").to_pylist()
    assert runs == list(range(10, 20))
    want = sorted(stored(campaign))
    assert read_pandas(out, "runs") == want and read_duckdb(out, "runs") == want  # none twice
    manifest = json.loads((out / MANIFEST).read_text())
    assert all(r == [[0, 30]] for r in manifest["cells"].values())
    assert [e["export"] for e in manifest["exports"]] == [1, 2]

    assert export(campaign, "--out", out) == 0
    assert "nothing new to export" in capsys.readouterr().out
    assert listing(out) == second  # nothing written, not even the manifest


def test_a_changed_store_is_refused_and_force_starts_over(tmp_path, cli_error, capsys):
    a = run_campaign(tmp_path, "a", seed=5)
    b = run_campaign(tmp_path, "b", seed=6)
    out = tmp_path / "out"
    assert export(a, "--out", out) == 0
    before = listing(out)
    capsys.readouterr()
    cli_error(["campaign", "export", str(b), "--out", str(out)],
              "holds an export of another campaign store (its spec_digest differ")
    assert listing(out) == before
    capsys.readouterr()
    assert export(b, "--out", out, "--force") == 0
    assert read_polars(out, "runs") == sorted(stored(b)) != sorted(stored(a))
    manifest = json.loads((out / MANIFEST).read_text())
    assert [e["export"] for e in manifest["exports"]] == [1]


def test_a_store_that_lost_exported_runs_is_refused(campaign, cli_error, capsys):
    assert export(campaign) == 0
    capsys.readouterr()
    with ResultStore(campaign) as store:
        store.remove_runs("noop|1|G", range(0, 10))
    cli_error(["campaign", "export", str(campaign)],
              "the export holds runs the store no longer has (cell 'noop|1|G', runs 0-9")
    assert export(campaign, "--force") == 0
    assert read_duckdb(campaign / "export", "runs") == sorted(stored(campaign))


_KILL_MID_PART = """
import os, signal, sys
import pyarrow.parquet as pq
from uascma.cli import main
calls = 0
original = pq.ParquetWriter.write_batch
def write_batch(self, *args, **kwargs):
    global calls
    calls += 1
    original(self, *args, **kwargs)
    if calls == 3:  # the third part has data but no footer yet
        os.kill(os.getpid(), signal.SIGKILL)
pq.ParquetWriter.write_batch = write_batch
sys.exit(main(sys.argv[1:]))
"""


def test_a_killed_export_leaves_no_half_written_part_and_the_next_one_completes(campaign,
                                                                                 capsys):
    out = campaign / "export"
    proc = subprocess.run([sys.executable, "-c", _KILL_MID_PART, "campaign", "export",
                           str(campaign)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == -9, proc.stderr
    names = sorted(p.name for p in (out / "runs").iterdir())
    finals = [n for n in names if n.endswith(".parquet")]
    assert len(finals) == 2 and len(names) == 3  # two complete parts, one hidden temporary
    assert re.fullmatch(r"\.e000001-.*\.parquet\..*\.tmp", (set(names) - set(finals)).pop())
    for name in finals:
        pq.read_table(out / "runs" / name)  # complete files
    assert not (out / MANIFEST).exists()
    # the readers see complete parts only: no error, no run twice
    partial = read_duckdb(out, "runs")
    assert len(partial) == 60 == len(set(partial)) and len(read_pandas(out, "runs")) == 60

    assert export(campaign) == 0
    captured = capsys.readouterr()
    assert "removed 3 files of an export that did not finish" in captured.err
    assert "export 1: 120 new runs" in captured.out
    assert read_polars(out, "runs") == sorted(stored(campaign))
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(
        f"e000001-{c}.parquet" for c in ("noop-p0.8-G", "noop-p1-G", "true-mdp-p0.8-G",
                                         "true-mdp-p1-G"))


def test_bad_input_is_one_error_line_and_writes_nothing(tmp_path, campaign, cli_error, capsys):
    capsys.readouterr()
    (tmp_path / "empty").mkdir()
    cli_error(["campaign", "export", str(tmp_path / "missing")], "not a campaign folder")
    cli_error(["campaign", "export", str(tmp_path / "empty")],
              "not a campaign folder (no results.sqlite)")
    assert not (tmp_path / "empty" / "export").exists()
    (tmp_path / "file").write_text("x")
    cli_error(["campaign", "export", str(campaign), "--out", str(tmp_path / "file")],
              "exists and is not a folder")
    cli_error(["campaign", "export", str(campaign), "--out", str(campaign)],
              "is the campaign folder itself")
    cli_error(["campaign", "export", str(campaign), "--format", "csv"], "invalid choice")
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    data = (campaign / "results.sqlite").read_bytes()
    (damaged / "results.sqlite").write_bytes(b"\xff" * 100 + data[100:])
    cli_error(["campaign", "export", str(damaged)], "the result store is damaged")
    assert not (damaged / "export").exists()
    # a hand-edited row is named before anything is written
    db = sqlite3.connect(campaign / "results.sqlite")
    with db:
        db.execute("INSERT INTO transitions VALUES ('noop|1|G', 3, 999, 0, 1, 2)")
    db.close()
    cli_error(["campaign", "export", str(campaign)],
              "damaged transitions row in cell 'noop|1|G': column s")
    assert not list((campaign / "export").glob("*/*.parquet"))
    # a folder holding files the export did not write is left alone
    other = tmp_path / "other"
    (other / "runs").mkdir(parents=True)
    (other / "runs" / "mine.parquet").write_text("x")
    with sqlite3.connect(campaign / "results.sqlite") as db:
        db.execute("DELETE FROM transitions")
    cli_error(["campaign", "export", str(campaign), "--out", str(other)],
              "not a file this export wrote")
    assert (other / "runs" / "mine.parquet").read_text() == "x"
    (other / "runs" / "mine.parquet").unlink()
    (other / MANIFEST).write_text("{")
    cli_error(["campaign", "export", str(campaign), "--out", str(other)],
              "not an export manifest this version reads")


def test_a_hifi_campaigns_runs_transitions_and_observations(tmp_path, uascma_cache,
                                                            monkeypatch):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    folder = run_campaign(tmp_path, "hifi", spec_text=HIFI_SPEC)
    assert export(folder) == 0
    out = folder / "export"
    for table in TABLES:
        want = sorted(stored(folder, table))
        assert want, table  # every table has rows in an estimated-mode campaign
        assert read_duckdb(out, table) == want
        assert read_pandas(out, table) == want
    extra = pl.read_parquet(out / "runs" / "*.parquet").sort("run")["extra"].to_list()
    assert json.loads(extra[0])["scenario"] and "flight_time_s" in json.loads(extra[0])
    names = json.loads(pq.read_schema(next((out / "transitions").iterdir())).metadata[
        b"uascma.names"])
    from uascma.model.states import ACTIONS, STATE_NAMES

    assert names["states"] == list(STATE_NAMES) and names["actions"] == list(ACTIONS)
    # the query of one cell's counts gives the store's
    got = duckdb.sql(f"SELECT s, a, s2, SUM(n) FROM read_parquet('{out}/transitions/*.parquet')"
                     " WHERE policy = 'true-mdp' AND p_obs = 0.9 AND battery = 'M' "
                     "GROUP BY ALL").fetchall()
    with ResultStore(folder, readonly=True) as store:
        counts = store.transition_counts(len(STATE_NAMES), len(ACTIONS))
    assert sorted(got) == sorted((s, a, s2, int(counts[a, s, s2])) for a, s, s2 in
                                 zip(*counts.nonzero()))


def test_the_docs_schema_table_is_the_exports():
    text = (REPO / "docs" / "campaigns.md").read_text()
    section = text[text.index("## Export"):]
    for table, fields in SCHEMAS.items():
        assert f"`{table}/`" in section
        for name, kind, _unit, _doc in fields:
            assert re.search(rf"\| `{name}` \| {kind} \|", section), (table, name)


def test_the_store_scale_benchmark_runs_quick(tmp_path, uascma_cache):
    env = dict(os.environ, UASCMA_CACHE_DIR=str(uascma_cache))
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_store_scale.py"),
                           "--quick", "--work", str(tmp_path / "work"), "--json",
                           str(tmp_path / "figures.json")], capture_output=True, text=True,
                          env=env, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "resumed table identical to the uninterrupted one" in proc.stdout
    figures = json.loads((tmp_path / "figures.json").read_text())
    assert figures["tmat"][0]["identical"] and figures["hifi"]["identical"]
    assert figures["hifi"]["flights"] == 40 and figures["hifi"]["transition_rows"] > 0


def test_the_export_section_shows_readers_the_layout():
    text = textwrap.dedent((REPO / "docs" / "campaigns.md").read_text())
    section = text[text.index("## Export"):]
    for reader in ("pd.read_parquet", "pl.read_parquet", "read_parquet('"):
        assert reader in section


def test_run_ranges_and_runs_within_count_the_stored_runs(campaign):
    from uascma.campaign.store import runs_within

    with ResultStore(campaign) as store:
        store.remove_runs("noop|1|G", [0, 5, 6, 29])
        ranges = store.run_ranges()
    assert ranges["noop|1|G"] == [(1, 5), (7, 29)]
    assert ranges["noop|0.8|G"] == [(0, 30)]
    held = {r for lo, hi in ranges["noop|1|G"] for r in range(lo, hi)}
    for start in range(0, 31):
        for stop in range(start, 32):
            assert runs_within(ranges["noop|1|G"], range(start, stop)) == \
                len(held & set(range(start, stop)))
