"""Campaigns and their stores under hostile conditions: a damaged or hand-edited store, a
read-only folder, a Dask address that is wrong or leads nowhere, flags that contradict each
other, sizes that would take days, stderr that cannot be written."""

import hashlib
import http.server
import importlib.util
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import pytest

from uascma.campaign import ResultStore, load_spec, parse_spec, run_campaign
from uascma.campaign import runner as runner_module
from uascma.campaign.spec import MAX_NAME_LENGTH, MAX_P_OBS_VALUES
from uascma.cli import main
from uascma.errors import ConfigError, UascmaError

SPEC = """
name = "hostile"
simulator = "tmat"
policies = ["map-mdp", "noop"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 400
master_seed = 7

[tmat]
steps = 20
runs_per_task = 100
"""
RUNS = 2 * 400  # two cells of 400 runs, four tasks each

#: generous bound on anything that should take seconds (only to never hang the suite)
PATIENCE_S = 120.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A finished campaign (its spec and folder); tests work on copies."""
    root = tmp_path_factory.mktemp("hostile")
    spec = root / "spec.toml"
    spec.write_text(SPEC)
    run_campaign(load_spec(spec), root / "done", workers=1)
    return spec, root / "done"


@pytest.fixture
def campaign(reference, tmp_path):
    """(spec path, a copy of the finished campaign folder)."""
    spec, done = reference
    folder = tmp_path / "c"
    shutil.copytree(done, folder)
    return spec, folder


def rows(folder):
    with sqlite3.connect(folder / ResultStore.FILE) as db:
        return db.execute("SELECT * FROM runs ORDER BY cell, run").fetchall()


def edit(folder, sql, params=()):
    with sqlite3.connect(folder / ResultStore.FILE) as db:
        db.execute(sql, params)


def digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def one_error(capsys, argv) -> str:
    """Run the CLI; assert exit code 2 and one ``uascma: error:`` line (besides notices, such
    as a local scheduler's dashboard link); return it."""
    code = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines()
           if ln.startswith("uascma:") and not ln.startswith("uascma: notice: ")]
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("uascma: error: "), err
    return err[0]


# --- a damaged file --------------------------------------------------------------------------

def test_a_damaged_store_is_refused_untouched_by_run_and_every_reader(campaign, capsys):
    spec, folder = campaign
    db = folder / ResultStore.FILE
    assert db.stat().st_size > 40960 + 200
    with open(db, "r+b") as f:  # 200 bytes flipped inside the table's pages
        f.seek(40960)
        data = f.read(200)
        f.seek(40960)
        f.write(bytes(b ^ 0xFF for b in data))
    before = digest(db)
    for argv in (["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"],
                 ["campaign", "status", str(folder)], ["report", str(folder)],
                 ["compare", str(folder), str(folder)]):
        line = one_error(capsys, argv)
        assert str(db) in line and "damaged" in line and "--force-new" in line, line
        assert digest(db) == before
    assert not (folder / "report").exists()
    # what the message offers works: --force-new discards it and runs the campaign again
    assert main(["campaign", "run", str(spec), "--out", str(folder), "--workers", "1",
                 "--force-new"]) == 0
    assert len(rows(folder)) == RUNS


# --- hand-edited rows ------------------------------------------------------------------------

