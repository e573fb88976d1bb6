"""``benchmarks/bench_sarsop_lower.py`` on the vendored aloha.10 for 1 s: a row per setting with
valid bounds at the 1 s mark and in the final summary (no timing asserted)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_BOUNDS = r"(-?[\d.]+) / (-?[\d.]+)"


def test_the_quick_curves():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_sarsop_lower.py"),
                           "--only", "aloha.10.POMDP", "--timeout", "1"],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    for label in ("no descent, tree only", "no descent, successors kept",
                  "descent, tree only (default)", "descent, successors kept"):
        row = next(line for line in lines if line.strip().startswith(label))
        at_1s = re.search(_BOUNDS, row)
        final = re.search(r"final " + _BOUNDS + r", (\d+) backups, (\d+) vectors", row)
        assert at_1s and final, row
        for lower, upper in (at_1s.groups(), final.groups()[:2]):
            # aloha.10's optimum lies within APPL's 30 s bounds, [535.073, 544.796]
            # (BENCHMARKS.md): a valid lower bound is below their upper, an upper above their lower
            assert 500.0 < float(lower) <= 544.796 and 535.073 <= float(upper) < 560.0
        assert int(final.group(3)) > 0 and int(final.group(4)) > 0
    assert any("pomdpsol at 30 s" in line for line in lines)
