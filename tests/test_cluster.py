"""Campaigns on a real Dask cluster: a ``dask scheduler`` and ``dask worker`` processes started
as a user would start them (distributed's command-line tools, bound to 127.0.0.1, their cwd a
temporary folder and no PYTHONPATH: the installed package only, with the numerics environment
of ``eval "$(uascma numerics --env)"``), a worker SIGKILLed with tasks in flight, the scheduler
SIGKILLed mid-campaign and a rerun on a new cluster, a worker of another uascma version
refused; ``--cluster`` specs (a LocalCluster run, dask-jobqueue's SLURM job script, a
Kubernetes spec parsed); the live worker count and the dashboard link of the progress
display."""

from __future__ import annotations

import io
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from uascma import __version__
from uascma.campaign import ResultStore, load_spec, run_campaign
from uascma.campaign import runner as runner_module
from uascma.campaign.runner import ClusterSpec, DaskSession, is_loopback, parse_cluster_spec
from uascma.campaign.store import open_existing
from uascma.cli import main
from uascma.cli.common import LazyBar
from uascma.cli.numerics import worker_env_lines
from uascma.errors import UascmaError

distributed = pytest.importorskip("distributed")

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="starts and SIGKILLs Dask processes through bash")

#: generous bound on anything that takes seconds (only to never hang the suite)
PATIENCE_S = 180.0

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]

#: 40 tasks of about a quarter of a second on one core
TMAT_SPEC = """
name = "cluster-tmat"
simulator = "tmat"
policies = ["map-mdp", "noop"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 16000
master_seed = 5

[tmat]
steps = 1000
runs_per_task = 800
"""
TMAT_TASKS = 40

HIFI_SPEC = """
name = "cluster-hifi"
simulator = "hifi"
policies = ["true-mdp", "noop"]
p_obs = [0.9]
batteries = ["M"]
runs_per_cell = 6
master_seed = 11

[hifi]
wind_speed_m_s = [2.0, 8.0]
wind_from_deg = [0.0, 360.0]
medium_fades = ["capacity", "power"]
runs_per_task = 1
"""

#: a tiny campaign (two tasks a cell) for the refusals and the --cluster run
SMALL_SPEC = """
name = "cluster-small"
simulator = "tmat"
policies = ["noop", "true-mdp"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 40
master_seed = 3

[tmat]
steps = 30
runs_per_task = 20
"""


def _tool(name: str) -> str:
    path = BIN / name
    if path.is_file():
        return str(path)
    found = shutil.which(name)
    if found is None:
        pytest.skip(f"no {name} command beside {sys.executable} or on PATH")
    return found


def _table(folder: Path):
    with ResultStore(folder) as store:
        return store.rows(), store.transitions()


