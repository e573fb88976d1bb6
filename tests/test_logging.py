"""The library logs and the command line shows it; one progress-callback type.

The library's notices and warnings are :mod:`logging` records of the ``uascma.*`` loggers and
nothing on stderr until a program configures logging; ``uascma`` sends them to stderr as
``uascma: LEVEL: message``, notices and up by default, with ``-v`` debug records too, with
``-q`` warnings and errors only. Every public function that reports progress takes a
:data:`uascma.progress.ProgressCallback` and calls it with :class:`ProgressEvent` values.
"""

from __future__ import annotations

import inspect
import json
import logging
import os
import subprocess
import sys

import pytest

import uascma
import uascma.cli.model as cli_model
from uascma import jitcache, progress
from uascma.cli import main
from uascma.progress import ProgressEvent

PATIENCE_S = 600  # only so that a hung child cannot hang the suite


# --- the library logs --------------------------------------------------------------------------

def test_the_package_logger_has_a_null_handler_and_no_level():
    root = logging.getLogger("uascma")
    assert any(isinstance(h, logging.NullHandler) for h in root.handlers)
    assert root.level == logging.NOTSET  # the program decides


def test_a_library_warning_is_a_record_not_a_line_on_stderr(caplog, capsys):
    from uascma.validate import worker_count

    cores = os.cpu_count() or 1
    with caplog.at_level(logging.WARNING, logger="uascma"):
        assert worker_count(cores + 2) == cores + 2
    (record,) = [r for r in caplog.records if r.name == "uascma.validate"]
    assert record.levelno == logging.WARNING
    assert record.getMessage() == (f"--workers {cores + 2} is more than the {cores} cores of "
                                   "this machine; the workers will share them")
    assert capsys.readouterr().err == ""  # no program configured logging: nothing printed


