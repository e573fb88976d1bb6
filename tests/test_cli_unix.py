"""The command line as a Unix tool: help on every option, no abbreviations, unknown options
named first, a silent broken pipe, progress fit for a terminal and for a log file, environment
variables checked, options that would do nothing refused."""

from __future__ import annotations

import argparse
import fcntl
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from uascma import envvars
from uascma.cli import main
from uascma.cli.app import EXIT_BROKEN_PIPE, build_parser
from uascma.cli.common import LazyBar, format_json
from uascma.errors import UascmaError

ROOT = Path(__file__).resolve().parents[1]
#: generous: only so that a hung child cannot hang the suite
TIMEOUT_S = 600


def run_main(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error(capsys, argv: list[str], *needles: str) -> str:
    """Run ``argv`` in-process: exit code 2 and one line ``uascma...: error: ...`` holding
    every needle; returns that line."""
    code, _, err = run_main(capsys, argv)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- the parser ---------------------------------------------------------------------------

def _parsers(parser: argparse.ArgumentParser, path: str = "uascma"):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in action._choices_actions}
            for name, sub in action.choices.items():
                assert helps.get(name), f"{path} {name}: the subcommand has no help"
                yield from _parsers(sub, f"{path} {name}")


_FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._StoreConstAction)


def test_every_option_and_positional_has_help_and_names_its_default():
    problems = []
    for path, parser in _parsers(build_parser()):
        assert parser.allow_abbrev is False, path
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction | argparse._VersionAction
                          | argparse._SubParsersAction):
                continue
            name = f"{path} {'/'.join(action.option_strings) or action.dest}"
            text = action.help or ""
            if not text.strip():
                problems.append(f"{name}: no help")
            # an on/off flag's default is its absence; any other default is stated
            elif (action.default is not None and not isinstance(action, _FLAGS)
                  and "%(default)" not in text and "default" not in text.lower()):
                problems.append(f"{name}: the help does not say the default "
                                f"{action.default!r}")
    assert not problems, "\n".join(problems)


def test_options_are_never_abbreviated(capsys):
    one_error(capsys, ["solve", "mdp", "--algo", "vi"],
              "unrecognized arguments: --algo", "did you mean --algorithm?")


def test_an_unknown_option_is_reported_first_with_a_close_match(capsys):
    line = one_error(capsys, ["tmat", "run", "--pobs", "0.8"], "--pobs", "did you mean --p-obs?")
    assert "required" not in line
    one_error(capsys, ["tmat", "run", "--policy", "map-mdp", "--pobs=0.8"], "--pobs")
    one_error(capsys, ["--bogus", "model", "info"], "unrecognized arguments: --bogus")
    line = one_error(capsys, ["model", "info", "--zzzzzz"], "unrecognized arguments: --zzzzzz")
    assert "did you mean" not in line


def test_negative_numbers_are_values_not_options(capsys):
    one_error(capsys, ["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--seed", "-1"],
              "--seed", "outside")


# --- broken pipe --------------------------------------------------------------------------

def test_a_closed_pipe_stops_the_command_silently_with_exit_141():
    """``uascma model info --json | head -1``: the reader goes away after one line."""
    read_fd, write_fd = os.pipe()
    fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, 4096)  # smaller than the output (12 kB)
    proc = subprocess.Popen([sys.executable, "-m", "uascma.cli", "model", "info", "--json"],
                            stdout=write_fd, stderr=subprocess.PIPE)
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as reader:
        assert reader.readline().strip() == b"{"
    _, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == EXIT_BROKEN_PIPE == 141
    assert err == b""


# --- progress -----------------------------------------------------------------------------

