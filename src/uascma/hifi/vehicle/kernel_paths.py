"""The two paths of the hot loop: compiled (numba) and plain Python, from one source file.

``fast`` is :mod:`uascma.hifi.vehicle.kernels` compiled with numba (``cache=True``); ``pure`` is the
same file executed as plain Python, for tests that check the two agree and for the benchmark's
ratio. Pick one with :func:`get`.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from uascma.hifi.vehicle import kernels as fast

_pure: ModuleType | None = None


def _load_pure() -> ModuleType:
    global _pure
    if _pure is None:
        path = Path(fast.__file__)
        name = "uascma.hifi._kernels_pure"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        mod.__dict__["_USE_NUMBA"] = False
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        _pure = mod
    return _pure


def get(pure: bool = False) -> ModuleType:
    """Return the kernel module: the numba-compiled one, or with ``pure=True`` plain Python."""
    return _load_pure() if pure else fast


def numba_active() -> bool:
    """True when the fast path is really compiled (numba importable)."""
    return bool(fast.NUMBA_ACTIVE)
