"""Every environment variable uascma reads, read and checked in one place.

The rules are the same for all of them: a variable set to the empty string (or blanks) counts as
unset; a path has ``~`` expanded; a value that is not allowed is one
:class:`~uascma.errors.UascmaError` naming the variable, its value and what is allowed (the
command line prints it as one line and exits with code 2). :data:`VARIABLES` documents each one
(docs/cli.md has the same table); :func:`check_all` reads them all, so that the command line
refuses a bad value before any work starts.

The numba variables listed in :data:`NUMBA_VARIABLES` are numba's, not ours: numba reads them
when it is imported, and some bad values only fail deep inside a parallel kernel; the command line
checks them here first (:func:`check_numba`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from uascma.errors import UascmaError

CACHE_DIR = "UASCMA_CACHE_DIR"
XDG_CACHE_HOME = "XDG_CACHE_HOME"
KERNEL_CACHE = "UASCMA_KERNEL_CACHE"
MISSION_CACHE = "UASCMA_MISSION_CACHE"
AOT = "UASCMA_AOT"
KERNELS = "UASCMA_KERNELS"
MEMORY_BUDGET = "UASCMA_MEMORY_BUDGET"
COMPILE_NOTICE = "UASCMA_COMPILE_NOTICE"
NUMERICS = "UASCMA_NUMERICS"

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


class EnvironmentVariableError(UascmaError):
    """An environment variable holds a value that is not allowed."""

    def __init__(self, name: str, value: str, allowed: str):
        self.name = name
        self.value = value
        super().__init__(f"environment variable {name}={value!r}: {allowed}")


@dataclass(frozen=True)
class Variable:
    """One documented environment variable: what it means, its default, what it allows."""

    name: str
    meaning: str
    default: str
    allowed: str


#: The variables uascma reads (the table of docs/cli.md).
VARIABLES: tuple[Variable, ...] = (
    Variable(CACHE_DIR, "the user cache: solved policies, LandPract databases, planned missions, "
             "built kernels", "$XDG_CACHE_HOME/uascma", "a folder path (~ expanded)"),
    Variable(XDG_CACHE_HOME, "the base of the user cache when UASCMA_CACHE_DIR is unset",
             "~/.cache", "an absolute folder path (~ expanded)"),
    Variable(KERNEL_CACHE, "where the compiled kernel bundles are built", "kernels/ in the user "
             "cache", "a folder path (~ expanded)"),
    Variable(MISSION_CACHE, "where planned missions are kept", "missions/ in the user cache",
             "a folder path (~ expanded), or off (no cache)"),
    Variable(KERNELS, "run the kernels compiled by numba or interpreted by Python (the slow "
             "reference the compiled kernels are checked against); a keyword compiled= of a "
             "solver, planner or flight overrides it", "compiled", "compiled or interpreted"),
    Variable(AOT, "load the flight's compiled kernels from their ahead-of-time bundle instead "
             "of numba's JIT cache (the same numbers; needs numba.pycc and a C compiler, "
             "else the JIT is used)", "1 on the command line, 0 in a program",
             "0 or 1 (also true/false, yes/no, on/off)"),
    Variable(MEMORY_BUDGET, "the memory one process may plan to allocate; larger requests are "
             "refused before they start", "half the physical memory",
             "a positive size in bytes, with an optional K, M, G or T suffix (4G, 500M)"),
    Variable(COMPILE_NOTICE, "print a line when numba compiles the kernels", "1 when stderr is "
             "a terminal", "0 or 1 (also true/false, yes/no, on/off)"),
    Variable(NUMERICS, "portable: cap NumPy's CPU dispatch below AVX-512 and fix OpenBLAS's "
             "kernels, so that results do not depend on the CPU (docs/reproducibility.md); "
             "native: NumPy's and OpenBLAS's own choice", "portable", "portable or native"),
)


def text(name: str) -> str | None:
    """The value of ``name`` with surrounding blanks removed; ``None`` when unset or empty."""
    value = os.environ.get(name)
    if value is None or not value.strip():
        return None
    return value.strip()


def path(name: str, *, absolute: bool = False) -> Path | None:
    """The folder path of ``name`` with ``~`` expanded (``None`` when unset or empty).

    Raises:
        EnvironmentVariableError: a NUL character, a ``~`` that cannot be expanded, or (with
            ``absolute``) a relative path.
    """
    value = text(name)
    if value is None:
        return None
    if "\0" in value:
        raise EnvironmentVariableError(name, value, "a path cannot hold a NUL character")
    expanded = os.path.expanduser(value)
    if expanded.startswith("~"):
        raise EnvironmentVariableError(name, value, f"cannot expand {expanded.split('/')[0]} "
                                       "(no such user, or HOME is not set)")
    if absolute and not os.path.isabs(expanded):
        raise EnvironmentVariableError(name, value, "expected an absolute path")
    return Path(expanded)


def flag(name: str, default: bool | None = None) -> bool | None:
    """The on/off value of ``name``: ``default`` when unset or empty.

    Raises:
        EnvironmentVariableError: a value other than 0/1, true/false, yes/no, on/off.
    """
    value = text(name)
    if value is None:
        return default
    if value.lower() in _TRUE:
        return True
    if value.lower() in _FALSE:
        return False
    raise EnvironmentVariableError(name, value, "expected 0 or 1 (or true/false, yes/no, "
                                   "on/off)")


def size_bytes(name: str) -> int | None:
    """The size in bytes of ``name`` (``4G``, ``500M``, ``1048576``; K, M, G, T are powers of
    1024, a trailing B or iB is accepted); ``None`` when unset or empty.

    Raises:
        EnvironmentVariableError: not a positive size.
    """
    value = text(name)
    if value is None:
        return None
    t = value.upper().removesuffix("B").removesuffix("I")
    scale = 1
    for suffix, factor in (("K", 2**10), ("M", 2**20), ("G", 2**30), ("T", 2**40)):
        if t.endswith(suffix):
            t, scale = t[:-1], factor
            break
    try:
        number = float(t) * scale
    except ValueError:
        number = float("nan")
    if not (number >= 1 and number < float("inf")):
        raise EnvironmentVariableError(name, value, "expected a positive size in bytes such as "
                                       "'4G' or '500M'")
    return int(number)


def cache_dir() -> Path:
    """The user's uascma cache: ``$UASCMA_CACHE_DIR``, else ``$XDG_CACHE_HOME/uascma``, else
    ``~/.cache/uascma``."""
    chosen = path(CACHE_DIR)
    if chosen is not None:
        return chosen
    base = path(XDG_CACHE_HOME, absolute=True)
    return (Path.home() / ".cache" if base is None else base) / "uascma"


def mission_cache() -> Path | str | None:
    """``$UASCMA_MISSION_CACHE``: a folder, ``"off"``, or ``None`` when unset or empty."""
    value = text(MISSION_CACHE)
    if value is not None and value.lower() == "off":
        return "off"
    return path(MISSION_CACHE)


def choice(name: str, choices: tuple[str, ...], default: str) -> str:
    """The value of ``name`` (case and surrounding blanks ignored), one of ``choices``;
    ``default`` when unset or empty.

    Raises:
        EnvironmentVariableError: any other value.
    """
    value = text(name)
    if value is None:
        return default
    if value.lower() not in choices:
        raise EnvironmentVariableError(name, value, f"expected one of {', '.join(choices)}")
    return value.lower()


def set_default(name: str, value: str) -> None:
    """Set ``name`` to ``value`` for this process and its children unless the user set it
    (an empty value counts as unset)."""
    if text(name) is None:
        os.environ[name] = value


# --- numba's variables (read by numba at import) ---------------------------------------------

def _int_at_least(lo: int) -> Callable[[str], str | None]:
    def check(value: str) -> str | None:
        try:
            ok = int(value) >= lo
        except ValueError:
            ok = False
        return None if ok else f"expected a whole number >= {lo}"
    return check


def _choice(*choices: str) -> Callable[[str], str | None]:
    def check(value: str) -> str | None:
        return None if value.lower() in choices else f"expected one of {', '.join(choices)}"
    return check


def _opt_level(value: str) -> str | None:
    return None if value in ("0", "1", "2", "3", "max") else "expected 0, 1, 2, 3 or max"


def _numba_flag(value: str) -> str | None:
    return None if value in ("0", "1") else "expected 0 or 1"


def _numba_path(value: str) -> str | None:
    return "a path cannot hold a NUL character" if "\0" in value else None


#: numba's variables that change how uascma's kernels compile and run, with their checks.
NUMBA_VARIABLES: dict[str, Callable[[str], str | None]] = {
    "NUMBA_NUM_THREADS": _int_at_least(1),
    "NUMBA_OPT": _opt_level,
    "NUMBA_THREADING_LAYER": _choice("default", "safe", "forksafe", "threadsafe", "tbb", "omp",
                                     "workqueue"),
    "NUMBA_DISABLE_JIT": _numba_flag,
    "NUMBA_BOUNDSCHECK": _numba_flag,
    "NUMBA_CACHE_DIR": _numba_path,
}


def check_numba() -> None:
    """Refuse a bad value of one of :data:`NUMBA_VARIABLES` (before numba is imported: numba
    warns about some and fails later, inside a kernel, on others). An empty one is removed from
    the environment (unset, for numba too).

    Raises:
        EnvironmentVariableError: naming the variable, its value and what is allowed.
    """
    for name, check in NUMBA_VARIABLES.items():
        value = text(name)
        if value is None:
            os.environ.pop(name, None)
            continue
        problem = check(value)
        if problem is not None:
            raise EnvironmentVariableError(name, value, problem)


def check_all() -> None:
    """Read every variable of :data:`VARIABLES` and of :data:`NUMBA_VARIABLES`: a bad value is
    one :class:`EnvironmentVariableError`."""
    cache_dir()
    path(KERNEL_CACHE)
    mission_cache()
    choice(KERNELS, ("compiled", "interpreted"), "compiled")
    flag(AOT)
    size_bytes(MEMORY_BUDGET)
    flag(COMPILE_NOTICE)
    choice(NUMERICS, ("portable", "native"), "portable")
    check_numba()
