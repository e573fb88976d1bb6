"""Which CPU a result was computed on must not change it: the portable numerics switch.

Two kinds of code compute uascma's results, and they depend on the CPU differently (measured on
an AMD EPYC Zen 5 with AVX-512, NumPy 2.4, numba 0.6x; docs/reproducibility.md):

* **numba kernels** (the flight loop, the IMM, the prognosis, the transition-matrix simulator,
  SARSOP) compile to IEEE-754 arithmetic without fast-math (no reassociation, no FMA
  contraction) and call the C library's ``exp``/``pow``/``cbrt``/...: the same bits whatever CPU
  model numba targets (``NUMBA_CPU_NAME=generic`` and the host give identical flights).
* **NumPy** picks, when it is imported, SIMD implementations of its math functions for the
  features the CPU has. On a CPU with AVX-512 its ``cbrt``, ``power``, ``exp``, ``log``, ...
  come from vectorised code that rounds differently in the last bit from the C library (47 % of
  ``cbrt`` values and 5 % of ``x**0.37`` values differ by one unit in the last place). Likewise
  OpenBLAS chooses its kernels (summation order) by CPU model.

So without a switch, a flight computed partly in NumPy (mission planning, the reference path,
the Python side of the policies) differs in the last bit between a CPU with AVX-512 and one
without, and a last-bit difference can, rarely, move a discrete decision.

The **portable** mode (the default) caps NumPy's dispatch at the x86-64-v3 level (AVX2 + FMA,
every x86-64 server since 2013-2015) by disabling its AVX-512 targets, and on such CPUs fixes
OpenBLAS to its Haswell kernels. Both must be set before NumPy is imported, so
:func:`apply` runs when :mod:`uascma` is imported: a process that imports NumPy first keeps
NumPy's native dispatch, and its :func:`fingerprint` says so. ``UASCMA_NUMERICS=native`` keeps
NumPy's and OpenBLAS's own choice (slightly faster NumPy math on AVX-512 CPUs, results tied to the
CPU). A setting of ``NPY_DISABLE_CPU_FEATURES`` or ``OPENBLAS_CORETYPE`` by the user is kept.

:func:`fingerprint` is what a result depends on beyond its inputs: the architecture, the C
library, the versions of NumPy, numba and llvmlite, and NumPy's active dispatch targets and
OpenBLAS's kernel. A campaign records it in its store and refuses to mix runs computed under
different fingerprints (:mod:`uascma.campaign.store`).
"""

from __future__ import annotations

import importlib
import platform
import sys
from functools import cache
from typing import Any

from uascma import envvars
from uascma.persist import json_digest

#: ``portable`` (default) or ``native``
ENV = envvars.NUMERICS
MODES = ("portable", "native")

#: NumPy's dispatch targets above x86-64-v3, under the names of NumPy 2.4 and later (the
#: ``X86_V4`` group) and of earlier releases (one name per AVX-512 generation); names a NumPy
#: release does not know are ignored by it
_X86_ABOVE_V3 = ("X86_V4", "AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX",
                 "AVX512_CLX", "AVX512_CNL", "AVX512_ICL", "AVX512_SPR", "AVX512FP16")
#: on 64-bit Arm: the scalable vector extension, which only some cores have
_ARM_ABOVE_BASE = ("SVE",)
#: OpenBLAS's kernel set for x86-64-v3 CPUs
_OPENBLAS_V3_CORE = "Haswell"


def mode() -> str:
    """``UASCMA_NUMERICS``: ``portable`` (also when unset or empty) or ``native``.

    Raises:
        UascmaError: any other value, naming the variable.
    """
    return envvars.choice(ENV, MODES, "portable")


#: the fields of ``/proc/cpuinfo`` that say which CPU this is (x86 and Arm names)
CPU_FIELDS = ("model name", "flags", "Features", "CPU part")


