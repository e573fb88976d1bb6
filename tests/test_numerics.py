"""The portable numerics switch (uascma.numerics): what it sets, when, and what it guarantees.

The guarantee (docs/reproducibility.md): on x86-64 CPUs with AVX2 and FMA, the portable mode gives
the same bits whatever CPU model computes, because NumPy's dispatch is capped below AVX-512 and
numba's kernels do not depend on the CPU model numba targets. The last test checks that across
processes: numba targeting the host and a generic CPU, NumPy native and portable.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

from uascma import numerics
from uascma.errors import UascmaError

pytestmark = pytest.mark.cross_cpu


def _fresh(code: str, **env: str) -> str:
    """stdout of ``code`` in a fresh interpreter with ``env`` added (and the numerics
    variables and numba's CPU target cleared first, so that the mode and ``env`` decide)."""
    cleared = ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", numerics.ENV, "NUMBA_CPU_NAME",
               "NUMBA_CPU_FEATURES")
    full = {k: v for k, v in os.environ.items() if k not in cleared}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_settings_per_architecture():
    x86 = numerics.settings_for("x86_64", {"sse4_2", "avx2", "fma", "avx512f"})
    assert "X86_V4" in x86["NPY_DISABLE_CPU_FEATURES"].split()
    assert "AVX512_SKX" in x86["NPY_DISABLE_CPU_FEATURES"].split()  # NumPy 1.x's name
    assert "X86_V3" not in x86["NPY_DISABLE_CPU_FEATURES"].split()  # AVX2 stays
    assert x86["OPENBLAS_CORETYPE"] == "Haswell"
    # a CPU without AVX2 must not be told to run OpenBLAS's AVX2 kernels (illegal instruction)
    assert "OPENBLAS_CORETYPE" not in numerics.settings_for("x86_64", {"sse4_2"})
    assert numerics.settings_for("aarch64", set()) == {"NPY_DISABLE_CPU_FEATURES": "SVE"}
    assert numerics.settings_for("riscv64", set()) == {}


def test_mode_values(monkeypatch):
    for value, expect in (("", "portable"), ("portable", "portable"), (" Native ", "native")):
        monkeypatch.setenv(numerics.ENV, value)
        assert numerics.mode() == expect
    monkeypatch.setenv(numerics.ENV, "fast")
    with pytest.raises(UascmaError, match=r"UASCMA_NUMERICS=.fast."):
        numerics.mode()


def test_importing_uascma_first_sets_the_portable_variables():
    code = ("import os, uascma, numpy; print(os.environ.get('NPY_DISABLE_CPU_FEATURES', '')); "
            "print(uascma.numerics.fingerprint()['numpy_dispatch'])")
    lines = _fresh(code).splitlines()
    if platform.machine() in ("x86_64", "AMD64"):
        assert "X86_V4" in lines[0].split()
        dispatch = json.loads(lines[1].replace("'", '"'))
        assert not any(name.startswith(("AVX512", "X86_V4")) for name in dispatch)


def test_native_mode_and_the_users_own_setting_are_kept():
    code = "import os, uascma; print(repr(os.environ.get('NPY_DISABLE_CPU_FEATURES')))"
    assert _fresh(code, UASCMA_NUMERICS="native") == "None"
    assert _fresh(code, NPY_DISABLE_CPU_FEATURES="AVX512F") == "'AVX512F'"


def test_numpy_imported_first_keeps_its_dispatch_and_the_fingerprint_says_so():
    code = ("import numpy, os, uascma; from uascma import numerics; "
            "print(repr(os.environ.get('NPY_DISABLE_CPU_FEATURES'))); "
            "print(numerics.fingerprint_digest())")
    first, digest_numpy_first = _fresh(code).splitlines()
    assert first == "None"
    native = _fresh("import uascma; print(uascma.numerics.fingerprint_digest())",
                    UASCMA_NUMERICS="native")
    assert digest_numpy_first == native  # the same dispatch as the native mode


def test_fingerprint_names_what_differs():
    fp = numerics.fingerprint()
    assert set(fp) >= {"machine", "libc", "numpy", "numba", "llvmlite", "numpy_dispatch",
                       "blas_core"}
    other = dict(fp, numpy_dispatch=[*fp["numpy_dispatch"], "X86_V4"])
    text = numerics.describe_difference(fp, other)
    assert text.startswith("numpy_dispatch:") and "X86_V4" in text
    assert numerics.fingerprint_digest(fp) != numerics.fingerprint_digest(other)
    assert numerics.describe_difference(fp, dict(fp)) == "none"


HASHES = """
import uascma, hashlib, json
import numpy as np
from uascma.cma.abstraction import attach_abstraction
from uascma.hifi.config import load_config
from uascma.hifi.fault_flights import fly_with_faults
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import make_policy
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.tmat import TransitionMatrixSimulator

def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes())
    return h.hexdigest()

out = {}
hc = load_config()
for name, ref in (("compiled", False), ("reference", True)):
    rec, mon = fly_with_faults(hc, monitor_as_hook=ref, spall_time_s=161.0, spall_rotor=2,
                               setup=lambda s, m, mi: attach_abstraction(m))
    rows = [[v for v in r if isinstance(v, float)] for r in mon.observer.log.rows]
    out[name] = digest(rec.log, rec.seconds, *rows)
pomdp = build_cma_pomdp(load_model_config(), p_obs=0.8, battery="P")
out["sarsop"] = digest(SARSOPSolver(precision=1e-2, timeout=900).solve(pomdp).alphas)
runs = TransitionMatrixSimulator(pomdp).simulate(make_policy("map-mdp", p_obs=0.8, battery="P"),
                                                 runs=500, steps=100, seed=0)
out["tmat"] = digest(*(np.asarray(v) for k, v in sorted(vars(runs).items())
                       if isinstance(v, np.ndarray)))
print(json.dumps(out))
"""


@pytest.mark.slow
def test_results_do_not_depend_on_the_cpu_model_numba_targets(tmp_path):
    """The case-study flight (compiled and reference paths), a SARSOP policy and a
    transition-matrix campaign, computed by numba targeting this CPU and a generic x86-64 /
    AArch64 CPU (a fresh kernel cache for it): the same bits, in the portable mode. SARSOP's
    time limit is far above its solve, so it stops at its precision in both (its first solve in a
    fresh cache includes the kernels' compilation, which a tight limit would cut short)."""
    host = json.loads(_fresh(HASHES).splitlines()[-1])
    generic = json.loads(_fresh(HASHES, NUMBA_CPU_NAME="generic",
                                NUMBA_CACHE_DIR=str(tmp_path / "numba")).splitlines()[-1])
    assert host == generic
