"""The campaign store at scale: 10^6 transition-matrix runs, 10^4 high-fidelity flights.

    python benchmarks/bench_store_scale.py [--quick] [--tmat-runs 100000,1000000]
        [--hifi-flights 10000] [--real-flights-per-cell 3] [--workers 2] [--work DIR]
        [--only tmat|hifi]

Transition-matrix part, for each size N of ``--tmat-runs`` (a grid of 4 MDP policies x 5 P_o x
2 batteries = 40 cells, 100 steps a run, 1000 runs a task), each ``uascma campaign run`` in its
own process (``python -m uascma.cli``):

- an uninterrupted run: wall time, write rate (runs/s), the peak RSS of the coordinating
  process (``VmHWM``, polled) and of the whole process tree (``wait4``), the store's size on
  disk;
- a second run SIGKILLed (its process group) once half the runs are stored, then resumed:
  the time to resume, and the resumed table checked equal, row for row, to the uninterrupted
  one (no run lost, none twice);
- the summary queries, each in a fresh process: ``uascma campaign status`` (open with the
  integrity and row checks, counts per cell) and the per-cell summaries ``uascma report``
  computes (:func:`uascma.campaign.summary.cell_summaries`), time and peak RSS;
- the Parquet export (``uascma campaign export``): time and size.

High-fidelity part: a real campaign of ``--real-flights-per-cell`` flights per cell (5 MDP
policies x P_o {1.0, 0.8} x batteries {G, P}, estimated observation mode so that the store keeps
observation counts too) gives the time of one flight; the store of ``--hifi-flights`` flights
is then built by replicating those flights' rows (runs, transitions, observations) under new
run indices through the store's own writer (``ResultStore.add_runs``, one task of 5 flights a
transaction), unless the real flights are asked for with ``--real-flights-per-cell`` equal to
the per-cell count. On it: the export time, the Parquet size against the SQLite size (and the
same ratio on the real flights alone: replicated rows repeat, which flatters a columnar
format's dictionary encoding), and the query of one cell's transition counts with DuckDB,
polars and the store (SQLite), checked equal.

``--quick`` runs every step at a tiny size, for correctness only (the test suite runs it); no
time is asserted anywhere.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

POLICIES = ["true-mdp", "obs-mdp", "map-mdp", "noop"]
P_OBS = [1.0, 0.9, 0.8, 0.7, 0.6]
BATTERIES = ["G", "P"]
HIFI_POLICIES = ["true-mdp", "obs-mdp", "map-mdp", "constrained-mdp", "noop"]
HIFI_P_OBS = [1.0, 0.8]
HIFI_BATTERIES = ["G", "P"]
HIFI_TASK = 5


def tmat_spec(name: str, runs_per_cell: int, task: int) -> str:
    return (f'name = "{name}"\nsimulator = "tmat"\npolicies = {json.dumps(POLICIES)}\n'
            f"p_obs = {json.dumps(P_OBS)}\nbatteries = {json.dumps(BATTERIES)}\n"
            f"runs_per_cell = {runs_per_cell}\nmaster_seed = 2023\n\n"
            f"[tmat]\nsteps = 100\nruns_per_task = {task}\n")


def hifi_spec(name: str, runs_per_cell: int, policies=HIFI_POLICIES, p_obs=HIFI_P_OBS,
              batteries=HIFI_BATTERIES) -> str:
    return (f'name = "{name}"\nsimulator = "hifi"\npolicies = {json.dumps(policies)}\n'
            f"p_obs = {json.dumps(p_obs)}\nbatteries = {json.dumps(batteries)}\n"
            f"runs_per_cell = {runs_per_cell}\nmaster_seed = 2023\n\n"
            "[hifi]\nwind_speed_m_s = [2.0, 8.0]\nwind_from_deg = [0.0, 360.0]\n"
            'medium_fades = ["capacity", "power"]\nobservation = "estimated"\n'
            f"runs_per_task = {HIFI_TASK}\n")


# -- processes -----------------------------------------------------------------------------

class Measured:
    """A command in its own process group: wall time, peak RSS of its first process (VmHWM,
    polled) and of the process tree (``wait4``), exit code."""

    def __init__(self, argv: list[str], *, env: dict | None = None):
        self.argv = argv
        # the output goes to files: a long run's progress lines never fill a pipe
        self._out, self._err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(argv, stdout=self._out, stderr=self._err,
                                     start_new_session=True, env=env)
        self.hwm_kb = 0
        self._done = threading.Event()
        threading.Thread(target=self._poll, daemon=True).start()

    def _poll(self) -> None:
        status = Path(f"/proc/{self.proc.pid}/status")
        while not self._done.is_set():
            try:
                for line in status.read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        self.hwm_kb = max(self.hwm_kb, int(line.split()[1]))
            except (OSError, ValueError):
                pass
            time.sleep(0.1)

    def kill(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)

    def wait(self) -> dict:
        _, status, usage = os.wait4(self.proc.pid, 0)
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - self.t0
        self._done.set()
        text = []
        for fh in (self._out, self._err):
            fh.seek(0)
            text.append(fh.read().decode(errors="replace"))
            fh.close()
        return {"code": self.proc.returncode, "wall_s": wall, "out": text[0], "err": text[1],
                "coordinator_peak_mb": self.hwm_kb / 1024,
                "tree_peak_mb": usage.ru_maxrss / 1024}


def uascma(*args: str) -> list[str]:
    return [sys.executable, "-m", "uascma.cli", *args]


def check(result: dict, what: str) -> dict:
    if result["code"] != 0:
        raise SystemExit(f"{what} failed (exit {result['code']}):\n{result['err'][-3000:]}")
    return result


def store_rows(folder: Path, table: str = "runs") -> int:
    """Rows of one table of the folder's store (0 while there is none)."""
    path = folder / "results.sqlite"
    if not path.exists():
        return 0
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=5)
        try:
            return db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error:
        return 0


