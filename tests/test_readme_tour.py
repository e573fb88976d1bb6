"""The README's tour, command by command: each ``$ uascma ...`` line runs, and what the README
shows of it is what it produces (the output lines it quotes, the JSON keys and values, the files
it names).

Each command of the tour is in exactly one of two tables: ``DEFAULT`` (run in the default suite,
as written or at a quick size stated beside it) and ``SLOW`` (campaigns, sweeps and flights with
the CMA in the loop: run as written by ``pytest -m slow``, in README order in one folder, since
the later ones read the earlier ones' campaigns). ``test_every_tour_command_is_classified``
fails when the README gains a command that neither table holds.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from uascma.cli import main

REPO = Path(__file__).resolve().parents[1]
TEXT = (REPO / "README.md").read_text()
COMMANDS = [re.split(r"\s+#\s", line[2:])[0].strip() for line in TEXT.splitlines()
            if line.startswith("$ uascma ")]

#: README command -> (the arguments run instead, why); None: run as written
DEFAULT: dict[str, tuple[str, str] | None] = {
    "uascma model info": None,
    "uascma solve mdp": None,
    "uascma solve mdp --explain 'N|NF|MM0|G|RM0'": None,
    "uascma solve mdp --json --algorithm pi": None,
    "uascma export model --out cma.npz": None,
    "uascma sensitivity --out sensitivity.png": None,
    "uascma solve pomdp --p-obs 0.8 --battery P": (
        "solve pomdp --p-obs 0.8 --battery P --timeout 5",
        "SARSOP to its default precision takes tens of seconds; 5 s shows the progress table"),
    "uascma solve pomdp examples/tiger.pomdp --solver fib --json": (
        f"solve pomdp {REPO / 'examples' / 'tiger.pomdp'} --solver fib --json",
        "the README runs from the repository root; the test from a temporary folder"),
    "uascma export pomdp --p-obs 0.8 --out cma.pomdp": None,
    "uascma tmat run --policy map-mdp --p-obs 0.8 --battery P --runs 5000": None,
    "uascma fly --battery G --seed 1 --json": None,
    "uascma fly --spall-time 161 --spall-rotor 2 --json": None,
    "uascma verify --policy true-mdp --battery P --json": None,
    "uascma solve cmdp --max-failure 1e-3 --battery P --tradeoff-figure tradeoff.png": None,
    "uascma fit check --config paper-fit --runs-per-cell 500": None,
    "uascma tmat run --policy pomcp --p-obs 0.8 --battery P --runs 24 --steps 60": None,
    "uascma model info --config bad.toml": None,
}

#: README command -> (the arguments run instead, why) or None; run by ``-m slow``, in this order
SLOW: dict[str, tuple[str, str] | None] = {
    "uascma tmat sweep --out sweep/": None,
    "uascma campaign run configs/quick.toml --out quick/ --workers 2": None,
    "uascma campaign status quick/": None,
    "uascma report quick/": None,
    "uascma campaign export quick/ --format parquet": None,
    "uascma campaign run configs/quick.toml --out quick/ --scheduler tcp://HOST:8786": (
        "campaign run configs/quick.toml --out quick/ --dask-local 2",
        "no Dask scheduler at HOST: the README's alternative, a local cluster"),
    "uascma campaign run configs/quick-hifi.toml --out quick-hifi/": None,
    "uascma campaign run configs/paper-hifi.toml --out paper-hifi/": None,
    "uascma reproduce --out paper/": None,
    "uascma claims paper/": None,
    "uascma claims paper/ --json": None,
    "uascma reproduce --out paper/ --counterfactuals": (
        "reproduce --out paper/ --counterfactuals --only no-low-voltage",
        "the eight paper-size variants take about an hour on 2 cores; one of them, against the "
        "paper-size run above, shows the runner and its matrix"),
    "uascma fly --battery M --seed 2 --out flight/": None,
    "uascma fly --random-faults --battery-fade both --p-obs 0.8 --seed 7 --out flight/": None,
    "uascma fly --policy map-mdp --p-obs 0.8 --battery P --random-faults --seed 3 --json": None,
    "uascma case-study --out case/": None,
    "uascma calibrate quick-hifi/ --out calibrated.toml": None,
    "uascma compare quick/ quick-hifi/ --labels matrix,hifi": None,
    "uascma fit run --out fit/": None,
    "uascma robustness configs/robustness.toml --out robustness/": None,
    "uascma fly --policy pomcp --p-obs 0.8 --battery P --random-faults --seed 3 --json": None,
}

#: what each command leaves in its folder, as the README names it
FILES = {
    "uascma export model --out cma.npz": ["cma.npz"],
    "uascma sensitivity --out sensitivity.png": ["sensitivity.png"],
    "uascma export pomdp --p-obs 0.8 --out cma.pomdp": ["cma.pomdp"],
    "uascma solve cmdp --max-failure 1e-3 --battery P --tradeoff-figure tradeoff.png":
        ["tradeoff.png"],
    "uascma tmat sweep --out sweep/": ["sweep/results.csv"],
    "uascma campaign run configs/quick.toml --out quick/ --workers 2": ["quick/results.sqlite"],
    "uascma report quick/": ["quick/report/report.html", "quick/report/summary.md"],
    "uascma campaign export quick/ --format parquet": ["quick/export/manifest.json",
                                                      "quick/export/runs"],
    "uascma campaign run configs/quick-hifi.toml --out quick-hifi/":
        ["quick-hifi/results.sqlite"],
    "uascma reproduce --out paper/": ["paper/report.html", "paper/summary.md"],
    "uascma fly --battery M --seed 2 --out flight/": ["flight"],
    "uascma case-study --out case/": ["case/flight.json"],
    "uascma calibrate quick-hifi/ --out calibrated.toml": ["calibrated.toml"],
}

#: the commands the README shows failing, with their exit code
FAILING = {"uascma model info --config bad.toml": 2}
#: output the README shows that depends on the machine (timings)
MACHINE = re.compile(r"\d+\.\d+ s\b|wall_s|realtime")


def _shown(command: str) -> list[str]:
    """The output lines the README shows under ``$ command`` (until the next ``$`` or fence)."""
    block = TEXT.split(f"$ {command}", 1)[1].split("\n$ ", 1)[0].split("```", 1)[0]
    return [ln.strip() for ln in block.splitlines()[1:] if ln.strip() and ln.strip() != "..."]


def _args(command: str, table: dict) -> list[str]:
    sub = table[command]
    return shlex.split(sub[0] if sub else command.removeprefix("uascma "))


def _write_bad_config(folder: Path) -> None:
    """The README's ``bad.toml``: the paper's config with the SF row of motor health summing to
    1.000191."""
    text = (REPO / "src" / "uascma" / "configs" / "paper.toml").read_text()
    row = "SF = { NF = 0.0, SF = 0.997191, JF = 0.002809 }"
    assert row in text
    (folder / "bad.toml").write_text(text.replace(row, "SF = { NF = 0.0, SF = 0.997382, "
                                                       "JF = 0.002809 }"))


def _check_output(command: str, out: str, err: str) -> None:
    shown = _shown(command)
    printed = out + err
    json_doc = None
    if "--json" in command and out.lstrip().startswith("{"):
        json_doc = json.loads(out)
    for line in shown:
        if MACHINE.search(line):
            continue
        pair = re.fullmatch(r'"(\w+)": (.*?),?', line)
        if json_doc is not None and pair:  # a JSON key the README shows, with its value
            key, value = pair.groups()
            assert key in json_doc, (command, key)
            assert json_doc[key] == json.loads(value), (command, key, json_doc[key])
        elif line not in ("{", "}"):
            assert line in printed, (command, line)


def _check_files(command: str, folder: Path) -> None:
    for name in FILES.get(command, []):
        assert (folder / name).exists(), (command, name)
    if command == "uascma export model --out cma.npz":  # the arrays the README lists
        with np.load(folder / "cma.npz") as z:
            assert {"T", "R", "available", "discount", "states", "actions"} <= set(z.files)
            assert z["T"].shape == (4, 112, 112) and z["R"].shape == (112, 4)


def _run(command: str, table: dict, folder: Path, capsys) -> None:
    if command == "uascma model info --config bad.toml":
        _write_bad_config(folder)
    args = _args(command, table)
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert code == FAILING.get(command, 0), (command, err)
    _check_output(command, out, err)
    _check_files(command, folder)


def test_every_tour_command_is_classified():
    assert len(COMMANDS) == len(set(COMMANDS))
    assert set(DEFAULT).isdisjoint(SLOW)
    assert sorted(COMMANDS) == sorted([*DEFAULT, *SLOW])


@pytest.mark.parametrize("command", list(DEFAULT))
def test_tour_command(command, tmp_path, monkeypatch, capsys, uascma_cache):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    _run(command, DEFAULT, tmp_path, capsys)


@pytest.mark.slow
def test_slow_tour_commands_as_written(tmp_path_factory, monkeypatch, capsys, uascma_cache):
    """The campaigns, sweeps, reproduce and CMA flights of the tour, at the README's sizes, in
    one folder (``configs/`` linked there as the README's commands find it at the root)."""
    folder = tmp_path_factory.mktemp("tour")
    (folder / "configs").symlink_to(REPO / "configs")
    monkeypatch.chdir(folder)
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    for command in SLOW:
        _run(command, SLOW, folder, capsys)