@cache
def cpu_info() -> dict[str, str]:
    """The first processor's :data:`CPU_FIELDS` in ``/proc/cpuinfo`` (Linux; empty
    elsewhere): the one reading of it, for the portable settings here and the compiled
    kernels' cache key (:mod:`uascma.aot`)."""
    wanted: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                name, _, value = line.partition(":")
                name = name.strip()
                if name in CPU_FIELDS and name not in wanted:
                    wanted[name] = value.strip()
                if not line.strip() and wanted:
                    break  # the end of the first processor's block
    except OSError:
        return {}
    return wanted


def _cpu_flags() -> set[str]:
    info = cpu_info()
    return set((info.get("flags") or info.get("Features") or "").split())


def settings_for(machine: str, flags: set[str]) -> dict[str, str]:
    """The environment variables the portable mode sets on a CPU of this architecture and
    these feature flags (``/proc/cpuinfo``)."""
    machine = machine.lower()
    if machine in ("x86_64", "amd64"):
        env = {"NPY_DISABLE_CPU_FEATURES": " ".join(_X86_ABOVE_V3)}
        if {"avx2", "fma"} <= flags:
            env["OPENBLAS_CORETYPE"] = _OPENBLAS_V3_CORE
        return env
    if machine in ("aarch64", "arm64"):
        return {"NPY_DISABLE_CPU_FEATURES": " ".join(_ARM_ABOVE_BASE)}
    return {}


def portable_settings() -> dict[str, str]:
    """:func:`settings_for` this machine (its architecture and CPU flags)."""
    return settings_for(platform.machine(), _cpu_flags())


def apply() -> bool:
    """Set the portable mode's variables for this process and the processes it starts, unless
    the mode is ``native``, NumPy is already imported, or the user set them. Returns whether
    NumPy will be imported under the portable settings. Never raises: a bad ``UASCMA_NUMERICS``
    is reported by :func:`mode` where the command line checks its environment."""
    try:
        if mode() == "native":
            return False
    except Exception:
        return False
    if "numpy" in sys.modules:
        return False
    for key, value in portable_settings().items():
        envvars.set_default(key, value)
    return True


def _numpy_dispatch() -> list[str]:
    """NumPy's dispatch targets active in this process (the features it found and kept)."""
    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:  # NumPy 1.x
        umath = importlib.import_module("numpy.core._multiarray_umath")
    features = getattr(umath, "__cpu_features__", {})
    dispatch = getattr(umath, "__cpu_dispatch__", [])
    return sorted(name for name in dispatch if features.get(name, False))


def _openblas_core() -> str:
    """The kernel set of the OpenBLAS libraries loaded in this process (NumPy's; SciPy's
    when it is loaded too: both read ``OPENBLAS_CORETYPE``), ``unknown`` if there is none. The
    same whichever of them are loaded, so that a fingerprint does not depend on import order."""
    try:
        from threadpoolctl import threadpool_info

        cores = sorted({str(info.get("architecture") or "unknown")
                        for info in threadpool_info() if info.get("internal_api") == "openblas"})
    except Exception:
        return "unknown"
    return "+".join(cores) or "unknown"


@cache
def fingerprint() -> dict[str, Any]:
    """What this process's results depend on besides their inputs (module docstring)."""
    import numpy as np

    def version(package: str) -> str:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as v

        try:
            return v(package)
        except PackageNotFoundError:
            return "absent"

    return {
        "machine": platform.machine(),
        "libc": "-".join(platform.libc_ver()) or "unknown",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": version("numba"),
        "llvmlite": version("llvmlite"),
        "numpy_dispatch": _numpy_dispatch(),
        "blas_core": _openblas_core(),
    }


def fingerprint_digest(fp: dict[str, Any] | None = None) -> str:
    """A short, stable digest of a :func:`fingerprint` (16 hex digits)."""
    return json_digest(fingerprint() if fp is None else fp)[:16]


def describe_difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    """``"numpy_dispatch: [...] vs [...]; numba: 0.60 vs 0.61"``: the keys where two
    fingerprints differ."""
    keys = sorted(set(a) | set(b))
    parts = [f"{k}: {a.get(k)!r} vs {b.get(k)!r}" for k in keys if a.get(k) != b.get(k)]
    return "; ".join(parts) or "none"
