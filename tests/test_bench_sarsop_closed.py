"""``benchmarks/bench_sarsop_closed.py``: the pruned and the closed set's greedy policies.

The script's ``--quick`` run (a subprocess, models of ``tests/data`` and one CMA cell): its
table has a row per model, the closed set holds the pruned one, and each return's interval is
consistent with its own figures, and the closed policy's return reaches its lower bound within 3
standard errors and what the truncation leaves. (Whether the pruned set's does depends on the
search: before the trials' descent backups its policy on aloha.10 earned about half its bound;
with them, within a few standard errors of it, so that is not asserted.)
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_sarsop_closed.py"
#: the 95 % interval's half-width in standard errors (the script's)
Z95 = 1.96

_INTERVAL = re.compile(r"^(-?[\d.]+) \[(-?[\d.]+), (-?[\d.]+)\]$")


def test_the_quick_table():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = {cells[0]: cells[1:] for line in proc.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| model")
            for cells in [[c.strip() for c in line.strip("|").split("|")]]}
    assert set(rows) == {"4x3.95.POMDP", "aloha.10.POMDP", "cma_p0.6_P"}
    for model, (vectors, bounds, horizon, pruned, closed, differ, _) in rows.items():
        n_pruned, n_closed = (int(v) for v in vectors.split(" / "))
        assert 0 < n_pruned <= n_closed, model
        lower, upper = (float(v) for v in bounds.split(" / "))
        assert lower <= upper
        tail = float(re.fullmatch(r"\d+ \((.+)\)", horizon).group(1))
        for interval in (pruned, closed):
            mean, lo, hi = (float(v) for v in _INTERVAL.match(interval).groups())
            assert lo <= mean <= hi
        assert 0.0 <= float(differ.rstrip(" %")) <= 100.0
        mean, lo, hi = (float(v) for v in _INTERVAL.match(closed).groups())
        standard_error = (hi - lo) / (2 * Z95)
        # the closed policy earns its bound: within 3 standard errors and the truncation
        assert mean + 3 * standard_error + tail >= lower, model
