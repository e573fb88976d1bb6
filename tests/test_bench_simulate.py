"""``benchmarks/bench_simulate.py``: the sparse simulator's table against the dense one's."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_simulate.py"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          cwd=REPO)


def test_quick_run_gives_two_estimates_that_agree_per_model():
    proc = _run("--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line for line in proc.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| model")]
    assert [r.split("|")[1].strip() for r in rows] == ["tiger.pomdp", "4x3.95.POMDP"]
    for row in rows:
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        _, states, vectors, dense, t_dense, sparse, t_sparse, ratio = cells
        assert int(states) > 0 and int(vectors) > 0
        (m_d, se_d), (m_s, se_s) = ((float(x) for x in c.split(" ± ")) for c in (dense, sparse))
        # two independent estimates of the same policy's return
        assert abs(m_d - m_s) <= 4 * math.hypot(se_d, se_s) + 1e-9, row
        assert float(t_dense) >= 0 and float(t_sparse) >= 0 and ratio.endswith("x")
    assert "load average before" in proc.stdout and "load average after" in proc.stdout


def test_an_unknown_model_is_refused_with_exit_2():
    proc = _run("--models", "no-such.pomdp")
    assert proc.returncode == 2 and "no-such.pomdp" in proc.stderr
