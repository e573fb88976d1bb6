"""The two paths of the hot loops: compiled (numba) and plain Python, each from one source file.

``fast`` is :mod:`uascma.hifi.vehicle.kernels` compiled with numba (``cache=True``); ``pure`` is
the same file executed as plain Python, for tests that check the two agree and for the
benchmark's ratio. Pick one with :func:`get`. The IMM's kernels
(:mod:`uascma.hifi.diagnosis.imm_kernels`) are written the same way (:func:`pure_twin`).

The trick: a kernel file decorates its functions according to a module global ``_USE_NUMBA``
(True when imported normally); the loader here executes the file again under another module
name with ``_USE_NUMBA = False``, so the decorators leave the functions as plain Python.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from uascma.hifi.vehicle import kernels as fast

_pure: dict[str, ModuleType] = {}


def pure_twin(module: ModuleType) -> ModuleType:
    """A kernel module's source executed as plain Python (once), as ``<module>_pure``."""
    name = f"{module.__name__}_pure"
    if name not in _pure:
        assert module.__file__ is not None  # a kernel module is a file
        spec = importlib.util.spec_from_file_location(name, Path(module.__file__))
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        mod.__dict__["_USE_NUMBA"] = False
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        _pure[name] = mod
    return _pure[name]


def get(pure: bool = False) -> ModuleType:
    """Return the flight kernel module: the numba-compiled one, or with ``pure=True`` plain
    Python."""
    return pure_twin(fast) if pure else fast

