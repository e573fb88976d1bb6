"""The two paths of the hot loops: compiled (numba) and plain Python, each from one source file.

``fast`` is :mod:`uascma.hifi.vehicle.kernels` compiled with numba (``cache=True``); its
*interpreted twin* is the same file executed as plain Python, for tests that check the two agree
and for the benchmark's ratio. Pick one with :func:`get` (``compiled``: the package's one switch,
:func:`uascma.compiled.use_compiled`). The IMM's and the parachute's kernels
(:mod:`uascma.hifi.diagnosis.imm_kernels`) are written the same way (:func:`interpreted_twin`).

The trick: a kernel file decorates its functions according to a module global ``_USE_NUMBA``
(True when imported normally); the loader here executes the file again under another module
name with ``_USE_NUMBA = False``, so the decorators leave the functions as plain Python.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from uascma.compiled import use_compiled
from uascma.hifi.vehicle import kernels as fast

_interpreted: dict[str, ModuleType] = {}


def interpreted_twin(module: ModuleType) -> ModuleType:
    """A kernel module's source executed as plain Python (once), as ``<module>_interpreted``."""
    name = f"{module.__name__}_interpreted"
    if name not in _interpreted:
        assert module.__file__ is not None  # a kernel module is a file
        spec = importlib.util.spec_from_file_location(name, Path(module.__file__))
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        mod.__dict__["_USE_NUMBA"] = False
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        _interpreted[name] = mod
    return _interpreted[name]


def twin(module: ModuleType, compiled: bool | None = None) -> ModuleType:
    """``module`` (a kernel module, compiled by numba) or, when the kernels run interpreted
    (``compiled`` False, or None and the switch says so), its :func:`interpreted_twin`."""
    return module if use_compiled(compiled) else interpreted_twin(module)


def get(compiled: bool | None = None) -> ModuleType:
    """The flight kernel module: the numba-compiled one, or its plain-Python twin when the
    kernels run interpreted (:func:`twin`)."""
    return twin(fast, compiled)