def _uascma(*args: str, env: dict | None = None, **kwargs) -> subprocess.Popen:
    """``python -m uascma.cli ARGS`` (the client of a campaign), stdout and stderr piped."""
    return subprocess.Popen([sys.executable, "-m", "uascma.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kwargs)


class DaskProcesses:
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, started as the docs
    say: in a temporary folder, without PYTHONPATH and without the numerics variables this
    test process has, a worker's shell getting them from ``uascma numerics --env``."""

    def __init__(self, root: Path):
        self.root = root
        self.root.mkdir(parents=True, exist_ok=True)
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.address = ""
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
                            "UASCMA_NUMERICS")}
        env["PATH"] = f"{Path(_tool('uascma')).parent}{os.pathsep}{env.get('PATH', '')}"
        self.env = env

    def start_scheduler(self) -> str:
        file = self.root / f"scheduler-{time.monotonic_ns()}.json"
        self.scheduler = subprocess.Popen(
            [_tool("dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(file)],
            cwd=self.root, env=self.env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        self.file = file
        deadline = time.monotonic() + PATIENCE_S
        while True:  # the scheduler writes its file once it listens
            try:
                self.address = json.loads(file.read_text())["address"]
                break
            except (OSError, ValueError, KeyError):
                pass
            assert self.scheduler.poll() is None, "dask scheduler exited"
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.05)
        return self.address

    def add_worker(self, *extra: str) -> subprocess.Popen:
        line = ('eval "$(uascma numerics --env)"; exec dask worker --scheduler-file "$1" '
                '--host 127.0.0.1 --dashboard-address 127.0.0.1:0 --nthreads 1 --no-nanny '
                '"${@:2}"')
        worker = subprocess.Popen(["bash", "-c", line, "bash", str(self.file), *extra],
                                  cwd=self.root, env=self.env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        self.workers.append(worker)
        return worker

    def wait_for_workers(self, n: int) -> None:
        with distributed.Client(self.address, timeout=PATIENCE_S) as client:
            client.wait_for_workers(n, timeout=PATIENCE_S)

    def worker_address(self, client, name: str) -> str:
        """The Dask address of the worker started with ``--name NAME``."""
        for address, info in client.scheduler_info(n_workers=-1)["workers"].items():
            if info.get("name") == name:
                return address
        raise AssertionError(f"no worker named {name}")

    def kill_all(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc is not None and proc.poll() is None:
                proc.kill()
        for proc in [*self.workers, self.scheduler]:
            if proc is not None:
                proc.wait(PATIENCE_S)
        self.workers, self.scheduler = [], None


@pytest.fixture
def dask_processes(tmp_path):
    procs = DaskProcesses(tmp_path / "cluster")
    try:
        yield procs
    finally:
        procs.kill_all()


@pytest.fixture
def cache_env(uascma_cache, monkeypatch):
    """The user cache (LandPract databases) shared by the client, its workers and the
    reference run, as a user's home would be."""
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    return uascma_cache


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """The one-process tables (``--workers 1``, its own process) of each spec, computed
    once; ``get(kind, env)`` returns (spec path, folder)."""
    root = tmp_path_factory.mktemp("cluster-ref")
    done: dict[str, tuple[Path, Path]] = {}

    def get(kind: str) -> tuple[Path, Path]:
        if kind not in done:
            spec = root / f"{kind}.toml"
            spec.write_text({"tmat": TMAT_SPEC, "hifi": HIFI_SPEC}[kind])
            run = _uascma("campaign", "run", str(spec), "--out", str(root / kind),
                          "--workers", "1")
            _, err = run.communicate(timeout=PATIENCE_S)
            assert run.returncode == 0, err
            done[kind] = spec, root / kind
        return done[kind]
    return get


# --- a worker dies with tasks in flight --------------------------------------------------

@pytest.mark.parametrize("kind", ["tmat", "hifi"])
def test_a_worker_killed_with_tasks_in_flight_loses_and_duplicates_no_run(
        tmp_path, dask_processes, references, cache_env, kind):
    spec, reference = references(kind)
    address = dask_processes.start_scheduler()
    victim = dask_processes.add_worker("--name", "victim")  # its process is the worker (exec)
    dask_processes.add_worker()
    dask_processes.wait_for_workers(2)
    out = tmp_path / "c"
    with distributed.Client(address, timeout=PATIENCE_S) as client:
        victim_address = dask_processes.worker_address(client, "victim")
        run = _uascma("campaign", "run", str(spec), "--out", str(out), "--scheduler", address)
        try:
            deadline = time.monotonic() + PATIENCE_S
            while not client.processing([victim_address]).get(victim_address):
                assert run.poll() is None, "the campaign ended before the victim got a task"
                assert time.monotonic() < deadline
                time.sleep(0.02)
            victim.kill()  # SIGKILL, its task in flight
            victim.wait(PATIENCE_S)
            _, err = run.communicate(timeout=PATIENCE_S)
        finally:
            if run.poll() is None:
                run.kill()
    assert run.returncode == 0, err
    assert "Traceback" not in err
    assert _table(out) == _table(reference)  # nothing lost, nothing twice
    # the display counted the live workers
    assert re.search(r"campaign cluster-\w+: \d+/\d+ tasks .*, [12] workers?$", err,
                     re.MULTILINE), err


# --- the scheduler dies mid-campaign -----------------------------------------------------

def test_a_killed_scheduler_is_one_error_and_a_new_cluster_resumes_to_the_same_table(
        tmp_path, dask_processes, references):
    spec, reference = references("tmat")
    address = dask_processes.start_scheduler()
    dask_processes.add_worker()
    dask_processes.add_worker()
    dask_processes.wait_for_workers(2)
    out = tmp_path / "c"
    run = _uascma("campaign", "run", str(spec), "--out", str(out), "--scheduler", address)
    lines: list[str] = []
    midway = threading.Event()

    def read() -> None:
        assert run.stderr is not None
        for line in run.stderr:
            lines.append(line.rstrip("\n"))
            m = re.match(r"campaign cluster-tmat: (\d+)/(\d+) tasks", line)
            if m and 0 < int(m.group(1)) < int(m.group(2)):
                midway.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert midway.wait(PATIENCE_S), lines  # tasks stored, tasks left
        assert dask_processes.scheduler is not None
        dask_processes.scheduler.kill()
        run.wait(PATIENCE_S)
        reader.join(PATIENCE_S)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 2, lines
    errors = [line for line in lines if line.startswith("uascma: error: ")]
    others = [line for line in lines if not line.startswith(("campaign cluster-tmat: ",
                                                             "uascma: notice: Dask dashboard: "))]
    assert errors == others and len(errors) == 1, lines  # one line, no traceback
    assert f"lost the connection to the Dask scheduler {address}" in errors[0]
    assert "run the same command again: it resumes" in errors[0]
    # the folder is consistent: the store opens, its rows validate against the spec
    with open_existing(out) as store:
        stored = len(store.rows())
    assert 0 < stored < 2 * 16000
    dask_processes.kill_all()  # the workers of the dead scheduler
    address = dask_processes.start_scheduler()
    dask_processes.add_worker()
    dask_processes.add_worker()
    dask_processes.wait_for_workers(2)
    rerun = _uascma("campaign", "run", str(spec), "--out", str(out), "--scheduler", address)
    stdout, err = rerun.communicate(timeout=PATIENCE_S)
    assert rerun.returncode == 0, err
    m = re.search(r"(\d+) tasks run, (\d+) already done \((\d+) in all\)", stdout)
    assert m and int(m.group(2)) > 0 and int(m.group(3)) == TMAT_TASKS, stdout
    assert _table(out) == _table(reference)


# --- a worker of another version --------------------------------------------------------

def test_a_worker_of_another_uascma_version_is_refused_before_anything_is_stored(
        tmp_path, dask_processes):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL_SPEC)
    preload = dask_processes.root / "other_version.py"
    preload.write_text("import uascma\n\nuascma.__version__ = '0.0.0+other'\n")
    address = dask_processes.start_scheduler()
    dask_processes.add_worker("--preload", str(preload))
    dask_processes.wait_for_workers(1)
    run = _uascma("campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                  "--scheduler", address)
    _, err = run.communicate(timeout=PATIENCE_S)
    assert run.returncode == 2, err
    errors = [line for line in err.splitlines() if line.startswith("uascma: error: ")]
    assert len(errors) == 1 and "Traceback" not in err, err
    assert f"runs uascma 0.0.0+other and this process uascma {__version__}" in errors[0]
    assert "none of its results was stored" in errors[0]
    assert "other numerics" not in errors[0]  # its numerics are ours: only the version differs
    with open_existing(tmp_path / "c") as store:
        assert store.rows() == []


def test_a_worker_result_is_checked_on_the_version_and_the_numerics():
    ours = runner_module.worker_identity()
    assert runner_module._identity_refusal(ours, dict(ours), "w") is None
    other = dict(ours, uascma="9.9")
    assert "runs uascma 9.9 and this process" in runner_module._identity_refusal(
        ours, other, "w")
    numerics = dict(ours, numerics=dict(ours["numerics"], numba="0.1"))
    message = runner_module._identity_refusal(ours, numerics, "w")
    assert "other numerics" in message and "numba" in message
    assert "uascma numerics --env" in message
    # a mismatched worker does not compute the task at all
    called = []
    identity, _, result = runner_module._with_fingerprint(called.append, "t", other)
    assert identity == ours and result is None and called == []


# --- uascma numerics ---------------------------------------------------------------------

def test_numerics_prints_the_fingerprint_and_the_env_a_worker_needs(capsys):
    from uascma import numerics

    assert main(["numerics", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["fingerprint"] == numerics.fingerprint() and doc["uascma"] == __version__
    assert doc["digest"] == numerics.fingerprint_digest()
    assert main(["numerics"]) == 0
    assert numerics.fingerprint_digest() in capsys.readouterr().out
    assert main(["numerics", "--env"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == worker_env_lines()
    assert {line.split()[1].split("=")[0] for line in lines} == set(
        numerics.portable_settings())


def test_the_env_lines_give_a_fresh_process_the_portable_settings(tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", "UASCMA_NUMERICS")}
    env["PATH"] = f"{Path(_tool('uascma')).parent}{os.pathsep}{env.get('PATH', '')}"
    # NumPy imported first (as dask worker does), after the shell took the lines
    probe = ('eval "$(uascma numerics --env)"; exec "$1" -c "import numpy, json; '
             'from uascma import numerics; print(json.dumps(numerics.fingerprint()))"')
    done = subprocess.run(["bash", "-c", probe, "bash", sys.executable], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=PATIENCE_S, check=False)
    assert done.returncode == 0, done.stderr
    ours = subprocess.run([sys.executable, "-m", "uascma.cli", "numerics", "--json"], env=env,
                          capture_output=True, text=True, timeout=PATIENCE_S, check=True)
    assert json.loads(done.stdout) == json.loads(ours.stdout)["fingerprint"]


# --- --cluster ---------------------------------------------------------------------------

def test_cluster_option_runs_the_campaign_on_a_local_cluster_it_scales(tmp_path, capsys):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL_SPEC)
    run_campaign(load_spec(spec), tmp_path / "ref", workers=1)
    kwargs = {"n_workers": 0, "threads_per_worker": 1, "processes": True}
    code = main(["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                 "--cluster", "distributed.LocalCluster", "--cluster-kwargs", json.dumps(kwargs),
                 "--cluster-scale", "2"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert _table(tmp_path / "c") == _table(tmp_path / "ref")
    assert ", 2 workers" in err or ", 1 worker" in err, err


def test_a_cluster_spec_file_is_read_and_the_options_override_it(tmp_path):
    file = tmp_path / "cluster.toml"
    file.write_text('class = "distributed.LocalCluster"\nscale = 3\n\n'
                    '[kwargs]\nn_workers = 0\nprocesses = false\n')
    spec = parse_cluster_spec(str(file))
    assert (spec.class_path, spec.kwargs, spec.scale) == (
        "distributed.LocalCluster", {"n_workers": 0, "processes": False}, 3)
    spec = parse_cluster_spec(str(file), '{"processes": true, "threads_per_worker": 1}', 2)
    assert spec.kwargs == {"n_workers": 0, "processes": True, "threads_per_worker": 1}
    assert spec.scale == 2


def test_a_kubernetes_operator_spec_is_parsed(tmp_path):
    kwargs = {"name": "uascma", "image": "ghcr.io/example/uascma:0.1.0", "n_workers": 0,
              "resources": {"requests": {"cpu": "1", "memory": "2Gi"}},
              "env": {"OPENBLAS_CORETYPE": "Haswell"}}
    spec = parse_cluster_spec("dask_kubernetes.operator.KubeCluster", json.dumps(kwargs), 20)
    assert spec == ClusterSpec("dask_kubernetes.operator.KubeCluster", kwargs, 20,
                               "--cluster dask_kubernetes.operator.KubeCluster")
    try:
        import dask_kubernetes  # noqa: F401
    except ImportError:  # not installed here: resolving it says what to install
        with pytest.raises(UascmaError, match="pip install dask-kubernetes"):
            spec.resolve()


def _docs_toml(marker: str) -> str:
    text = (REPO / "docs" / "cluster.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, re.DOTALL)
    found = [b for b in blocks if marker in b]
    assert found, f"no TOML block with {marker} in docs/cluster.md"
    return found[0]


def test_the_documented_slurm_spec_builds_its_job_script_without_submitting(tmp_path):
    pytest.importorskip("dask_jobqueue")
    file = tmp_path / "slurm.toml"
    file.write_text(_docs_toml('"dask_jobqueue.SLURMCluster"'))
    spec = parse_cluster_spec(str(file))
    assert spec.scale is not None and spec.scale >= 1
    # here the job's scheduler listens on loopback (on a cluster: the nodes' interface)
    local = ClusterSpec(spec.class_path, {**spec.kwargs, "scheduler_options": {
        "host": "127.0.0.1", "dashboard_address": "127.0.0.1:0"}}, None, spec.origin)
    cluster = local.construct()  # not scaled: nothing is submitted
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    assert f"#SBATCH --cpus-per-task={spec.kwargs['cores']}" in script
    assert f"#SBATCH -t {spec.kwargs['walltime']}" in script
    assert 'eval "$(uascma numerics --env)"' in script  # the workers' numerics
    assert script.index("uascma numerics --env") < script.index("dask_worker")
    assert cluster.scheduler_address in script


@pytest.mark.parametrize("flags, fragment", [
    (["--cluster", "LocalCluster"], "expected a cluster class as module.Class"),
    (["--cluster", "no_such_module_xyz.Cluster"], "cannot import no_such_module_xyz"),
    (["--cluster", "dask_kubernetes_missing_xyz.KubeCluster"], "cannot import"),
    (["--cluster", "distributed.NoSuchCluster"], "distributed has no NoSuchCluster"),
    (["--cluster", "collections.OrderedDict"], "is not a Dask cluster class"),
    (["--cluster", "distributed.LocalCluster", "--cluster-kwargs", "{cores: 8}"],
     "--cluster-kwargs: not valid JSON"),
    (["--cluster", "distributed.LocalCluster", "--cluster-kwargs", "[8]"],
     "--cluster-kwargs: expected a JSON object"),
    (["--cluster", "distributed.LocalCluster", "--cluster-scale", "0"], "--cluster-scale"),
    (["--cluster-kwargs", "{}"], "--cluster-kwargs needs --cluster"),
    (["--cluster-scale", "2"], "--cluster-scale needs --cluster"),
    (["--cluster", "distributed.LocalCluster", "--scheduler", "tcp://127.0.0.1:8786"],
     "--scheduler and --cluster exclude each other"),
    (["--cluster", "distributed.LocalCluster", "--dask-local", "2"],
     "--dask-local and --cluster exclude each other"),
    (["--cluster", "distributed.LocalCluster", "--workers", "2"],
     "--workers and --cluster exclude each other"),
    (["--cluster", "distributed.LocalCluster", "--cluster-kwargs", '{"no_such_kw": 1}'],
     "distributed.LocalCluster(**{\"no_such_kw\": 1}) failed"),
])
def test_bad_cluster_options_are_one_line_before_anything(tmp_path, capsys, flags, fragment):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL_SPEC)
    code = main(["campaign", "run", str(spec), "--out", str(tmp_path / "c"), *flags])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    # a usage error (argparse's) or a refused value, one line either way
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(("uascma: error: ", "uascma campaign run: error: ")), err
    assert fragment in lines[0], lines[0]
    assert not (tmp_path / "c" / ResultStore.FILE).exists()


@pytest.mark.parametrize("content, fragment", [
    ('class = "distributed.LocalCluster"\nworkers = 2\n', "unknown key 'workers'"),
    ("scale = 2\n", "class: the cluster class's path"),
    ('class = "distributed.LocalCluster"\nscale = 0\n', "scale: the number of workers"),
    ('class = "distributed.LocalCluster"\nkwargs = 3\n', "kwargs: a table"),
    ('class = [\n', "not valid TOML"),
])
def test_a_bad_cluster_spec_file_is_one_line_naming_it(tmp_path, capsys, content, fragment):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL_SPEC)
    file = tmp_path / "cluster.toml"
    file.write_text(content)
    code = main(["campaign", "run", str(spec), "--out", str(tmp_path / "c"),
                 "--cluster", str(file)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and err.startswith("uascma: error: "), err
    assert fragment in err and "cluster.toml" in err, err


# --- the progress display ------------------------------------------------------------------

def test_the_worker_count_is_shown_after_the_counts_in_both_displays():
    plain = io.StringIO()
    bar = LazyBar("campaign c", stream=plain)
    bar.set_postfix("2 workers")
    bar(0, 10)
    bar.set_postfix("1 worker")
    bar(10, 10)
    bar.close()
    lines = plain.getvalue().splitlines()
    assert lines[0].startswith("campaign c: 0/10 tasks (0 %)") and lines[0].endswith(
        ", 2 workers")
    assert lines[-1].startswith("campaign c: 10/10 tasks (100 %)") and lines[-1].endswith(
        ", 1 worker")
    assert "\r" not in plain.getvalue()

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    term = Terminal()
    bar = LazyBar("campaign c", stream=term)
    bar(3, 10)
    bar.set_postfix("2 workers")
    bar.close()
    assert "3/10" in term.getvalue() and "2 workers" in term.getvalue()


@pytest.mark.parametrize("address, loopback", [
    ("tcp://127.0.0.1:8786", True), ("tcp://127.3.4.5:1", True), ("tcp://localhost:8786", True),
    ("tcp://[::1]:8786", True), ("tcp://10.0.0.5:8786", False),
    ("tcp://node12.cluster:8786", False), ("tls://192.168.1.2:8786", False),
    ("inproc://x", False),
])
def test_loopback_addresses(address, loopback):
    assert is_loopback(address) is loopback


def test_the_dashboard_link_is_printed_only_for_a_loopback_scheduler(caplog):
    class Client:
        dashboard_link = "http://HOST:8787/status"

        def scheduler_info(self):
            return {"services": {"dashboard": 8787}}

    for address, shown in (("tcp://127.0.0.1:8786", True), ("tcp://10.1.2.3:8786", False)):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="uascma.campaign"):
            DaskSession(Client(), None, address, 1.0)._show_dashboard()
        said = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
        assert (said == ["Dask dashboard: http://HOST:8787/status"]) is shown, (address, said)


def test_the_session_reports_the_live_worker_count_as_it_changes():
    counts = iter([2, 2, 1, 1, 2])

    class Client:
        def nthreads(self):
            return dict.fromkeys(range(next(counts)), 1)

    seen = []
    session = DaskSession(Client(), None, "tcp://127.0.0.1:1", 1.0, seen.append)
    for _ in range(5):
        session._check_workers(3)
    assert seen == [2, 1, 2]


def test_a_lost_scheduler_is_told_apart_from_a_task_failure():
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError

    class Client:
        status = "running"

    session = DaskSession(Client(), None, "tcp://127.0.0.1:1", 1.0)
    assert session._scheduler_lost(FutureCancelledError("k", "scheduler-connection-lost"))
    assert session._scheduler_lost(CommClosedError("in <TCP (closed)>"))
    assert not session._scheduler_lost(OSError("a task's own I/O error"))
    assert not session._scheduler_lost(KeyboardInterrupt())
    Client.status = "connecting"
    assert session._scheduler_lost(OSError("connection reset"))
