"""Reliability guarantees (docs/reliability.md): the folder lock, finite numbers, bounded sizes,
one error line for every bad input, corrupt stores and caches, unwritable outputs."""

from __future__ import annotations

import io
import json
import logging
import math
import os
import re
import sqlite3
import subprocess
import sys
import textwrap
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from uascma.cli import main
from uascma.errors import ConfigError, UascmaError

REPO = Path(__file__).resolve().parents[1]
ONE_ERROR = re.compile(r"\Auascma(?: [a-z -]+)?: error: [^\n]+\n\Z")


def run_main(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` in this process: exit code, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    return int(code), out.getvalue(), err.getvalue()


def assert_one_error(argv: list[str], fragment: str | None = None) -> str:
    code, _, err = run_main(argv)
    assert code == 2, err
    assert ONE_ERROR.match(err), err
    if fragment is not None:
        assert fragment in err, err
    return err


def uascma(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uascma.cli", *args], capture_output=True,
                          text=True, timeout=300, **kwargs)


TMAT_SPEC = """\
name = "{name}"
simulator = "tmat"
policies = ["noop", "true-mdp"]
p_obs = [0.9]
batteries = ["G"]
runs_per_cell = 400
master_seed = 7

[tmat]
steps = 50
runs_per_task = 100
"""


# --- the campaign lock: two real processes -------------------------------------------------

HOLDER = textwrap.dedent("""\
    import sys
    from uascma.campaign import load_spec, run_campaign

    def progress(event):  # called inside the lock, after the store is open
        if event.done == 0:
            print("holding", flush=True)
            sys.stdin.readline()  # hold the folder until the test says so (or kills us)

    run_campaign(load_spec(sys.argv[1]), sys.argv[2], progress=progress)
    print("finished", flush=True)
""")


def test_a_campaign_folder_is_locked_by_its_run(tmp_path):
    same = tmp_path / "same.toml"
    same.write_text(TMAT_SPEC.format(name="same"))
    other = tmp_path / "other.toml"
    other.write_text(TMAT_SPEC.format(name="other").replace("master_seed = 7", "master_seed = 8"))
    folder = tmp_path / "camp"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(same), str(folder)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        # this process is the second one: a run of the same spec is refused, naming the holder
        code, _, err = run_main(["campaign", "run", str(same), "--out", str(folder),
                                 "--workers", "1"])
        assert code == 2 and ONE_ERROR.match(err), err
        assert f"in use by pid {holder.pid} on " in err and "started" in err
        # a different spec with --force-new must not wipe the folder in use
        code, _, err = run_main(["campaign", "run", str(other), "--out", str(folder),
                                 "--force-new"])
        assert code == 2 and f"pid {holder.pid}" in err, err
        # status only reads: allowed while the run holds the folder
        code, out, err = run_main(["campaign", "status", str(folder), "--json"])
        assert code == 0, err
        assert json.loads(out)["name"] == "same"
    finally:
        holder.kill()  # a crash: the kernel drops the lock with the process
        holder.wait()
    # after the crash the folder is free; the resumed run (a third process) completes it
    resumed = uascma("campaign", "run", str(same), "--out", str(folder), "--workers", "1")
    assert resumed.returncode == 0, resumed.stderr
    with sqlite3.connect(folder / "results.sqlite") as db:
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT cell || run) FROM runs").fetchone() \
            == (800, 800)
        spec = json.loads(db.execute("SELECT value FROM meta WHERE key = 'spec'").fetchone()[0])
    assert spec["name"] == "same"  # the refused --force-new run changed nothing


def test_two_sweeps_cannot_share_a_folder(tmp_path):
    from uascma.lock import FolderLock

    with FolderLock(tmp_path / "sweep", what="campaign folder"):  # a sweep is a campaign
        err = uascma("tmat", "sweep", "--out", str(tmp_path / "sweep"), "--runs", "10",
                     "--policies", "noop", "--p-obs", "0.9", "--battery", "G")
    assert err.returncode == 2 and ONE_ERROR.match(err.stderr), err.stderr
    assert f"campaign folder is in use by pid {os.getpid()}" in err.stderr


def test_the_lock_is_released_on_exit_and_on_error(tmp_path):
    from uascma.lock import FolderBusyError, FolderLock

    with FolderLock(tmp_path):
        with pytest.raises(FolderBusyError, match="in use"):
            FolderLock(tmp_path).acquire()  # a second descriptor conflicts, even in-process
    with pytest.raises(RuntimeError):
        with FolderLock(tmp_path):
            raise RuntimeError("boom")
    FolderLock(tmp_path).acquire().release()


# --- corrupt stores, manifests, cell files and caches ---------------------------------------

@pytest.mark.parametrize("content", [b"", b"not a database at all" * 100,
                                     b"SQLite format 3\x00" + b"\xff" * 4000])
@pytest.mark.parametrize("command", ["status", "report", "compare", "calibrate", "run", "sweep"])
def test_a_corrupt_or_empty_store_is_one_error(tmp_path, content, command):
    folder = tmp_path / "camp"
    folder.mkdir()
    (folder / "results.sqlite").write_bytes(content)
    spec = tmp_path / "spec.toml"
    spec.write_text(TMAT_SPEC.format(name="x"))
    argv = {"status": ["campaign", "status", str(folder)],
            "report": ["report", str(folder)],
            "compare": ["compare", str(folder), str(folder)],
            "calibrate": ["calibrate", str(folder), "--out", str(tmp_path / "m.toml")],
            "run": ["campaign", "run", str(spec), "--out", str(folder), "--workers", "1"],
            "sweep": ["tmat", "sweep", "--out", str(folder), "--runs", "20", "--steps", "10",
                      "--policies", "noop", "--p-obs", "0.9", "--battery", "G"]}
    if command in ("run", "sweep") and content == b"":
        assert run_main(argv[command])[0] == 0  # an empty file is a new, empty store
        return
    assert_one_error(argv[command], str(folder))


def test_a_corrupt_reproduction_manifest_is_one_error(tmp_path):
    (tmp_path / "steps.json").write_text("{not json")
    assert_one_error(["reproduce", "--quick", "--out", str(tmp_path)],
                     str(tmp_path / "steps.json"))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "nan"])
def test_a_corrupt_cached_policy_is_rebuilt(tmp_path, caplog, damage):
    from uascma.policies import PolicySettings, make_policy

    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    first = make_policy("pomdp", p_obs=0.9, battery="G", settings=settings)
    (cached,) = (tmp_path / "policies").glob("*.npz")
    if damage == "truncate":
        cached.write_bytes(cached.read_bytes()[:100])
    elif damage == "garbage":
        cached.write_bytes(b"\x00" * 64)
    else:
        with np.load(cached) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["alphas"] = np.full_like(arrays["alphas"], np.nan)
        np.savez(cached.with_suffix(""), **arrays)  # numpy adds the .npz back
    caplog.clear()
    again = make_policy("pomdp", p_obs=0.9, battery="G", settings=settings)
    (warning,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warning.startswith(str(cached)) and warning.endswith("; solving the policy again")
    assert np.allclose(again.alpha.alphas, first.alpha.alphas)  # same solve, same vectors
    from uascma.pomdp.policy import AlphaVectorPolicy

    AlphaVectorPolicy.load(cached)  # the rebuilt entry is sound


# --- output locations, checked before the work ---------------------------------------------

def test_output_locations_are_checked_before_any_work(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = [
        (["solve", "mdp", "--out", str(a_file / "x.json")], str(a_file)),
        (["solve", "mdp", "--out", str(tmp_path)], "is a folder, not a file"),
        (["solve", "mdp", "--out", "/dev/null"], "not a regular file"),
        (["solve", "mdp", "--out", ""], "empty path"),
        (["export", "model", "--out", "/proc/uascma-test/model.npz"], "/proc/uascma-test"),
        (["tmat", "sweep", "--out", str(a_file), "--runs", "10"], "exists and is not a folder"),
        (["campaign", "run", str(REPO / "configs" / "quick.toml"), "--out",
          str(a_file / "sub")], str(a_file)),
        (["reproduce", "--quick", "--out", str(a_file)], "not a folder"),
        (["fly", "--out", str(a_file)], "not a folder"),
        (["case-study", "--out", str(a_file)], "not a folder"),
        (["solve", "pomdp", "--p-obs", "0.9", "--out", str(a_file / "p.npz")], str(a_file)),
        (["solve", "cmdp", "--max-failure", "0.01", "--tradeoff-figure", str(tmp_path)],
         "is a folder"),
    ]
    for argv, fragment in cases:
        code, out, err = run_main(argv)
        assert code == 2 and ONE_ERROR.match(err), (argv, err)
        assert fragment in err, (argv, err)
        assert out == "", (argv, out)  # refused before anything ran
    assert not (tmp_path / "x.json").exists()


def test_an_output_folder_is_created_with_its_parents(tmp_path):
    out = tmp_path / "a" / "b" / "policy.json"
    assert run_main(["solve", "mdp", "--out", str(out)])[0] == 0
    assert json.loads(out.read_text())["algorithm"] == "value_iteration"


# --- finite numbers -------------------------------------------------------------------------

def _edit(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text, count=1)
    assert n == 1, key
    return new


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
@pytest.mark.parametrize("loader, file, key", [
    ("uascma.hifi.config:load_config", "hifi.toml", "cell_capacity_ah"),
    ("uascma.hifi.config:load_config", "hifi.toml", "start_lat_deg"),
    ("uascma.hifi.diagnosis.faults:load_fault_config", "faults.toml", "paris_m"),
    ("uascma.hifi.contingency.config:load_landing_config", "landing.toml", "min_pad_radius_m"),
    ("uascma.model.config:load_model_config", "paper.toml", "C"),
])
def test_non_finite_config_numbers_are_refused(tmp_path, loader, file, key, value):
    import importlib

    module, name = loader.split(":")
    load = getattr(importlib.import_module(module), name)
    src = REPO / "src" / "uascma" / "configs"
    text = _edit((src / file).read_text(), key, value)
    path = tmp_path / file
    path.write_text(text)
    if file == "hifi.toml":
        (tmp_path / "hexacopter.toml").write_text((src / "hexacopter.toml").read_text())
    with pytest.raises(ConfigError, match=rf"{re.escape(str(path))}: [\w.]*{key}: "):
        load(path)


def test_a_huge_reward_weight_fails_fast_instead_of_spinning(tmp_path):
    text = (REPO / "src" / "uascma" / "configs" / "paper.toml").read_text()
    path = tmp_path / "big.toml"
    path.write_text(text.replace("FL = 0.408", "FL = 1e308", 1))
    for argv in (["solve", "mdp", "--config", str(path)],
                 ["solve", "mdp", "--algorithm", "pi", "--config", str(path)],
                 ["solve", "pomdp", "--p-obs", "0.9", "--solver", "qmdp", "--config", str(path)]):
        assert_one_error(argv, "beyond what a double can sum")


def test_a_diverging_residual_stops_the_solver():
    from uascma.pomdp.tabular import SolverError, check_residual

    check_residual(1e-3, "value iteration", 1)
    with pytest.raises(SolverError, match=r"value iteration diverged.*nan.*iteration 7"):
        check_residual(float("nan"), "value iteration", 7)


def test_json_output_is_strict():
    from uascma.io import dumps

    assert json.loads(dumps({"a": [1.5, {"b": 2}]})) == {"a": [1.5, {"b": 2}]}
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(UascmaError, match=r"out.json: a non-finite number .* at a\.1\.b"):
            dumps({"a": [0, {"b": bad}]}, what="out.json")


@pytest.mark.parametrize("argv, fragment", [
    (["fly", "--wind-speed", "inf"], "--wind-speed: 'inf' is not a finite number"),
    (["fly", "--wind-speed", "nan"], "not a finite number"),
    (["fly", "--seed", "-1"], "--seed: -1 is outside"),
    (["tmat", "run", "--policy", "noop", "--p-obs", "0.9", "--seed", "-5"], "--seed: -5"),
    (["tmat", "sweep", "--out", "x", "--p-obs", "0.9,,0.8"], "comma-separated list"),
    (["tmat", "sweep", "--out", "x", "--p-obs", "0.9,nan"], "not a finite number"),
    (["tmat", "sweep", "--out", "x", "--p-obs", "0.9,0.9"], "lists a value twice"),
    (["solve", "pomdp", "--p-obs", "0.9", "--precision", "nan"], "not a finite number"),
    (["verify", "--policy", "true-mdp", "--max-failure", "inf"], "not a finite number"),
    (["campaign", "run", "x.toml", "--out", "d", "--workers", "0"], "--workers: 0 is outside"),
])
def test_bad_numbers_on_the_command_line_are_usage_errors(argv, fragment):
    assert_one_error(argv, fragment)


# --- sizes ----------------------------------------------------------------------------------

def test_check_size_reports_the_request_and_the_limit():
    from uascma.validate import SizeLimitError, check_size

    check_size("ok", 10, 8, budget=100)
    with pytest.raises(SizeLimitError, match=r"cells: 1,000 x 8 bytes = 7.81 KiB exceeds the "
                                             r"memory budget 100 B \(at most 12;"):
        check_size("cells", 1000, 8, budget=100)


def test_the_memory_budget_comes_from_the_environment(monkeypatch):
    from uascma.validate import memory_budget_bytes, physical_memory_bytes

    monkeypatch.delenv("UASCMA_MEMORY_BUDGET", raising=False)
    assert memory_budget_bytes() == physical_memory_bytes() // 2
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "3G")
    assert memory_budget_bytes() == 3 * 2**30
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "lots")
    with pytest.raises(UascmaError, match="UASCMA_MEMORY_BUDGET='lots'"):
        memory_budget_bytes()


def test_a_pomdp_file_too_big_to_build_is_refused_before_allocating(tmp_path):
    path = tmp_path / "big.pomdp"
    path.write_text("discount: 0.9\nvalues: reward\nstates: 100000\nactions: 2\n"
                    "observations: 2\nT: * uniform\nO: * uniform\nR: * : * : * : * 1\n")
    err = assert_one_error(["solve", "pomdp", str(path)], "exceeds the memory budget")
    assert "100000 columns" in err


def test_counts_are_checked_against_the_budget(tmp_path, monkeypatch):
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "1M")
    assert_one_error(["tmat", "run", "--policy", "noop", "--p-obs", "0.9", "--runs", "100000"],
                     "100,000 runs kept in memory")
    assert_one_error(["verify", "--policy", "true-mdp", "--steps", "100000"],
                     "steps x 35 states")
    spec = tmp_path / "huge.toml"
    spec.write_text(TMAT_SPEC.format(name="huge").replace("runs_per_cell = 400",
                                                          "runs_per_cell = 100000000000"))
    assert_one_error(["campaign", "run", str(spec), "--out", str(tmp_path / "c")],
                     "exceeds the memory budget")
    assert not (tmp_path / "c" / "results.sqlite").exists()
    spec.write_text(TMAT_SPEC.format(name="huge").replace("runs_per_cell = 400",
                                                          "runs_per_cell = 1000000000000000"))
    assert_one_error(["campaign", "run", str(spec), "--out", str(tmp_path / "c")],
                     ": runs_per_cell: ")


def test_workers_default_to_and_warn_above_the_cores(caplog):
    from uascma.validate import worker_count

    cores = os.cpu_count() or 1
    assert worker_count(None) == cores
    assert worker_count(None, tasks=1) == 1
    assert not caplog.records
    assert worker_count(cores + 3) == cores + 3  # explicit: honoured, with a warning
    (warning,) = caplog.records
    assert warning.levelno == logging.WARNING and warning.getMessage().startswith("--workers")


def test_large_runs_stream_into_the_same_statistics(monkeypatch):
    from uascma.model.config import load_model_config
    from uascma.tmat import cell as sweep

    cell = sweep.CellSpec("obs-mdp", 0.8, "M")
    config = load_model_config()
    kept, records = sweep.run_cell(cell, runs=3000, steps=60, seed=11, config=config)
    assert records is not None
    monkeypatch.setattr(sweep, "STREAM_ABOVE_RUNS", 1000)
    streamed, none = sweep.run_cell(cell, runs=3000, steps=60, seed=11, config=config,
                                    batch_size=700)
    assert none is None  # nothing per run was kept
    for key, value in kept.items():
        if key == "elapsed_s":
            continue
        if isinstance(value, float):
            assert math.isclose(streamed[key], value, rel_tol=1e-12, abs_tol=1e-12), key
        elif isinstance(value, dict | list):
            assert np.allclose(list(streamed[key].values() if isinstance(value, dict) else
                                    streamed[key]),
                               list(value.values() if isinstance(value, dict) else value),
                               rtol=1e-12, atol=1e-12), key
        else:
            assert streamed[key] == value, key


# --- one error path -------------------------------------------------------------------------

@pytest.fixture()
def special_paths(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"name = '\xe9'\n")
    return {"folder": tmp_path, "fifo": fifo, "zero": Path("/dev/zero"), "deep": deep,
            "latin": latin, "missing": tmp_path / "missing.toml"}


@pytest.mark.parametrize("kind", ["folder", "fifo", "zero", "deep", "latin", "missing"])
@pytest.mark.parametrize("command", [["model", "info", "--config"],
                                     ["campaign", "run", "--out", "OUT"],
                                     ["fly", "--config"], ["fly", "--faults-config"],
                                     ["solve", "pomdp"]])
def test_bad_config_paths_are_one_error(special_paths, kind, command):
    path = str(special_paths[kind])
    if command[0] == "solve":
        argv = ["solve", "pomdp", path, "--solver", "qmdp"]
    elif command[0] == "campaign":
        argv = ["campaign", "run", path, "--out", str(special_paths["folder"] / "out")]
    else:
        argv = [*command, path]
    assert_one_error(argv, path)


def test_a_broken_pipe_is_silent_not_a_traceback():
    proc = subprocess.Popen([sys.executable, "-m", "uascma.cli", "model", "info", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader went away (``| head -1``) before the output was written
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert err == "", err  # like a Unix tool: nothing on stderr ...
    assert proc.returncode in (0, 141)  # ... and 128 + SIGPIPE (a small output may fit first)

    class Closed(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    err_buf = io.StringIO()
    with redirect_stdout(Closed()), redirect_stderr(err_buf):
        code = main(["model", "info", "--json"])
    assert code == 141 and err_buf.getvalue() == ""


def test_dask_local_binds_loopback(monkeypatch):
    from dask import distributed

    from uascma.campaign import runner

    seen = {}

    class FakeCluster:
        def __init__(self, **kwargs):
            seen.update(kwargs)
            raise RuntimeError("stop here")

    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    with pytest.raises(RuntimeError, match="stop here"):
        list(runner._execute_dask(None, [None], None, 1))  # (fn, tasks, scheduler, dask_local)
    assert seen["host"] == "127.0.0.1"
    assert seen["dashboard_address"].startswith("127.0.0.1:")


# --- vendored benchmark files ---------------------------------------------------------------

def test_vendored_benchmark_files_are_the_shared_ones():
    from benchfiles import BENCHMARKS, VENDORED

    table = (VENDORED / "SOURCES.md").read_text()
    vendored = sorted(p.name for p in VENDORED.iterdir() if p.suffix.lower() == ".pomdp"
                      and p.name != "tiger.pomdp")  # tiger.pomdp is the project's own
    assert len(vendored) == 13
    for name in vendored:
        assert f"| {name} |" in table, name  # every vendored file has its source and licence
        shared = BENCHMARKS / name
        if shared.is_file():
            assert shared.read_bytes() == (VENDORED / name).read_bytes(), name
    # the large ones, gzipped: the same bytes unpacked (or the shared set's own gzip file)
    import gzip

    packed = sorted(p.name for p in VENDORED.iterdir() if p.name.lower().endswith(".pomdp.gz"))
    assert len(packed) == 9
    for name in packed:
        assert f"| {name} |" in table, name
        shared, original = BENCHMARKS / name, BENCHMARKS / name.removesuffix(".gz")
        if shared.is_file():
            assert shared.read_bytes() == (VENDORED / name).read_bytes(), name
        elif original.is_file():
            assert gzip.decompress((VENDORED / name).read_bytes()) == original.read_bytes(), name
    assert (VENDORED / "LICENSES" / "Apache-2.0-zmdp.txt").is_file()
    assert (VENDORED / "LICENSES" / "MIT-POMDPFiles.jl.txt").is_file()