def test_progress_not_on_a_terminal_is_plain_lines_at_a_modest_rate(tmp_path):
    log = tmp_path / "stderr.log"
    with log.open("wb") as fh:
        done = subprocess.run(
            [sys.executable, "-m", "uascma.cli", "tmat", "sweep", "--out", str(tmp_path / "sw"),
             "--runs", "20", "--steps", "10", "--policies", "true-mdp,noop,map-mdp",
             "--p-obs", "0.9,0.8,0.7", "--battery", "G,M,P"],
            stdout=subprocess.PIPE, stderr=fh, timeout=TIMEOUT_S, check=False)
    assert done.returncode == 0, log.read_text()
    text = log.read_text()
    assert "\r" not in text
    lines = [line for line in text.splitlines() if line.startswith("tmat sweep:")]
    # 27 tasks: a line at every 10 % (3 tasks), the first and the last: 11 at most
    assert 2 <= len(lines) <= 11, text
    assert lines[-1].startswith("tmat sweep: 27/27 tasks (100 %)")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_lines_go_above_the_bar_on_a_terminal():
    stream = _Terminal()
    bar = LazyBar("campaign quick", stream=stream)
    bar(0, 150)
    bar.write("POMDP policy 1/15: SARSOP at P_o 0.9")
    bar(30, 150)
    bar.close()
    out = stream.getvalue()
    assert "\r" in out  # a tqdm bar, redrawn in place
    before, line, after = out.partition("POMDP policy 1/15: SARSOP at P_o 0.9\n")
    assert line, out
    assert "0/150" in before  # the bar was drawn, then cleared for the line ...
    assert "30/150" in after  # ... and drawn again below it


def test_the_plain_display_prints_its_last_state_at_close():
    stream = io.StringIO()
    bar = LazyBar("robustness", unit="model", stream=stream)
    for done in range(0, 1001):
        bar(done, 1000)
    bar.write("a log line")
    bar.close()
    lines = stream.getvalue().splitlines()
    assert lines[-2] == "a log line" or lines[-1] == "a log line"
    progress = [line for line in lines if line.startswith("robustness:")]
    assert len(progress) == 11  # 0 %, 10 %, ..., 100 %
    assert progress[-1].startswith("robustness: 1000/1000 models (100 %)")
    # the rate, once something is done (models per second here, or seconds per model)
    assert re.search(r", [0-9.e+]+ (models/s|s/model)", progress[-1]), progress[-1]


# --- JSON ---------------------------------------------------------------------------------

def test_long_lists_are_compact_in_json_output():
    doc = {"policy": "true-mdp", "actions": [[float(t), "NoOp"] for t in range(1, 179)],
           "p": [0.1, 0.2], "sites": [{"id": 1, "x": 2.0}], "nested": {"a": [[1, [2]]]}}
    text = format_json(doc)
    assert json.loads(text) == doc
    lines = text.splitlines()
    assert '    [1.0, "NoOp"],' in lines  # one line a record
    assert len(lines) < 200
    assert '  "p": [0.1, 0.2],' in lines
    with pytest.raises(UascmaError, match="non-finite"):
        format_json({"x": [float("nan")]})


# --- environment variables ----------------------------------------------------------------

