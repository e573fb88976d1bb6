"""A campaign run's pool workers never outlive it: SIGTERM stops the run cleanly (workers
terminated, store consistent, exit code 128 + 15), SIGKILL takes the workers with it (the
kernel's parent-death signal); a rerun of the same command resumes to the full table."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from child_progress import CLI, TASK_STARTS, Child, start_child
from uascma.campaign import ResultStore, load_spec, run_campaign

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to find the worker processes")

# four tasks of about a second of CPU each (15 000 runs x 100 steps)
SPEC = """
name = "orphans"
simulator = "tmat"
policies = ["map-mdp", "obs-mdp"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 30000
master_seed = 11

[tmat]
steps = 100
runs_per_task = 15000
"""

#: generous bound on anything that should take seconds (only to never hang the suite)
PATIENCE_S = 120.0


def table_digest(folder: Path) -> tuple[int, int]:
    """(rows, hash of every row in order) of a stored campaign."""
    with sqlite3.connect(folder / ResultStore.FILE) as db:
        rows = db.execute("SELECT * FROM runs ORDER BY cell, run").fetchall()
    return len(rows), hash(tuple(rows))


@pytest.fixture(scope="module")
def spec_and_reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("orphans")
    spec_path = root / "spec.toml"
    spec_path.write_text(SPEC)
    run_campaign(load_spec(spec_path), root / "reference", workers=1)
    return spec_path, table_digest(root / "reference")


def children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (from every thread's children list)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out.update(int(c) for c in (task / "children").read_text().split())
        except OSError:
            continue
    return {c for c in out if alive(c)}


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie (a zombie runs nothing; its reaper may be
    slow)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    state = next((line.split()[1] for line in status.splitlines()
                  if line.startswith("State:")), "?")
    return state not in ("Z", "X")


def start_run(spec_path: Path, folder: Path, log: Path) -> Child:
    """``uascma campaign run SPEC --out FOLDER --workers 2`` in a session of its own, telling
    the test each task its workers start (:mod:`child_progress`)."""
    # stderr to a file: a pipe nobody reads would fill with the progress bar and block the run
    with open(log, "w") as err:
        return start_child(TASK_STARTS + CLI, ["campaign", "run", str(spec_path), "--out",
                                               str(folder), "--workers", "2"],
                           stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)


def wait_for_workers_busy(child: Child) -> set[int]:
    """Wait until both workers have started a task (each start is a byte on the child's pipe:
    :data:`child_progress.TASK_STARTS`; none is stored yet, four tasks of about a second
    each); returns the worker processes."""
    child.wait_for_stored(2, timeout=PATIENCE_S)
    workers = children(child.proc.pid)
    assert len(workers) >= 2, f"the run has {len(workers)} worker processes, not 2"
    return workers


def assert_all_gone(pids: set[int], within: float = 10.0) -> None:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.1)
    survivors = [p for p in pids if alive(p)]
    for p in survivors:  # leave nothing behind, then fail
        os.kill(p, signal.SIGKILL)
    assert not survivors, f"worker processes outlived the run: {survivors}"


def rerun_resumes(spec_path: Path, folder: Path, reference: tuple[int, int]) -> None:
    done = subprocess.run([sys.executable, "-m", "uascma.cli", "campaign", "run",
                           str(spec_path), "--out", str(folder), "--workers", "2"],
                          capture_output=True, text=True, timeout=PATIENCE_S)
    assert done.returncode == 0, done.stderr[-2000:]
    assert table_digest(folder) == reference


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_sighup_stops_the_run_and_its_workers(tmp_path, spec_and_reference, sig):
    spec_path, reference = spec_and_reference
    folder = tmp_path / "c"
    child = start_run(spec_path, folder, tmp_path / "stderr.txt")
    proc = child.proc
    try:
        workers = wait_for_workers_busy(child)
        os.kill(proc.pid, sig)
        code = proc.wait(timeout=PATIENCE_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        child.close()
    assert_all_gone(workers)
    assert code == 128 + sig
    lines = [ln for ln in (tmp_path / "stderr.txt").read_text().replace("\r", "\n").splitlines()
             if ln.startswith("uascma:")]
    assert lines == [f"uascma: stopped by {signal.Signals(sig).name}: the tasks finished before "
                     f"it are stored in {folder}; run the same command again to resume"]
    assert table_digest(folder)[0] < reference[0], "the run finished before it was stopped"
    rerun_resumes(spec_path, folder, reference)


def test_sigkill_takes_the_workers_with_the_run(tmp_path, spec_and_reference):
    spec_path, reference = spec_and_reference
    folder = tmp_path / "c"
    child = start_run(spec_path, folder, tmp_path / "stderr.txt")
    proc = child.proc
    try:
        workers = wait_for_workers_busy(child)
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=PATIENCE_S) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        child.close()
    assert_all_gone(workers)
    rerun_resumes(spec_path, folder, reference)