@pytest.mark.parametrize("sql, fragment", [
    ("INSERT INTO runs SELECT cell, 999, policy, p_obs, battery, status, completed_original, "
     "landed_emergency, terminated, failed, safe, no_failure, steps, reward, p_minmax, error, "
     "extra FROM runs WHERE cell = 'noop|0.9|P' AND run = 0",
     "cell 'noop|0.9|P', run 999, column run = 999 (expected a run index below the spec's "
     "runs_per_cell 400)"),
    ("UPDATE runs SET completed_original = 7 WHERE cell = 'map-mdp|0.9|P' AND run = 3",
     "cell 'map-mdp|0.9|P', run 3, column completed_original = 7 (expected 0 or 1)"),
    ("UPDATE runs SET reward = NULL WHERE cell = 'map-mdp|0.9|P' AND run = 5",
     "cell 'map-mdp|0.9|P', run 5, column reward = NULL (expected present in a run that ended "
     "'ok')"),
    ("UPDATE runs SET reward = 'abc' WHERE cell = 'noop|0.9|P' AND run = 8",
     "cell 'noop|0.9|P', run 8, column reward = 'abc' (expected a finite real)"),
    ("UPDATE runs SET reward = 9e999 WHERE cell = 'noop|0.9|P' AND run = 9",
     "cell 'noop|0.9|P', run 9, column reward = inf (expected a finite real)"),
    ("UPDATE runs SET status = 'fine' WHERE cell = 'noop|0.9|P' AND run = 2",
     "cell 'noop|0.9|P', run 2, column status = 'fine' (expected one of ok, error)"),
    ("UPDATE runs SET steps = 2.5 WHERE cell = 'noop|0.9|P' AND run = 4",
     "cell 'noop|0.9|P', run 4, column steps = 2.5 (expected a whole number >= 0)"),
    ("UPDATE runs SET policy = 'true-mdp' WHERE cell = 'noop|0.9|P' AND run = 6",
     "cell 'noop|0.9|P', run 6, column policy = 'true-mdp' (expected 'noop', the cell's)"),
    ("UPDATE runs SET cell = 'pomdp|0.9|P' WHERE cell = 'noop|0.9|P' AND run = 1",
     "cell 'pomdp|0.9|P' is not one of the campaign's"),
])
def test_hand_edited_rows_are_named_by_every_reader_and_by_resume(campaign, capsys, sql,
                                                                  fragment):
    spec, folder = campaign
    edit(folder, sql)
    before = rows(folder)
    for argv in (["campaign", "status", str(folder)], ["report", str(folder)],
                 ["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"]):
        line = one_error(capsys, argv)
        assert fragment in line and str(folder / ResultStore.FILE) in line, line
    assert rows(folder) == before  # nothing written


def test_too_many_runs_in_a_cell_is_named(campaign, capsys):
    _, folder = campaign
    # a 401st run cannot have an index below 400 without repeating one: drop the key to try
    with sqlite3.connect(folder / ResultStore.FILE) as db:
        db.execute("ALTER TABLE runs RENAME TO old")
        db.execute("CREATE TABLE runs AS SELECT * FROM old")
        db.execute("INSERT INTO runs SELECT * FROM old WHERE cell = 'noop|0.9|P' AND run = 7")
        db.execute("DROP TABLE old")
    line = one_error(capsys, ["campaign", "status", str(folder)])
    assert "cell 'noop|0.9|P' holds run 7 2 times" in line