@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    for var in envvars.VARIABLES:
        monkeypatch.delenv(var.name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_an_empty_variable_is_unset_and_tilde_is_expanded(clean_env, monkeypatch):
    home = clean_env / "home"
    monkeypatch.setenv("UASCMA_CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", "  ")
    assert envvars.cache_dir() == home / ".cache" / "uascma"
    monkeypatch.setenv("XDG_CACHE_HOME", str(clean_env / "xdg"))
    assert envvars.cache_dir() == clean_env / "xdg" / "uascma"
    monkeypatch.setenv("UASCMA_CACHE_DIR", "~/x")
    assert envvars.cache_dir() == home / "x"
    monkeypatch.setenv("UASCMA_MISSION_CACHE", "")
    monkeypatch.setenv("UASCMA_KERNEL_CACHE", "~/k")
    from uascma import aot
    from uascma.hifi import mission_cache

    assert mission_cache.cache_folder() == home / "x" / "missions"
    assert aot.kernel_folder() == home / "k"
    monkeypatch.setenv("UASCMA_MISSION_CACHE", "off")
    assert mission_cache.cache_folder() is None
    monkeypatch.setenv("UASCMA_AOT", "")
    assert aot.enabled() is False
    aot.use_cli_default()  # empty counts as unset: the command line's default applies
    assert aot.enabled() is True


@pytest.mark.parametrize(("name", "value", "allowed"), [
    ("UASCMA_CACHE_DIR", "~no-such-user-here/x", "cannot expand"),
    ("XDG_CACHE_HOME", "relative/cache", "absolute path"),
    ("UASCMA_AOT", "maybe", "expected 0 or 1"),
    ("UASCMA_COMPILE_NOTICE", "2", "expected 0 or 1"),
    ("UASCMA_MEMORY_BUDGET", "lots", "positive size"),
    ("UASCMA_MEMORY_BUDGET", "-1G", "positive size"),
    ("NUMBA_NUM_THREADS", "0", "whole number >= 1"),
    ("NUMBA_OPT", "99", "0, 1, 2, 3 or max"),
    ("NUMBA_THREADING_LAYER", "xx", "expected one of"),
])
def test_a_bad_variable_is_one_error_naming_it(clean_env, monkeypatch, capsys, name, value,
                                               allowed):
    monkeypatch.setenv(name, value)
    one_error(capsys, ["model", "info"], f"{name}={value!r}", allowed)
    assert not (clean_env / "policies").exists() and not (clean_env / "uascma").exists()


def test_the_memory_budget_applies_to_fly(monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "1K")
    one_error(capsys, ["fly", "--json"], "exceeds the memory budget 1 KiB",
              "UASCMA_MEMORY_BUDGET")


def test_the_flight_log_is_checked_against_the_budget(monkeypatch):
    from uascma.hifi.vehicle.flight import new_log
    from uascma.validate import SizeLimitError

    assert new_log(10, 3).shape == (10, 3)
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "1K")
    with pytest.raises(SizeLimitError, match="flight log of 1,000 rows x 30 columns"):
        new_log(1000, 30)


