"""Start-up: the command line imports the heavy modules in the command that needs them.

Behavioural, no wall-clock limit: a fresh interpreter runs the command and reports which of the
heavy packages ended up in ``sys.modules`` (``benchmarks/bench_startup.py`` times it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "numba", "matplotlib", "shapely", "uascma.hifi.vehicle.flight",
         "uascma.pomdp.sarsop")

_PROBE = """
import contextlib, io, json, sys
from uascma.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
heavy = %r
print(json.dumps(sorted({m for m in sys.modules for h in heavy
                         if m == h or m.startswith(h + ".")} & set(heavy))))
"""


def imported_heavy(*argv: str, heavy: tuple[str, ...] = HEAVY,
                   env: dict[str, str] | None = None) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE % (heavy,), *argv], check=True,
                         capture_output=True, text=True, env=env).stdout
    return json.loads(out.splitlines()[-1])


@pytest.mark.parametrize("argv", [("--help",), ("--version",), ("fly", "--help"),
                                  ("tmat", "run", "--help"), ("case-study", "--help"),
                                  ("verify", "--help"), ("solve", "pomdp", "--help")])
def test_help_imports_nothing_heavy(argv):
    assert imported_heavy(*argv) == []


def test_model_info_needs_numpy_only():
    assert imported_heavy("model", "info", "--json") == ["numpy"]


def test_bad_argument_imports_nothing_heavy():
    assert imported_heavy("tmat", "run", "--policy") == []


def test_lazy_packages_still_export_their_names():
    import uascma
    import uascma.hifi

    assert callable(uascma.fly) and callable(uascma.hifi.generate_wind)
    from uascma.hifi import FlightSim, Trajectory

    assert FlightSim.__module__ == "uascma.hifi.vehicle.flight"
    assert Trajectory.__module__ == "uascma.hifi.vehicle.trajectory"
    with pytest.raises(AttributeError):
        uascma.hifi.no_such_name  # noqa: B018
    from uascma.analysis.verify import VERIFIABLE_POLICIES as FROM_VERIFY
    from uascma.names import POLICY_NAMES, VERIFIABLE_POLICIES
    from uascma.policies import POLICY_NAMES as FROM_POLICIES

    assert FROM_POLICIES is POLICY_NAMES and FROM_VERIFY is VERIFIABLE_POLICIES
    assert set(VERIFIABLE_POLICIES) < set(POLICY_NAMES)


def test_a_flight_of_a_cached_mission_imports_no_planner_stats_or_sparse(uascma_cache):
    """A flight of a cached mission never plans, so SciPy's ndimage, sparse and csgraph (the
    planner's) and scipy.stats stay out of it: together they were 0.6 s of the warm ``fly``'s
    1.9 s (BENCHMARKS.md, start-up). numba itself imports scipy.linalg at its first call."""
    env = dict(os.environ, UASCMA_CACHE_DIR=str(uascma_cache))
    argv = ("fly", "--battery", "G", "--seed", "1", "--json")
    heavy = ("scipy.stats", "scipy.sparse", "scipy.ndimage", "matplotlib", "uascma.pomdp.sarsop",
             "uascma.hifi.vehicle.flight")
    imported_heavy(*argv, heavy=heavy, env=env)  # plans the mission into the cache if need be
    assert imported_heavy(*argv, heavy=heavy, env=env) == ["uascma.hifi.vehicle.flight"]