def test_a_partly_stored_task_is_run_again_whole(campaign, capsys):
    spec, folder = campaign
    reference = rows(folder)
    # 10 of the 100 runs of one task gone (its first among them), and their transitions
    edit(folder, "DELETE FROM runs WHERE cell = 'map-mdp|0.9|P' AND run >= 100 AND run < 200 "
                 "AND run % 10 = 0")
    assert main(["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert "1 tasks run, 7 already done" in captured.out
    assert ("notice: map-mdp|0.9|P runs 100-199: 90 of 100 stored (the rest lost or deleted); "
            "the task is run again whole") in captured.out + captured.err
    assert rows(folder) == reference
    # the same when the lost runs are not the task's first
    edit(folder, "DELETE FROM runs WHERE cell = 'noop|0.9|P' AND run > 350")
    assert main(["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"]) == 0
    assert rows(folder) == reference


# --- a read-only folder ----------------------------------------------------------------------

def readonly_run(argv, folder, home):
    """Run the CLI in a process that cannot write ``folder`` (as ``nobody`` when the tests run
    as root, whom permissions do not stop; else with the folder made read-only)."""
    env = {**os.environ, "HOME": str(home), "MPLCONFIGDIR": str(home),
           "NUMBA_CACHE_DIR": str(home), "UASCMA_CACHE_DIR": str(home)}
    prefix = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("runs as root, and without setpriv cannot read as another user")
        prefix = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
    return subprocess.run([*prefix, sys.executable, "-m", "uascma.cli", *argv],
                          capture_output=True, text=True, env=env, timeout=PATIENCE_S)


@pytest.fixture
def readonly_campaign(reference):
    """A copy of the campaign in a folder others can read but not write (outside pytest's
    private tmp folder, which another user cannot enter), and a home folder for the reader."""
    _, done = reference
    root = Path(tempfile.mkdtemp(prefix="uascma-ro-"))
    try:
        root.chmod(0o755)
        folder = root / "c"
        shutil.copytree(done, folder)
        for extra in folder.glob(f"{ResultStore.FILE}-*"):  # as a writer that closed leaves it
            extra.unlink()
        home = root / "home"
        home.mkdir()
        home.chmod(0o777)
        folder.chmod(0o555)
        yield folder, home
    finally:
        folder.chmod(0o755)
        shutil.rmtree(root, ignore_errors=True)


def test_a_readonly_campaign_folder_is_readable(readonly_campaign):
    folder, home = readonly_campaign
    before = sorted(p.name for p in folder.iterdir())
    status = readonly_run(["campaign", "status", str(folder)], folder, home)
    assert status.returncode == 0, status.stderr
    assert f"{RUNS}/{RUNS} runs" in status.stdout
    assert (f"uascma: notice: {folder} is not writable: results.sqlite read as an immutable "
            "snapshot") in status.stderr
    compare = readonly_run(["compare", str(folder), str(folder), "--json"], folder, home)
    assert compare.returncode == 0, compare.stderr
    calibrate = readonly_run(["calibrate", str(folder), "--out", str(home / "m.toml")], folder,
                             home)
    assert calibrate.returncode == 2  # read fine; a tmat store holds no transitions
    assert "holds no abstract transitions" in calibrate.stderr, calibrate.stderr
    claims = readonly_run(["claims", str(folder), "--json"], folder, home)
    assert "unable to open" not in claims.stderr and "Traceback" not in claims.stderr
    assert claims.returncode in (0, 1), claims.stderr
    report = readonly_run(["report", str(folder)], folder, home)
    assert report.returncode == 2
    errors = [ln for ln in report.stderr.splitlines() if ln.startswith("uascma: error:")]
    assert len(errors) == 1 and "not writable" in errors[0] and "report" in errors[0], errors
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written


def test_a_readonly_store_being_written_is_not_read_as_a_snapshot(readonly_campaign):
    folder, home = readonly_campaign
    import fcntl

    folder.chmod(0o755)
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    folder.chmod(0o555)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # as a running campaign holds it
        status = readonly_run(["campaign", "status", str(folder)], folder, home)
    finally:
        os.close(fd)
    assert status.returncode == 2
    assert "its folder is not writable and a campaign run is writing the store" in status.stderr


# --- Dask addresses and connections ----------------------------------------------------------

@pytest.mark.parametrize("address, fragment", [
    ("tcp://127.0.0.1", "no port"),
    ("tcp://127.0.0.1:", "no port"),
    ("tls://127.0.0.1:1", "tls:// needs a security configuration"),
    ("tcp://127.0.0.1:1/extra", "nothing may follow HOST:PORT (found '/extra')"),
    ("tcp://user:pass@127.0.0.1:1", "a user name or password has no place"),
    ("tcp://127.0.0.1:0", "the port must be a whole number in 1-65535"),
    ("tcp://127.0.0.1:70000", "the port must be a whole number in 1-65535"),
    ("tcp://127.0.0.1:x", "the port must be a whole number in 1-65535"),
    ("tcp://:8786", "no host"),
    ("http://127.0.0.1:8786", "expected tcp://HOST:PORT or tls://HOST:PORT"),
])
def test_malformed_scheduler_addresses_are_one_line_before_anything(tmp_path, capsys, address,
                                                                    fragment, reference):
    spec, _ = reference
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                              "--scheduler", address])
    assert f"--scheduler {address}: " in line and fragment in line, line
    assert not (tmp_path / "c").exists()


def _http_server():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, srv.server_address[1], srv.shutdown


def _silent_server():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    held = []

    def accept():
        while True:
            try:
                held.append(sock.accept()[0])  # accepted, then never a byte
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()

    def stop():
        sock.close()
        for c in held:
            c.close()
    return sock, sock.getsockname()[1], stop


def _free_port():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    return None, port, lambda: None


@pytest.mark.parametrize("server", [_http_server, _silent_server, _free_port],
                         ids=["http", "silent", "nothing"])