def table_digest(folder: Path) -> tuple[int, int, str]:
    """(rows, distinct (cell, run), SHA-256 of every run's columns in order)."""
    db = sqlite3.connect(f"{(folder / 'results.sqlite').resolve().as_uri()}?mode=ro", uri=True)
    try:
        n, distinct = db.execute("SELECT COUNT(*), COUNT(DISTINCT cell || '#' || run) "
                                 "FROM runs").fetchone()
        h = hashlib.sha256()
        cur = db.execute("SELECT * FROM runs ORDER BY cell, run")
        while rows := cur.fetchmany(50000):
            h.update(repr(rows).encode())
        return n, distinct, h.hexdigest()
    finally:
        db.close()


def disk_mb(*paths: Path) -> float:
    total = 0
    for p in paths:
        if p.is_file():
            total += p.stat().st_size
        elif p.is_dir():
            total += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    return total / 2**20


def parquet_data_mb(folder: Path) -> tuple[float, int]:
    """The compressed bytes of the row groups of every Parquet file under ``folder`` (the
    data, without each file's footer: schema and metadata), and the number of files."""
    import pyarrow.parquet as pq

    total, files = 0, 0
    for path in folder.rglob("*.parquet"):
        meta = pq.ParquetFile(path).metadata
        files += 1
        total += sum(meta.row_group(i).column(j).total_compressed_size
                     for i in range(meta.num_row_groups) for j in range(meta.num_columns))
    return total / 2**20, files


def store_mb(folder: Path) -> float:
    return disk_mb(*(folder / f"results.sqlite{s}" for s in ("", "-wal", "-shm")))


