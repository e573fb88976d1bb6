"""The flight's compiled kernels (uascma.hifi.compiled_flight): the table matches the kernels
and what the command line's flights pass them, and a flight with the built module is the JIT's
flight bit for bit, in a process that never imports numba (nor SciPy, once the mission and the
wind's filters are in the mission cache)."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys

import pytest

from oracles import require_c_compiler
from uascma import aot
from uascma.hifi import compiled_flight as CF

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu


def _kernel(module: str, name: str) -> aot.Kernel:
    import importlib

    k = getattr(importlib.import_module(module), name)
    assert isinstance(k, aot.Kernel), f"{module}.{name}"
    return k


@pytest.mark.parametrize("table", [CF.PARAMETERS, CF.WARM_PARAMETERS])
def test_the_tables_name_each_parameter_of_the_kernels(table):
    for (module, name), (ret, params) in table.items():
        assert module in CF.MODULES
        want = list(inspect.signature(_kernel(module, name).py_func).parameters)
        assert [p for p, _ in params] == want, f"{module}.{name}"
        aot.parse_signature(f"{ret}({', '.join(CF.type_text(t) for _, t in params)})")
        for _, t in params:  # a record's fields, by name, in its class's order
            if not isinstance(t, str):
                assert [f for f, _ in t[1]] == list(aot.record_class(t[0])._fields), t[0]


RECORD = """
import contextlib, io, json, sys
import numba
from uascma import aot
from uascma.cli.app import main

seen = {}
plain = aot.Kernel.__call__

def record(self, *args):  # a Kernel is called through __call__ only from Python
    key = f"{self.__module__}.{self.__name__}"
    seen.setdefault(key, set()).add(tuple(str(numba.typeof(a)) for a in args))
    return plain(self, *args)

aot.Kernel.__call__ = record
with contextlib.redirect_stdout(io.StringIO()):
    main(["fly", "--battery", "G", "--seed", "1", "--json"])
    main(["fly", "--battery", "P", "--seed", "2", "--spall-time", "40", "--json"])
    main(["fly", "--battery-fade", "power", "--seed", "3", "--random-faults", "--json"])

# the executive's Terminate (uascma.cma.executive._terminate): the descent from a flight's state
from uascma.hifi.contingency.parachute import parachute_descent
from uascma.hifi.fault_flights import fly_with_faults
flown = {}
fly_with_faults(None, battery="M", seed=6, setup=lambda sim, mon, mission: flown.update(sim=sim))
sim = flown["sim"]
parachute_descent(sim.position_m + [0.0, 0.0, 60.0], sim.velocity_m_s, sim.airframe,
                  wind_m_s=sim.wind_mean_m_s, heightmap=sim.heightmap)
# the executive's LandASAP and LandPract re-plans: the city planner's compiled lattice search
from uascma.hifi.config import load_config
from uascma.hifi.mission import build_mission
planner = build_mission(load_config()).city_planner
mid = sim.plan.positions[len(sim.plan.positions) // 2]
node = planner._entry(mid, "start")
planner._search_compiled(node, node)
print(json.dumps({k: sorted(v) for k, v in seen.items()}))
"""


def test_every_kernel_a_flight_calls_from_python_is_an_entry_with_its_types():
    """The command line's flights (faults, IMM, prognosis, a jam, fades, a parachute descent, a
    city-planner search) flown with the JIT: each kernel called from Python is an entry, with
    those exact types."""
    env = dict(os.environ, UASCMA_AOT="0")
    done = subprocess.run([sys.executable, "-c", RECORD], env=env, capture_output=True,
                          text=True, check=True)
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    entries = {f"{m}.{n}": sig for (m, n), sig in CF.ENTRIES.items()}
    assert set(seen) == set(entries)  # no entry that no flight calls, no call that is not one
    for key, calls in seen.items():
        args = aot.numba_signature(entries[key]).args
        assert calls == [[str(a) for a in args]], key


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The flight bundle built into a folder of this module's (numba's cache: the suite's)."""
    require_c_compiler("the compiled flight kernels' tests")
    folder = tmp_path_factory.mktemp("flight-kernels")
    env = dict(os.environ, UASCMA_KERNEL_CACHE=str(folder))
    subprocess.run([sys.executable, "-m", "uascma.aot", CF.__name__], env=env, check=True)
    return folder


FLY = """
import contextlib, io, sys
from uascma.cli.app import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    main(sys.argv[1:])
print(out.getvalue())
print("numba imported:", "numba" in sys.modules, file=sys.stderr)
print("scipy imported:", "scipy" in sys.modules, file=sys.stderr)
"""


def _fly(folder, on: bool, *args: str) -> tuple[dict, str]:
    env = dict(os.environ, UASCMA_AOT="1" if on else "0", UASCMA_KERNEL_CACHE=str(folder),
               UASCMA_COMPILE_NOTICE="1")
    done = subprocess.run([sys.executable, "-c", FLY, "fly", *args, "--json"], env=env,
                          capture_output=True, text=True, check=True)
    summary = json.loads(done.stdout)
    for k in ("wall_s", "realtime_factor"):
        summary.pop(k)
    return summary, done.stderr


@pytest.mark.parametrize("args", [
    ("--battery", "G", "--seed", "1"),
    ("--battery", "P", "--seed", "4", "--spall-time", "30", "--spall-rotor", "3"),
    ("--battery-fade", "both", "--seed", "5", "--random-faults", "--wind-speed", "9"),
])
def test_a_flight_with_the_built_kernels_is_the_jit_flight(built, args):
    _fly(built, True, *args)  # the mission and the wind's filters into the mission cache
    with_aot, err_aot = _fly(built, True, *args)
    with_jit, err_jit = _fly(built, False, *args)
    assert with_aot == with_jit
    assert "numba imported: False" in err_aot and "numba imported: True" in err_jit
    if args[1] == "G":  # the mission and the wind filters came from the cache: no SciPy at all
        assert "scipy imported: False" in err_aot
    assert "compiling kernels" not in err_aot  # built already: loaded, not rebuilt


def test_the_build_used_its_warm_kernels(built):
    (manifest,) = built.glob("flight-*/manifest.json")
    doc = json.loads(manifest.read_text())
    assert doc["warm_unused"] == []  # the WARM signatures are the ones fault_segment calls
    assert doc["entries"] == [".".join(k) for k in CF.ENTRIES]