def test_dask_settings_are_checked_before_a_dask_run(monkeypatch, capsys, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "camp"
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT", "garbage")
    one_error(capsys, ["campaign", "run", str(ROOT / "configs" / "quick.toml"), "--out",
                       str(out), "--dask-local", "1"],
              "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT='garbage'", "time span")
    assert not out.exists()
    monkeypatch.delenv("DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT")
    bad = tmp_path / "dask"
    bad.mkdir()
    (bad / "bad.yaml").write_text("a: [1,\n")
    monkeypatch.setenv("DASK_CONFIG", str(bad))
    # a fresh interpreter: dask reads DASK_CONFIG at import
    done = subprocess.run([sys.executable, "-m", "uascma.cli", "campaign", "run",
                           str(ROOT / "configs" / "quick.toml"), "--out", str(out),
                           "--dask-local", "1"], capture_output=True, text=True,
                          timeout=TIMEOUT_S, check=False)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "DASK_CONFIG" in done.stderr, done.stderr
    assert not out.exists()


# --- options that would do nothing ----------------------------------------------------------

@pytest.mark.parametrize(("argv", "flag"), [
    (["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--pomcp-sims", "10"],
     "--pomcp-sims"),
    (["tmat", "run", "--policy", "true-mdp", "--p-obs", "0.9", "--pomcp-belief=exact"],
     "--pomcp-belief"),
    (["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--sarsop-timeout", "3"],
     "--sarsop-timeout"),
    (["tmat", "sweep", "--out", "sw", "--policies", "map-mdp", "--pomcp-seconds", "1"],
     "--pomcp-seconds"),
    (["fly", "--pomcp-sims", "10"], "--pomcp-sims"),
    (["fly", "--policy", "true-mdp", "--pomcp-rollout", "random"], "--pomcp-rollout"),
    (["verify", "--policy", "true-mdp", "--p-obs", "0.9"], "--p-obs"),
    (["verify", "--policy", "noop", "--max-failure", "0.1"], "--max-failure"),
    (["solve", "cmdp", "--max-failure", "0.1", "--monte-carlo-runs", "5"],
     "--monte-carlo-runs"),
])
def test_an_option_that_would_do_nothing_is_refused(capsys, tmp_path, monkeypatch, argv, flag):
    monkeypatch.chdir(tmp_path)
    one_error(capsys, argv, f"{flag}:")


def test_solve_pomdp_refuses_cma_options_with_a_pomdp_file(capsys, tmp_path):
    path = tmp_path / "t.pomdp"
    path.write_text("discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\n"
                    "T: * identity\nO: * uniform\nR: * : * : * : * 1\n")
    one_error(capsys, ["solve", "pomdp", str(path), "--battery", "P"], "--battery:", "t.pomdp")
    one_error(capsys, ["solve", "pomdp", str(path), "--solver", "qmdp", "--precision", "0.1"],
              "--precision:", "sarsop")
    code, out, _ = run_main(capsys, ["solve", "pomdp", str(path), "--solver", "qmdp"])
    assert code == 0 and out.startswith("qmdp:")


def test_compare_refuses_out_with_json(capsys, tmp_path, monkeypatch):
    import uascma.report.compare as compare

    monkeypatch.setattr(compare, "campaign_summaries", lambda _folder: ({}, None))
    monkeypatch.setattr(compare, "comparison_rows", lambda _a, _b: [{"cell": 1}])
    one_error(capsys, ["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json", "--out",
                       str(tmp_path / "t.md")], "--out:", "without --json")
    assert not (tmp_path / "t.md").exists()


# --- configs --------------------------------------------------------------------------------

def test_a_low_voltage_event_on_a_pack_the_vehicle_lacks_is_a_config_error(capsys, tmp_path):
    text = (ROOT / "src" / "uascma" / "configs" / "faults.toml").read_text()
    lines = []
    in_table = False
    for line in text.splitlines():
        if line.startswith("["):
            in_table = line.strip() == "[low_voltage_event]"
        if in_table and line.startswith("enabled"):
            line = "enabled = true"
        if in_table and line.startswith("pack"):
            line = "pack = 3"
        lines.append(line)
    bad = tmp_path / "faults.toml"
    bad.write_text("\n".join(lines) + "\n")
    one_error(capsys, ["fly", "--faults-config", str(bad)], "low_voltage_event.pack",
              "[1, 2]", "got 3")


# --- the repository -------------------------------------------------------------------------

def test_the_readme_commands_outputs_are_ignored_by_git():
    ignored = set((ROOT / ".gitignore").read_text().split())
    for name in ("reproduce/", "quick/", "quick-hifi/", "paper-hifi/", "paper/", "sweep/",
                 "flight/", "case/", "paper-run/", "cma.npz", "cma.pomdp", "sensitivity.png"):
        assert f"/{name}" in ignored, name


def test_every_variable_is_in_the_docs_table():
    text = (ROOT / "docs" / "cli.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    for name in [v.name for v in envvars.VARIABLES] + list(envvars.NUMBA_VARIABLES):
        assert any(f"`{name}`" in row.split("|")[1] for row in rows), name


def test_the_package_reads_environment_variables_only_through_envvars():
    """``os.environ.get``, ``os.getenv`` and ``os.environ[...]`` reads live in uascma.envvars
    alone (writes for child processes and copies of the environment are fine)."""
    import re

    read = re.compile(r"os\.environ\.get\(|os\.getenv\(|in os\.environ|=\s*os\.environ\[")
    offenders = []
    for path in (ROOT / "src" / "uascma").rglob("*.py"):
        if path.name == "envvars.py":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if read.search(line):
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not offenders, "\n".join(offenders)