def test_a_scheduler_address_that_is_no_scheduler_fails_within_the_timeout(tmp_path, capsys,
                                                                           reference, server):
    spec, _ = reference
    _, port, stop = server()
    try:
        t0 = time.monotonic()
        line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                                  "--scheduler", f"tcp://127.0.0.1:{port}",
                                  "--connect-timeout", "2"])
        elapsed = time.monotonic() - t0
    finally:
        stop()
    assert f"--scheduler tcp://127.0.0.1:{port}: " in line
    assert "no Dask scheduler answered within 2 s" in line or "not a Dask scheduler" in line
    assert elapsed < PATIENCE_S
    assert not (tmp_path / "c" / ResultStore.FILE).exists()  # nothing started


@pytest.fixture
def scheduler():
    """A real Dask scheduler (no worker) on 127.0.0.1, in this process."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://",
                                       host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def test_a_scheduler_without_workers_fails_after_the_no_worker_timeout(tmp_path, capsys,
                                                                       reference, scheduler):
    spec, _ = reference
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                              "--scheduler", scheduler, "--no-worker-timeout", "1"])
    assert f"the Dask scheduler {scheduler} has no worker (none for 1 s" in line, line
    assert not (tmp_path / "c" / ResultStore.FILE).exists()


def test_losing_the_last_worker_stops_the_run_and_a_rerun_resumes(tmp_path, reference,
                                                                   scheduler):
    spec_path, _ = reference
    import distributed

    # eight tasks of about half a second
    spec = parse_spec({**tomllib.loads(SPEC), "runs_per_cell": 80000,
                       "tmat": {"steps": 100, "runs_per_task": 20000}}, path=str(spec_path))
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", scheduler,
                               "--no-nanny", "--nthreads", "1", "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with distributed.Client(scheduler, timeout=PATIENCE_S) as client:
        client.wait_for_workers(1, timeout=PATIENCE_S)
    stored = []

    def progress(event):
        stored.append(event.done)
        if event.done == 1:  # the first task is in: the only worker dies
            worker.kill()

    folder = tmp_path / "c"
    try:
        with pytest.raises(UascmaError, match=f"the Dask scheduler {scheduler} lost its last "
                                              r"worker with \d+ tasks left \(none for 2 s"):
            run_campaign(spec, folder, scheduler=scheduler, connect_timeout=10,
                         no_worker_timeout=2, progress=progress)
    finally:
        worker.kill()
        worker.wait(PATIENCE_S)
    partial = len(rows(folder))
    assert 0 < partial < 160000
    run_campaign(spec, folder, workers=1)  # resumes, here in this process
    run_campaign(spec, tmp_path / "ref", workers=1)
    assert rows(folder) == rows(tmp_path / "ref")


# --- flags and optional dependencies ---------------------------------------------------------

@pytest.mark.parametrize("flags, fragment", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
     "--workers and --scheduler exclude each other"),
    (["--dask-local", "1", "--scheduler", "tcp://127.0.0.1:8786"],
     "--dask-local and --scheduler exclude each other"),
    (["--workers", "2", "--dask-local", "2"], "--workers and --dask-local exclude each other"),
])
def test_conflicting_executor_flags_are_refused(tmp_path, capsys, reference, flags, fragment):
    spec, _ = reference
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                              *flags])
    assert fragment in line
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("flags", [["--dask-local", "2"], ["--scheduler", "tcp://h:8786"]])
def test_dask_missing_is_said_before_any_solve(tmp_path, capsys, reference, monkeypatch, flags):
    spec, _ = reference
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "distributed" else real(name, *a))
    solved = []
    monkeypatch.setattr(runner_module, "_prepare", lambda *a: solved.append(a))
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                              *flags])
    assert f"{flags[0]} needs Dask's 'distributed' package" in line
    assert "pip install 'uascma[dask]'" in line
    assert not solved and not (tmp_path / "c").exists()


# --- spec limits -----------------------------------------------------------------------------

def test_observation_model_no_policy_uses_is_refused(tmp_path):
    base = tomllib.loads(SPEC)
    with pytest.raises(ConfigError) as info:
        parse_spec({**base, "policies": ["true-mdp", "noop"], "observation_model": "m.npz"},
                   path="s.toml")
    message = str(info.value)
    assert "s.toml: observation_model: no policy of the spec uses it" in message
    assert "obs-mdp, map-mdp, pomdp, qmdp, pomcp, despot, pomcpow would" in message
    with pytest.raises(ConfigError) as info:
        parse_spec({**base, "observation_model": "m.txt"}, path="s.toml")
    assert "observation_model: 'm.txt': an observation model is a .npz file" in str(info.value)


def test_a_huge_p_obs_list_is_refused_at_once(tmp_path):
    base = tomllib.loads(SPEC)
    values = [0.5 + (i + 1) / 400_001 for i in range(200_000)]
    t0 = time.process_time()
    with pytest.raises(ConfigError, match=f"p_obs: .*1 to {MAX_P_OBS_VALUES} items"):
        parse_spec({**base, "p_obs": values}, path="s.toml")
    assert time.process_time() - t0 < PATIENCE_S  # (it was minutes: a quadratic check)
    spec = parse_spec({**base, "p_obs": values[:MAX_P_OBS_VALUES]}, path="s.toml")
    assert len(runner_module.campaign_tasks(spec)) == 2 * MAX_P_OBS_VALUES * 4


def test_a_long_name_is_refused_and_a_longish_one_shown_once(tmp_path, capsys):
    base = tomllib.loads(SPEC)
    with pytest.raises(ConfigError, match=f"name: 5,000,000 characters; a campaign's name has "
                                          f"at most {MAX_NAME_LENGTH}"):
        parse_spec({**base, "name": "x" * 5_000_000}, path="s.toml")
    name = "n" * MAX_NAME_LENGTH
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.replace('name = "hostile"', f'name = "{name}"'))
    assert main(["campaign", "run", str(spec), "--out", str(tmp_path / "c"), "--workers",
                 "1"]) == 0
    assert capsys.readouterr().err.count(name) == 1


def test_huge_campaigns_and_tmat_runs_ask_for_yes(tmp_path, capsys, reference, monkeypatch):
    spec = tmp_path / "big.toml"
    spec.write_text(SPEC.replace("runs_per_cell = 400", "runs_per_cell = 1000000")
                    .replace("runs_per_task = 100", "runs_per_task = 10"))
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c")])
    assert ("campaign 'hostile': 2 cells x 1,000,000 runs in 200,000 tasks, more than 100,000 "
            "(estimated 13 s of computing on one core); give --yes to run it anyway") in line
    assert not (tmp_path / "c").exists()
    # long, yet within the memory budget (set high here: the budget is checked first)
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "1T")
    spec.write_text(SPEC.replace("runs_per_cell = 400", "runs_per_cell = 1000000000")
                    .replace("runs_per_task = 100", "runs_per_task = 1000000")
                    .replace("steps = 20", "steps = 100"))
    line = one_error(capsys, ["campaign", "run", str(spec), "--out", str(tmp_path / "c")])
    assert ("campaign 'hostile': 2 cells x 1,000,000,000 runs: estimated 19 h of computing on "
            "one core, more than 4.0 h; give --yes to run it anyway") in line
    line = one_error(capsys, ["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--runs",
                              "1000000000000"])
    assert ("tmat run: 1,000,000,000,000 runs x 100 steps: estimated 9,259 h of computing on "
            "one core") in line and "--yes" in line
    # with --yes the size is accepted: the run starts (stopped here, before it simulates)
    import uascma.tmat.cell

    def stop(*args, **kwargs):
        raise UascmaError("stopped before the simulation")

    monkeypatch.setattr(uascma.tmat.cell, "run_cell", stop)
    line = one_error(capsys, ["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--runs",
                              "1000000000000", "--yes"])
    assert "stopped before the simulation" in line


# --- stderr that cannot be written -----------------------------------------------------------

@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_run_with_stderr_on_dev_full_completes(tmp_path, reference):
    spec, done = reference
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "uascma.cli", "campaign", "run", str(spec),
                               "--out", str(tmp_path / "c"), "--workers", "1"],
                              stdout=subprocess.PIPE, stderr=full, text=True,
                              timeout=PATIENCE_S)
    assert proc.returncode == 0
    assert "4 tasks run" in proc.stdout or "8 tasks run" in proc.stdout
    assert rows(tmp_path / "c") == rows(done)
