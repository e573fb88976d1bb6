"""``benchmarks/bench_contingency.py --quick``: its table and its check that the fault flight
flown with the compiled planner is the reference planner's (no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_quick_table():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_contingency.py"),
                           "--quick"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = [line for line in proc.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| planner")]
    assert [r.split("|")[1].split()[0] for r in rows] == ["reference", "compiled"]
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        wall, landasap, chute = (float(c) for c in cells[1:4])
        assert wall > 0.0 and landasap > 0.0 and chute > 0.0
        assert cells[4].endswith("%")
    assert "same flights: True" in proc.stdout