def test_a_program_sees_the_librarys_records_once_it_configures_logging():
    code = ("import logging, os\n"
            "logging.basicConfig(format='%(name)s %(levelname)s %(message)s')\n"
            "from uascma.validate import worker_count\n"
            "worker_count((os.cpu_count() or 1) + 1)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=PATIENCE_S, check=True)
    assert done.stderr.startswith("uascma.validate WARNING --workers ")
    silent = subprocess.run([sys.executable, "-c", code.replace(
        "logging.basicConfig(format='%(name)s %(levelname)s %(message)s')\n", "")],
        capture_output=True, text=True, timeout=PATIENCE_S, check=True)
    assert silent.stderr == ""  # no lastResort output: the NullHandler takes the records


# --- the command line shows them: -v, -q --------------------------------------------------------

def _noisy(args):
    """A command whose library calls log at three levels (and print one line of output)."""
    from uascma.model.config import load_model_config
    from uascma.validate import worker_count

    load_model_config()  # a debug record: the config read
    logging.getLogger("uascma.campaign.store").info("a notice")
    worker_count((os.cpu_count() or 1) + 1)  # a warning
    print("the output")
    return 0


@pytest.fixture
def noisy(monkeypatch):
    monkeypatch.setattr(cli_model, "_cmd_model_info", _noisy)  # the handler `model info` runs


@pytest.mark.parametrize(("options", "levels"), [
    ([], ["notice", "warning"]),
    (["-v"], ["debug", "notice", "warning"]),
    (["--verbose"], ["debug", "notice", "warning"]),
    (["-q"], ["warning"]),
    (["--quiet"], ["warning"]),
])
def test_verbose_and_quiet_choose_what_reaches_stderr(noisy, capsys, options, levels):
    assert main([*options, "model", "info"]) == 0
    out, err = capsys.readouterr()
    assert out == "the output\n"
    lines = err.splitlines()
    assert [ln.split(": ")[1] for ln in lines] == levels, err
    assert all(ln.startswith("uascma: ") for ln in lines)
    assert "uascma: notice: a notice" in lines or "notice" not in levels
    assert any(ln.startswith("uascma: warning: --workers ") for ln in lines)
    if "debug" in levels:
        assert lines[0].startswith("uascma: debug: model config ")


def test_the_command_leaves_the_loggers_as_it_found_them(noisy, capsys):
    root = logging.getLogger("uascma")
    handlers = list(root.handlers)
    root.setLevel(logging.ERROR)
    try:
        assert main(["-v", "model", "info"]) == 0
        assert root.level == logging.ERROR and root.handlers == handlers
    finally:
        root.setLevel(logging.NOTSET)
    capsys.readouterr()
    assert not jitcache._state["hushed"]


def test_verbose_and_quiet_are_one_choice_before_the_command(capsys):
    assert main(["-v", "-q", "model", "info"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["model", "info", "-q"]) == 2  # a global option, not the command's
    assert "-q" in capsys.readouterr().err


def test_the_global_quiet_is_not_solve_pomdps_quiet(capsys):
    from uascma.cli.app import _command_words
    from uascma.cli.common import given_options

    # solve pomdp refuses its own --quiet with another solver: the global one is not it
    words = ["--quiet", "solve", "pomdp", "--solver", "qmdp"]
    assert "--quiet" not in given_options(_command_words(words))
    assert "--quiet" in given_options(_command_words([*words, "--quiet"]))
    assert main(["solve", "pomdp", "--solver", "qmdp", "--quiet"]) == 2
    assert "--quiet: only --solver sarsop takes it" in capsys.readouterr().err


def test_quiet_hushes_the_compile_notice_unless_asked_for(monkeypatch):
    monkeypatch.setattr(sys, "stderr", _Terminal())
    monkeypatch.delenv(jitcache.ENV, raising=False)
    assert jitcache._wanted()
    jitcache.hush()
    try:
        assert not jitcache._wanted()
        monkeypatch.setenv(jitcache.ENV, "1")  # "always" stays always
        assert jitcache._wanted()
    finally:
        jitcache.hush(False)


class _Terminal:
    def isatty(self) -> bool:
        return True

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


def test_the_real_handler_in_a_process():
    env = {k: v for k, v in os.environ.items() if k != jitcache.ENV}
    env[jitcache.ENV] = "0"

    def run(*options):
        done = subprocess.run([sys.executable, "-m", "uascma.cli", *options, "model", "info",
                               "--json"], capture_output=True, text=True, env=env,
                              timeout=PATIENCE_S, check=True)
        assert json.loads(done.stdout)["n_states"] == 112  # the output, untouched
        return done.stderr.splitlines()

    assert run() == []
    (line,) = run("-v")
    assert line.startswith("uascma: debug: model config ") and "paper.toml" in line
    assert run("-q") == []


# --- one progress-callback type ----------------------------------------------------------------

def _progress_functions():
    from uascma.analysis import fit, robustness
    from uascma.campaign import runner, tmat_sweep
    from uascma.reproduce import counterfactuals, pipeline
    from uascma.tmat import cell

    return [runner.run_campaign, tmat_sweep.run_sweep, cell.run_cell,
            robustness.run_robustness, pipeline.reproduce, counterfactuals.run_counterfactuals,
            fit.fit, fit.local_sensitivity, fit.profile]


@pytest.mark.parametrize("fn", _progress_functions(), ids=lambda f: f.__qualname__)
def test_every_progress_taking_function_takes_the_one_callback_type(fn):
    param = inspect.signature(fn).parameters["progress"]
    assert param.default is None
    assert param.annotation == "ProgressCallback | None"
    assert fn.__globals__["ProgressCallback"] is progress.ProgressCallback


def test_no_other_public_function_takes_a_progress_callback_of_another_type():
    import importlib
    import pkgutil

    names = {f"{f.__module__}.{f.__qualname__}" for f in _progress_functions()}
    found = set()
    for info in pkgutil.walk_packages(uascma.__path__, "uascma."):
        if info.name == "uascma.progress" or info.name.startswith(
                ("uascma.cli", "uascma.envs", "uascma.mavlink")):
            continue  # the type's own helpers; the command line's; optional extras
        module = importlib.import_module(info.name)
        for name, fn in vars(module).items():
            if name.startswith("_") or not inspect.isfunction(fn) or \
                    fn.__module__ != info.name:
                continue
            if "progress" in inspect.signature(fn).parameters:
                found.add(f"{fn.__module__}.{fn.__qualname__}")
    assert found == names


def test_the_campaign_runner_and_a_streamed_cell_call_it_with_events(tmp_path, monkeypatch):
    from uascma.campaign.tmat_sweep import run_sweep, sweep_spec
    from uascma.tmat import cell

    events: list[ProgressEvent] = []
    spec = sweep_spec(runs=40, steps=20, seed=3, policies=["noop", "true-mdp"], p_obs=[0.9],
                      batteries=["G"])
    run_sweep(spec, tmp_path / "sweep", progress=events.append)
    assert events and all(isinstance(e, ProgressEvent) for e in events)
    assert {(e.step, e.unit) for e in events} == {("campaign", "task")}
    assert events[0].done == 0 and events[-1].done == events[-1].total == 2

    events.clear()
    monkeypatch.setattr(cell, "STREAM_ABOVE_RUNS", 10)  # stream (and report) a small cell
    cell.run_cell(cell.CellSpec("noop", 0.9, "G"), runs=30, steps=20, seed=1, batch_size=10,
                  progress=events.append)
    assert events == [ProgressEvent("tmat cell", d, 30, "run") for d in (10, 20, 30)]


def test_relabel_names_the_step_a_pipeline_runs():
    seen: list[ProgressEvent] = []
    relabelled = progress.relabel(seen.append, "hifi")
    assert progress.relabel(None, "hifi") is None
    assert relabelled is not None
    progress.report(relabelled, "campaign", 3, 8, "task")
    progress.report(None, "campaign", 3, 8)  # no callback: nothing to call
    assert seen == [ProgressEvent("hifi", 3, 8, "task")]


def test_the_command_lines_bar_takes_the_events(tmp_path):
    from uascma.cli.common import campaign_progress_bar

    bar, callback = campaign_progress_bar("campaign c")
    plain = (tmp_path / "err").open("w")
    bar.stream = plain
    callback(ProgressEvent("campaign", 0, 4))
    callback(ProgressEvent("campaign", 4, 4))
    bar.close()
    plain.close()
    lines = (tmp_path / "err").read_text().splitlines()
    assert lines[0].startswith("campaign c: 0/4 tasks") and lines[-1].startswith(
        "campaign c: 4/4 tasks (100 %)")


def test_a_fit_check_calls_it_once_per_parameter():
    from uascma.analysis.fit import FIT_BOUNDS, FingerprintSettings, profile
    from uascma.configio import packaged_config_path, read_toml

    events: list[ProgressEvent] = []
    profile(read_toml(packaged_config_path("paper-fit.toml")),
            FingerprintSettings(runs_per_cell=5), points=2, progress=events.append)
    names = list(FIT_BOUNDS)
    assert [(e.step, e.done, e.total, e.unit) for e in events] == [
        ("profile", i, len(names), "parameter") for i in range(1, len(names) + 1)]
    assert all(e.note.startswith(f"{name}: ") for e, name in zip(events, names, strict=True))


def test_reproduces_display_takes_the_events(tmp_path, monkeypatch, capsys):
    """``uascma reproduce`` shows each step's campaign from the events the pipeline sends (the
    pipeline replaced by one that only reports)."""
    import uascma.reproduce as reproduce_module
    from uascma.hifi import compiled_flight

    def fake_reproduce(out, **options):
        for step in ("tmat", "hifi"):
            options["progress"](ProgressEvent(step, 0, 2))
            options["log"](f"{step} is running")
            options["progress"](ProgressEvent(step, 2, 2))
        return out / "report.html"

    monkeypatch.setattr(compiled_flight, "prebuild", lambda: None)
    monkeypatch.setattr(reproduce_module, "reproduce", fake_reproduce)
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [ln.split(",")[0] for ln in err] == [
        "tmat campaign: 0/2 tasks (0 %)", "tmat is running", "tmat campaign: 2/2 tasks (100 %)",
        "hifi campaign: 0/2 tasks (0 %)", "hifi is running", "hifi campaign: 2/2 tasks (100 %)"]
