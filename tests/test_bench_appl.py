"""``benchmarks/bench_appl.py``: the table of our SARSOP against APPL's ``pomdpsol``.

The benchmark runs in a subprocess on models of ``tests/data`` only: ``--quick`` without APPL
(its columns say "not run"), and a run with a stand-in ``pomdpsol`` (a script that prints a
progress table and writes a one-vector APPL policy) beside a file our reader cannot read.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_appl.py"
DATA = REPO / "tests" / "data"
#: Tiger's optimal value at b0 (discount 0.95): exact value iteration gives [19.371353,
#: 19.371451] (tests/test_cli_pomdp.py), APPL's pomdpsol 19.3711 / 19.3721
TIGER_OPTIMUM = 19.3714
#: the 95 % interval's half-width in standard errors (the script's)
Z95 = 1.959964
#: how far the script's horizon may move a simulated return (its TRUNCATION)
TRUNCATION = 1e-3

_INTERVAL = re.compile(r"^(-?[\d.]+) \[(-?[\d.]+), (-?[\d.]+)\]$")


def _run(*args: str, env: dict[str, str] | None = None) -> str:
    base = {k: v for k, v in os.environ.items() if k != "APPL_POMDPSOL"}
    proc = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          env={**base, **(env or {})}, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc.stdout


def _rows(output: str) -> dict[str, list[str]]:
    """The table's rows by model label (the cells after the label)."""
    rows = {}
    for line in output.splitlines():
        if line.startswith("| ") and not line.startswith("| model"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def _bounds(cell: str) -> tuple[float, float]:
    lower, upper = (float(x) for x in cell.split(" / "))
    return lower, upper


def _return(cell: str) -> tuple[float, float]:
    """Mean and standard error of a return cell ``mean [low, high]``."""
    match = _INTERVAL.match(cell)
    assert match, cell
    mean, low, high = (float(x) for x in match.groups())
    assert low <= mean <= high
    assert abs((mean - low) - (high - mean)) < 2e-4  # a symmetric interval
    return mean, (high - low) / (2 * Z95)


def test_quick_run_without_appl_prints_consistent_bounds_and_returns(tmp_path):
    out = tmp_path / "table.md"
    output = _run("--quick", "--out", str(out))
    assert out.read_text() == output
    assert output.startswith("command: ")
    assert "load average before: " in output and "load average after: " in output
    assert "numpy " in output and "compile time excluded" in output
    rows = _rows(output)
    assert set(rows) == {"tiger.pomdp", "shuttle.95.POMDP", "4x3.95.POMDP", "paint.95.POMDP"}
    for label, (limit, ours, appl, ours_return, appl_return, leads, cpu) in rows.items():
        assert limit == "1"
        assert appl == "not run" and appl_return == "not run" and leads == "-", label
        ours_cpu, appl_cpu = cpu.split(" / ")
        assert float(ours_cpu) >= 0.0 and appl_cpu == "-", label
        lower, upper = _bounds(ours)
        assert lower <= upper, label
        # the policy's value lies in [lower, upper]: its sample mean within a few errors
        mean, error = _return(ours_return)
        assert lower - 4 * error - TRUNCATION <= mean <= upper + 4 * error + TRUNCATION, label
    lower, upper = _bounds(rows["tiger.pomdp"][1])
    assert abs(lower - TIGER_OPTIMUM) < 1e-2 and abs(upper - TIGER_OPTIMUM) < 1e-2
    mean, error = _return(rows["tiger.pomdp"][3])
    assert abs(mean - lower) <= 4 * error + TRUNCATION
    assert error > 0


FAKE_POMDPSOL = """\
import sys
args = sys.argv[1:]
model = args[-1]
policy = args[args.index("--output") + 1]
if "unreadable" in model:
    print("ERROR: cannot parse " + model)
    sys.exit(1)
print(" Time   |#Trial |#Backup |LBound    |UBound    |Precision  |#Alphas |#Beliefs  ")
print(" 0.01    0       0        -20        19.5       39.5        1        1")
print(" 0.50    5       12       -20        19.4       39.4        1        4")
with open(policy, "w") as fh:
    fh.write('<?xml version="1.0" encoding="ISO-8859-1"?>\\n<Policy version="0.1" '
             'type="value" model="m" >\\n<AlphaVector vectorLength="2" numObsValue="1" '
             'numVectors="1">\\n<Vector action="0" obsValue="0">-20 -20 </Vector>\\n'
             '</AlphaVector> </Policy>\\n')
"""


def test_appl_columns_come_from_pomdpsol_and_an_unreadable_model_gets_a_row(tmp_path):
    fake = tmp_path / "pomdpsol"
    fake.write_text(f"#!{sys.executable}\n" + textwrap.dedent(FAKE_POMDPSOL))
    fake.chmod(0o755)
    bad = tmp_path / "unreadable.pomdp"
    bad.write_text("discount: 0.95\nstates: oops\n")
    output = _run("--files", str(DATA / "tiger.pomdp"), str(bad), "--limits", "1",
                  "--episodes", "200", "--jobs", "1", "--work", str(tmp_path / "work"),
                  env={"APPL_POMDPSOL": str(fake)})
    rows = _rows(output)
    _, ours, appl, _, appl_return, leads, cpu = rows["tiger.pomdp"]
    # the stand-in's CPU time, measured from its process
    assert all(float(x) >= 0.0 for x in cpu.split(" / "))
    # the last row of the progress table, and the stand-in's policy (listen for ever: -20)
    assert appl == "-20.0000 / 19.4000"
    mean, error = _return(appl_return)
    assert abs(mean + 20.0) <= TRUNCATION and error < 1e-9
    assert leads == "ours"
    assert abs(_bounds(ours)[0] - TIGER_OPTIMUM) < 1e-2
    _, ours, appl, _, _, leads, _ = rows["unreadable.pomdp"]
    assert ours.startswith("our reader cannot read it")
    assert appl.startswith("APPL failed (exit 1)") and "cannot parse" in appl
    assert leads == "-"
