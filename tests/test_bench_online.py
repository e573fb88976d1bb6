"""``benchmarks/bench_online.py --quick``: two Tiger episodes per planner with tiny budgets, its
table's rows and columns and the SARSOP reference (no timing or return asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_quick_table(tmp_path):
    out = tmp_path / "table.md"
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_online.py"),
                           "--quick", "--out", str(out)], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = [line for line in out.read_text().splitlines() if line.startswith("| Tiger")]
    assert [r.split("|")[2].strip() for r in rows] == ["sarsop", "pomcp", "despot", "pomcpow"]
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 9
        # SARSOP's bounds at b0 to 1e-3, overlapping APPL pomdpsol's [19.3711, 19.3721]
        lower, upper = (float(x) for x in cells[4].strip("[]").split(","))
        assert lower <= upper <= lower + 1e-3
        assert lower <= 19.3721 and upper >= 19.3711
        assert cells[6] in ("yes", "no")
        assert (cells[7] == "") == (cells[1] == "sarsop")  # paired against SARSOP's policy


def test_unknown_model_is_refused():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_online.py"),
                           "--models", "hallway", "--episodes", "1"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode != 0 and "unknown model 'hallway'" in proc.stderr


def _quick_budgets(tmp_path, *args: str) -> list[str]:
    """The budget column of a ``--quick`` run's Tiger rows, with ``args`` added."""
    out = tmp_path / "table.md"
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_online.py"),
                           "--quick", *args, "--out", str(out)], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = [line for line in out.read_text().splitlines() if line.startswith("| Tiger")]
    return [[c.strip() for c in r.strip("|").split("|")][2] for r in rows]


def test_a_time_budget_per_decision(tmp_path):
    """``--seconds``: every online planner searches for that wall time per decision (its row's
    budget says so), SARSOP's row stays offline."""
    assert _quick_budgets(tmp_path, "--seconds", "0.002", "--planners", "sarsop,despot") == \
        ["offline", "2 ms"]


def test_despot_s_scenarios_are_set_and_shown(tmp_path):
    assert _quick_budgets(tmp_path, "--planners", "despot", "--despot-scenarios", "20") == \
        ["10 trials, K 20"]
    bad = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_online.py"),
                          "--despot-scenarios", "0"], capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 2 and "--despot-scenarios must be at least 1" in bad.stderr


def test_a_bad_time_budget_is_refused():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_online.py"),
                           "--seconds", "-1"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2 and "--seconds must be a positive number" in proc.stderr