_SUMMARY = """
import resource, sys, time
t0 = time.perf_counter()
from uascma.campaign.store import open_existing
from uascma.campaign.summary import cell_summaries
with open_existing(sys.argv[1]) as store:
    t1 = time.perf_counter()
    summaries = cell_summaries(store)
t2 = time.perf_counter()
print(len(summaries), round(t1 - t0, 3), round(t2 - t1, 3),
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def mb(x: float) -> str:
    return f"{x:,.0f} MB" if x >= 10 else f"{x:.1f} MB"


# -- transition-matrix -----------------------------------------------------------------------

def bench_tmat(n_runs: int, work: Path, workers: int, quick: bool) -> dict:
    cells = len(POLICIES) * len(P_OBS) * len(BATTERIES)
    per_cell = max(1, n_runs // cells)
    task = 5 if quick else 1000
    spec = work / f"tmat-{n_runs}.toml"
    spec.write_text(tmat_spec(f"scale-tmat-{n_runs}", per_cell, task))
    total = per_cell * cells
    a, b = work / f"tmat-{n_runs}-a", work / f"tmat-{n_runs}-b"
    run_args = ["campaign", "run", str(spec), "--workers", str(workers), "--yes"]
    print(f"\n== transition-matrix campaign: {total:,} runs ({cells} cells x {per_cell:,}, "
          f"tasks of {task}), {workers} workers", flush=True)

    first = check(Measured(uascma(*run_args, "--out", str(a))).wait(), "campaign run")
    size = store_mb(a)
    print(f"uninterrupted: {first['wall_s']:.1f} s, {total / first['wall_s']:,.0f} runs/s; peak "
          f"RSS coordinator {mb(first['coordinator_peak_mb'])}, process tree "
          f"{mb(first['tree_peak_mb'])}; store {mb(size)} ({size * 2**20 / total:.0f} bytes "
          "a run)", flush=True)

    killed = Measured(uascma(*run_args, "--out", str(b)))
    while store_rows(b) < total // 2 and killed.proc.poll() is None:
        time.sleep(0.05 if quick else 0.5)
    at = store_rows(b)
    killed.kill()
    k = killed.wait()
    stored_after_kill = store_rows(b)
    resumed = check(Measured(uascma(*run_args, "--out", str(b))).wait(), "resume")
    da, db_ = table_digest(a), table_digest(b)
    same = da == db_ and da[0] == da[1] == total
    print(f"SIGKILL at {at:,} runs stored (exit {k['code']}); {stored_after_kill:,} stored "
          f"after the kill; resume {resumed['wall_s']:.1f} s "
          f"({resumed['out'].strip().splitlines()[-1] if resumed['out'].strip() else ''}); "
          f"resumed table {'identical to' if same else 'DIFFERENT FROM'} the uninterrupted one "
          f"({db_[0]:,} rows, {db_[1]:,} distinct runs)", flush=True)
    if not same:
        raise SystemExit("the resumed table differs: a run was lost or duplicated")

    status = check(Measured(uascma("campaign", "status", str(a))).wait(), "status")
    summ = check(Measured([sys.executable, "-c", _SUMMARY, str(a)]).wait(), "summaries")
    _cells, open_s, summ_s, summ_kb = summ["out"].split()
    print(f"campaign status: {status['wall_s']:.2f} s (peak {mb(status['coordinator_peak_mb'])}"
          f"); report's summaries: open and check {float(open_s):.2f} s + cell_summaries "
          f"{float(summ_s):.2f} s, peak RSS {mb(int(summ_kb) / 1024)}", flush=True)

    export = check(Measured(uascma("campaign", "export", str(a), "--out",
                                   str(work / f"tmat-{n_runs}-export"))).wait(), "export")
    pq_mb = disk_mb(work / f"tmat-{n_runs}-export")
    again = check(Measured(uascma("campaign", "export", str(a), "--out",
                                  str(work / f"tmat-{n_runs}-export"))).wait(), "re-export")
    print(f"export: {export['wall_s']:.1f} s, peak {mb(export['coordinator_peak_mb'])}, "
          f"Parquet {mb(pq_mb)} ({pq_mb / size:.2f}x the store); re-export with nothing new "
          f"{again['wall_s']:.1f} s", flush=True)
    return {"runs": total, "write_s": first["wall_s"], "runs_per_s": total / first["wall_s"],
            "coordinator_peak_mb": first["coordinator_peak_mb"],
            "tree_peak_mb": first["tree_peak_mb"], "store_mb": size, "killed_at": at,
            "resume_s": resumed["wall_s"], "resume_peak_mb": resumed["coordinator_peak_mb"],
            "identical": same, "status_s": status["wall_s"],
            "status_peak_mb": status["coordinator_peak_mb"], "open_check_s": float(open_s),
            "summaries_s": float(summ_s), "summaries_peak_mb": int(summ_kb) / 1024,
            "export_s": export["wall_s"], "export_peak_mb": export["coordinator_peak_mb"],
            "parquet_mb": pq_mb, "reexport_s": again["wall_s"]}


# -- high fidelity ---------------------------------------------------------------------------

def bench_hifi(flights: int, real_per_cell: int, work: Path, workers: int, quick: bool) -> dict:
    import tomllib

    from uascma.campaign.spec import parse_spec
    from uascma.campaign.store import ResultStore, open_existing

    grid = ((["true-mdp", "noop"], [0.9], ["P"]) if quick
            else (HIFI_POLICIES, HIFI_P_OBS, HIFI_BATTERIES))
    cells = len(grid[0]) * len(grid[1]) * len(grid[2])
    per_cell = max(real_per_cell, flights // cells)
    real = work / "hifi-real"
    spec = work / "hifi-real.toml"
    spec.write_text(hifi_spec("scale-hifi-real", real_per_cell, *grid))
    print(f"\n== high-fidelity store: {cells} cells; {real_per_cell} real flights a cell, "
          f"{per_cell * cells:,} flights in the store", flush=True)
    warm = None
    if real_per_cell > 1:  # one flight a cell first: the set-up, told apart from the flights
        one = work / "hifi-one.toml"
        one.write_text(hifi_spec("scale-hifi-one", 1, *grid))
        warm = check(Measured(uascma("campaign", "run", str(one), "--out",
                                     str(work / "hifi-one"), "--workers", str(workers),
                                     "--yes")).wait(), "hifi campaign")
    flown = check(Measured(uascma("campaign", "run", str(spec), "--out", str(real),
                                  "--workers", str(workers), "--yes")).wait(), "hifi campaign")
    n_real = real_per_cell * cells
    per_flight = flown["wall_s"] / n_real
    setup = 0.0
    if warm is not None:
        per_flight = (flown["wall_s"] - warm["wall_s"]) / (n_real - cells)
        setup = flown["wall_s"] - per_flight * n_real
    print(f"real campaign: {n_real} flights in {flown['wall_s']:.1f} s on {workers} workers"
          + (f" ({cells} in {warm['wall_s']:.1f} s): {per_flight:.3f} s a flight on "
             f"{workers} workers after {setup:.1f} s of set-up" if warm else
             f" (set-up included): {per_flight:.3f} s a flight")
          + f", so {per_cell * cells:,} flights would take "
          f"{(setup + per_flight * per_cell * cells) / 60:,.0f} min", flush=True)

    big = work / "hifi-big"
    if per_cell == real_per_cell:
        big = real
        build_s = 0.0
    else:
        t0 = time.perf_counter()
        with open_existing(real) as src:
            meta = src.campaign_meta()
            rows = {}
            for row in src.rows():
                rows.setdefault(row["cell"], []).append(row)
            counts: dict[tuple[str, int], list] = {}
            for table in ("transitions", "observations"):
                for cell in rows:
                    for batch in src.iter_table(table, cell, range(real_per_cell)):
                        for r in batch:
                            counts.setdefault((table, r[0], r[1]), []).append(r[2:])
        data = tomllib.loads(spec.read_text())
        data["name"] = "scale-hifi-replicated"
        data["runs_per_cell"] = per_cell
        big_spec = parse_spec(data)
        new_meta = dict(meta, spec=big_spec.to_mapping(), spec_digest=big_spec.digest)
        with ResultStore(big) as store:
            store.clear()
            store.set_meta(new_meta)
            for cell, real_rows in rows.items():
                for lo in range(0, per_cell, HIFI_TASK):
                    task = []
                    for k in range(lo, min(per_cell, lo + HIFI_TASK)):
                        r = dict(real_rows[k % real_per_cell])
                        src_run = r["run"]
                        r["run"] = k
                        r["transitions"] = counts.get(("transitions", cell, src_run), [])
                        r["observations"] = counts.get(("observations", cell, src_run), [])
                        task.append(r)
                    store.add_runs(cell, task)
        build_s = time.perf_counter() - t0
    with open_existing(big) as store:  # the replicated store passes the readers' checks
        n_runs = sum(c["runs"] for c in store.counts().values())
    n_tr, n_ob = store_rows(big, "transitions"), store_rows(big, "observations")
    size = store_mb(big)
    real_size = store_mb(real)
    print(f"store: {n_runs:,} flights, {n_tr:,} transition rows, {n_ob:,} observation rows, "
          f"{mb(size)}" + (f" (built by replication in {build_s:.1f} s)" if build_s else ""),
          flush=True)

    out = work / "hifi-export"
    export = check(Measured(uascma("campaign", "export", str(big), "--out", str(out))).wait(),
                   "hifi export")
    pq_mb = disk_mb(out)
    real_out = work / "hifi-real-export"
    check(Measured(uascma("campaign", "export", str(real), "--out", str(real_out))).wait(),
          "real export")
    real_pq = disk_mb(real_out)
    real_data, real_files = parquet_data_mb(real_out)
    print(f"export: {export['wall_s']:.1f} s, peak {mb(export['coordinator_peak_mb'])}; Parquet "
          f"{mb(pq_mb)} against SQLite {mb(size)} ({pq_mb / size:.3f}x); on the real flights "
          f"alone {mb(real_pq)} against {mb(real_size)} ({real_pq / real_size:.3f}x), of which "
          f"the row groups' data {real_data * 2**20 / n_real:,.0f} bytes a flight (the rest "
          f"{(real_pq - real_data) * 2**20 / real_files / 1024:.1f} KiB a file of footer: "
          f"schema and metadata, {real_files} files), SQLite "
          f"{real_size * 2**20 / n_real:,.0f} bytes a flight", flush=True)

    policy, p_obs, battery = grid[0][0], grid[1][-1], grid[2][-1]
    query = (f"SELECT s, a, s2, SUM(n) AS n FROM read_parquet('{out}/transitions/*.parquet') "
             f"WHERE policy = '{policy}' AND p_obs = {p_obs} AND battery = '{battery}' "
             "GROUP BY s, a, s2 ORDER BY s, a, s2")
    import duckdb
    import polars as pl

    t0 = time.perf_counter()
    duck = duckdb.sql(query).fetchall()
    duck_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pol = (pl.scan_parquet(f"{out}/transitions/*.parquet")
           .filter((pl.col("policy") == policy) & (pl.col("p_obs") == p_obs)
                   & (pl.col("battery") == battery))
           .group_by("s", "a", "s2").agg(pl.col("n").sum()).sort("s", "a", "s2").collect())
    polars_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ResultStore(big, readonly=True) as store:
        import numpy as np

        from uascma.model.states import ACTIONS, STATE_NAMES

        sq = store.transition_counts(len(STATE_NAMES), len(ACTIONS), policy=policy,
                                     p_obs=p_obs, battery=battery)
    sqlite_s = time.perf_counter() - t0
    from_sqlite = [(int(s), int(a), int(s2), int(sq[a, s, s2]))
                   for a, s, s2 in zip(*np.nonzero(sq), strict=True)]
    same = (sorted(duck) == sorted(from_sqlite)
            == sorted(tuple(int(x) for x in r) for r in pol.iter_rows()))
    print(f"one cell's transition counts ({policy}, P_o {p_obs:g}, {battery}; {len(duck)} "
          f"(s, a, s') entries): DuckDB {duck_s * 1000:.0f} ms, polars {polars_s * 1000:.0f} ms, "
          f"the store (SQLite, open included) {sqlite_s * 1000:.0f} ms; results "
          f"{'identical' if same else 'DIFFERENT'}", flush=True)
    if not same:
        raise SystemExit("the Parquet query and the store's disagree")
    return {"flights": n_runs, "real_flights": n_real, "real_wall_s": flown["wall_s"],
            "per_flight_s": per_flight, "setup_s": setup, "build_s": build_s,
            "transition_rows": n_tr, "observation_rows": n_ob, "sqlite_mb": size,
            "export_s": export["wall_s"], "parquet_mb": pq_mb, "real_sqlite_mb": real_size,
            "real_parquet_mb": real_pq, "real_parquet_data_mb": real_data,
            "real_parquet_files": real_files, "duckdb_ms": duck_s * 1000,
            "polars_ms": polars_s * 1000, "sqlite_ms": sqlite_s * 1000, "identical": same}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for correctness only")
    ap.add_argument("--tmat-runs", default="100000,1000000", help="campaign sizes (runs)")
    ap.add_argument("--hifi-flights", type=int, default=10000)
    ap.add_argument("--real-flights-per-cell", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--work", type=Path, help="working folder (default: a temporary one)")
    ap.add_argument("--only", choices=("tmat", "hifi"))
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args()
    if args.quick:
        args.tmat_runs, args.hifi_flights, args.real_flights_per_cell = "400", 40, 1
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-store-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"working in {work}; load average {os.getloadavg()[0]:.2f}", flush=True)
    figures: dict = {"tmat": [], "hifi": None}
    if args.only in (None, "tmat"):
        for n in (int(x) for x in args.tmat_runs.split(",")):
            figures["tmat"].append(bench_tmat(n, work, args.workers, args.quick))
        if len(figures["tmat"]) > 1:
            small, large = figures["tmat"][0], figures["tmat"][-1]
            ratio = large["runs"] / small["runs"]
            marginal = ((large["runs"] - small["runs"])
                        / (large["write_s"] - small["write_s"]))
            print(f"\nwrite rate beyond the fixed start-up (the runs between the two sizes over "
                  f"the time between them): {marginal:,.0f} runs/s", flush=True)
            print(f"{large['runs']:,} against {small['runs']:,} runs ({ratio:g}x): write rate "
                  f"{large['runs_per_s'] / small['runs_per_s']:.2f}x, coordinator peak RSS "
                  f"{large['coordinator_peak_mb'] / small['coordinator_peak_mb']:.2f}x, resume "
                  f"peak {large['resume_peak_mb'] / small['resume_peak_mb']:.2f}x, status "
                  f"{large['status_s'] / small['status_s']:.2f}x, summaries peak RSS "
                  f"{large['summaries_peak_mb'] / small['summaries_peak_mb']:.2f}x, store "
                  f"{large['store_mb'] / small['store_mb']:.2f}x", flush=True)
    if args.only in (None, "hifi"):
        figures["hifi"] = bench_hifi(args.hifi_flights, args.real_flights_per_cell, work,
                                     args.workers, args.quick)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
