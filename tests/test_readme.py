"""The README's commands run: the two set-up commands' targets and the tour's fast commands."""

import re
import shlex
from pathlib import Path

import pytest

from uascma.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text()
COMMANDS = [re.split(r"\s+#\s", line[2:])[0].strip() for line in TEXT.splitlines()
            if line.startswith("$ uascma ")]

#: commands the suite does not run, and why
SLOW_OR_EXTERNAL = {
    "tmat sweep": "the full sweep takes minutes (the sweep is tested small in test_cli_tmat)",
    "campaign run": "solves SARSOP policies (campaigns are tested in test_campaign)",
    "reproduce": "minutes to hours (tested small in test_reproduce)",
    "campaign status": "needs the campaign above",
    "report": "needs the campaign above",
    "Tiger.pomdp": "needs a file in the working directory (test_cli_pomdp solves Tiger)",
    "bad.toml": "illustrates an error (test_config covers it)",
    "--random-faults": "covered by the hifi CLI tests",
    "--out flight/": "covered by the hifi CLI tests",
    "solve pomdp --p-obs 0.8 --battery P": "a SARSOP solve of tens of seconds",
    "calibrate quick-hifi/": "needs the campaign above (test_calibrate calibrates a store)",
    "compare quick/": "needs two campaigns (test_campaign compares two)",
    "fit run": "a search of minutes (test_fit checks what it wrote: configs/paper-fit.toml)",
    "robustness configs/": "a sweep of ~40 min (test_robustness runs a tiny one)",
}


def test_readme_opens_with_the_two_commands():
    block = TEXT.split("## Two commands", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    lines = [ln for ln in block.splitlines() if ln and not ln.startswith("#")]
    assert lines[0].endswith(".venv/bin/uascma reproduce --quick --out reproduce")
    assert lines[1].endswith(".venv/bin/python -m pytest -q")
    ci = (README.parent / ".ci" / "run").read_text()
    assert lines[1] in ci  # CI runs exactly the README's test command


@pytest.mark.parametrize("command", COMMANDS)
def test_tour_command_runs(command, tmp_path, monkeypatch, capsys):
    for marker, why in SLOW_OR_EXTERNAL.items():
        if marker in command:
            pytest.skip(why)
    monkeypatch.chdir(tmp_path)
    args = shlex.split(command)[1:]
    assert main(args) == 0, command
    out = capsys.readouterr().out
    shown = TEXT.split(f"$ {command}", 1)[1].split("\n$ ", 1)[0].split("```", 1)[0]
    # where the README shows output lines, the command prints them (timings aside)
    for line in shown.splitlines()[1:]:
        line = line.strip()
        if line and line != "..." and not re.search(r"\d+\.\d+ s\b|wall_s|realtime", line):
            assert line in out, (command, line)
