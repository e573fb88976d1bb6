"""Plotting stays in :mod:`uascma.report` and leaves the caller's matplotlib alone.

Read from the source (an AST walk): no module of the package imports ``matplotlib.pyplot`` or
calls ``matplotlib.use`` (either would take over a notebook user's backend), and only
``uascma/report/`` imports matplotlib at all (every figure function lives there; the flight,
the case study and the campaigns write data). Then, in a fresh interpreter with a backend
chosen by the user (``MPLBACKEND=svg``), importing every report module and drawing figures
leaves that backend set and pyplot unimported, and the PNGs keep their size in pixels
(``figsize`` x dpi, what the figures were before they moved off pyplot).
"""

from __future__ import annotations

import ast
import functools
import json
import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "uascma"


def _matplotlib_uses(path: Path, root: Path = SRC) -> tuple[list[str], bool]:
    """(offending lines, imports matplotlib at all) of one source file under ``root``."""
    bad, uses = [], False
    text = path.read_text(encoding="utf-8")
    if "matplotlib" not in text and "pylab" not in text and "mpl_toolkits" not in text:
        return bad, uses  # nothing of matplotlib can be imported or called without its name
    for node in ast.walk(ast.parse(text, str(path))):
        where = f"{path.relative_to(root.parent)}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Import):
            for alias in node.names:
                uses |= alias.name.split(".")[0] in ("matplotlib", "mpl_toolkits")
                if alias.name in ("matplotlib.pyplot", "pylab"):
                    bad.append(f"{where}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom) and node.module:
            uses |= node.module.split(".")[0] in ("matplotlib", "mpl_toolkits")
            names = {a.name for a in node.names}
            if node.module in ("matplotlib.pyplot", "pylab") or (
                    node.module == "matplotlib" and names & {"pyplot", "use"}):
                bad.append(f"{where}: from {node.module} import {', '.join(sorted(names))}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "use" and isinstance(node.func.value, ast.Name)
              and node.func.value.id in ("matplotlib", "mpl")):
            bad.append(f"{where}: {node.func.value.id}.use(...)")
    return bad, uses


@functools.cache
def _package() -> dict[str, tuple[list[str], bool]]:
    return {f.relative_to(SRC).as_posix(): _matplotlib_uses(f) for f in sorted(SRC.rglob("*.py"))}


def test_no_module_imports_pyplot_or_switches_the_backend():
    assert len(_package()) > 50  # the walk sees the package
    assert [line for bad, _ in _package().values() for line in bad] == []


def test_only_report_modules_draw():
    drawing = {name for name, (_, uses) in _package().items() if uses}
    assert {"report/flight.py", "report/faults.py", "report/case_study.py"} <= drawing
    assert sorted(p for p in drawing if not p.startswith("report/")) == []


def test_the_rule_catches_what_it_forbids(tmp_path):
    """The AST check finds each forbidden form (so an empty result above means something)."""
    sub = tmp_path / "uascma"
    sub.mkdir()
    f = sub / "m.py"
    f.write_text("import matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
                 "from matplotlib import pyplot\n")
    bad, uses = _matplotlib_uses(f, sub)
    assert uses and len(bad) == 3


_PROBE = r"""
import importlib, json, pkgutil, struct, sys
from pathlib import Path
import matplotlib
import uascma.report

out = Path(sys.argv[1])
for m in pkgutil.walk_packages(uascma.report.__path__, "uascma.report."):
    importlib.import_module(m.name)
from uascma.report.campaign import rates_by_battery
from uascma.report.robustness import write_figures
from uascma.report.tmat import POLICY_STYLE, completion_vs_safety, reward_vs_pobs
from uascma.report.verify import tradeoff_figure

cells = [dict(battery=b, policy=p, p_obs=po, runs=10, errors=0, completion_rate=0.5,
              completion_ci=[0.4, 0.6], safe_rate=0.7, safe_ci=[0.6, 0.8], no_failure_rate=0.8,
              no_failure_ci=[0.7, 0.9], mean_reward=1.0,
              reward_sem=0.1, termination_rate=0.1)
         for b in "GM" for p in POLICY_STYLE for po in (0.8, 1.0)]
paths = [completion_vs_safety(cells, "G", out / "cvs.png"),
         reward_vs_pobs(cells, "G", out / "rvp.png"),
         rates_by_battery(cells, 0.8, out / "rbb.png"),
         tradeoff_figure([dict(p_failure=0.0, p_complete=0.5), dict(p_failure=0.1,
                                                                    p_complete=0.9)],
                         [dict(policy="noop", p_failure=0.2, p_complete=0.1)], out / "t.png",
                         battery="G")]
ind = {"S1": [0.1, 0.2], "ST": [0.2, 0.7], "S1_conf": [0.01, 0.01], "ST_conf": [0.02, 0.02]}
doc = {"sobol": {"parameters": ["a", "b"], "indices": {"output.completion": ind, "claim.c": ind,
                                                        "claim.d": {"ST": [0.9, 0.0]}}},
       "claims": {"c": {"fraction": 0.5}, "d": {"fraction": 1.0}}}
paths += write_figures(doc, out)
sizes = {p.name: list(struct.unpack(">II", p.read_bytes()[16:24])) for p in paths}
print(json.dumps({"pyplot": "matplotlib.pyplot" in sys.modules,
                  "backend": matplotlib.get_backend(), "sizes": sizes}))
"""


def test_drawing_keeps_the_users_backend_and_the_figure_sizes(tmp_path):
    env = dict(os.environ, MPLBACKEND="svg")
    run = subprocess.run([sys.executable, "-c", _PROBE, str(tmp_path)], env=env, check=True,
                         capture_output=True, text=True)
    doc = json.loads(run.stdout.splitlines()[-1])
    assert doc["pyplot"] is False
    assert doc["backend"] == "svg"
    # figsize (inches) x dpi of each figure: (13, 5.5) (both safety readings side by side) and
    # (7.5, 5.0) at 130, (15, 4.2) at 120 (completion and both readings), the trade-off
    # (7.5, 5.5) at 130, the heat map (10, 3.9) and the Sobol bars (12, 10) at 110
    assert doc["sizes"] == {"cvs.png": [1690, 715], "rvp.png": [975, 650],
                            "rbb.png": [1800, 504], "t.png": [975, 715],
                            "heatmap.png": [1100, 429], "sobol.png": [1320, 1100]}
