"""``benchmarks/bench_planner.py`` on two queries, one repeat: its table and its check that the
box search and the compiled search find the whole lattice's paths (no timing asserted)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_quick_table():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_planner.py"),
                           "--repeats", "1", "--queries", "2"],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = [line for line in proc.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| piece")]
    assert len(rows) == 6
    for row in rows:
        _, before, now, ratio = (c.strip() for c in row.strip("|").split("|"))
        assert float(before) >= 0.0 and float(now) >= 0.0
        assert ratio == "-" or re.fullmatch(r"\d+x", ratio)
    assert "whole lattice's (770,880 nodes)" in proc.stdout
    assert "same paths: 2 of 2" in proc.stdout
