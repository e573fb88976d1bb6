"""One place that checks the numbers and sizes of the command line and of allocations.

The numbers of config files are checked by :mod:`uascma.schema` (the one config layer: a real
number, finite, inside its domain, or one :class:`~uascma.errors.ConfigError` naming the file
and the dotted key). Here, each raising one error whose message names the culprit:

* :func:`arg_float` / :func:`arg_int`: a finite number in its domain on the command line, as
  an ``argparse`` ``type=`` (a bad value is a usage error naming the option).
* :func:`check_p_obs` / :func:`arg_p_obs`: the observation accuracy ``P_o``, in
  :data:`P_OBS_RANGE` wherever it is given (the command line, campaign specs and flight configs
  through :func:`uascma.schema.PObs`, the simulators, the POMDP builder), with one message.
* :func:`check_size`: a count about to be allocated (runs, steps, states x actions x states,
  lattice or raster cells) fits the memory budget, before anything is allocated; the
  :class:`SizeLimitError` says how big the request was and what the limit is.

The memory budget is a fraction (:data:`DEFAULT_BUDGET_FRACTION`) of the machine's physical
memory, or ``UASCMA_MEMORY_BUDGET`` (bytes, with an optional K/M/G/T suffix: ``4G``).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uascma import envvars
from uascma.errors import UascmaError

logger = logging.getLogger(__name__)

#: Fraction of physical memory one uascma process may plan to allocate by default.
DEFAULT_BUDGET_FRACTION = 0.5
#: Environment variable that sets the memory budget (bytes; K, M, G, T suffixes accepted).
BUDGET_ENV = envvars.MEMORY_BUDGET

_INF = float("inf")


class SizeLimitError(UascmaError):
    """A requested size (a count times its bytes) exceeds the memory budget."""


# --- numbers in configs: uascma.schema (Num, Int) -------------------------------------------

def _range_text(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    def fmt(x: float) -> str:
        return f"{x:g}" if isinstance(x, float) else str(x)
    return f"{'(' if lo_open else '['}{fmt(lo)}, {fmt(hi)}{')' if hi_open else ']'}"


def finite_array(values: Any, what: str) -> None:
    """Raise :class:`UascmaError` if the array ``values`` holds a NaN or an infinity."""
    import numpy as np

    arr = np.asarray(values)
    if arr.dtype.kind in "fc" and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise UascmaError(f"{what} holds a non-finite value ({arr[tuple(bad)]!r} at index "
                          f"{tuple(int(i) for i in bad)})")


# --- numbers on the command line -------------------------------------------------------------

def arg_float(lo: float = -_INF, hi: float = _INF, *, lo_open: bool = False,
              hi_open: bool = False) -> Callable[[str], float]:
    """An ``argparse`` ``type=`` for a finite float in a range (a usage error otherwise)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
            raise argparse.ArgumentTypeError(
                f"{text} is outside {_range_text(lo, hi, lo_open, hi_open)}")
        return v
    parse.__name__ = "number"
    return parse


def arg_int(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An ``argparse`` ``type=`` for an integer in ``[lo, hi]`` (a usage error otherwise)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            lo_t = "-inf" if lo is None else str(lo)
            hi_t = "inf" if hi is None else str(hi)
            raise argparse.ArgumentTypeError(f"{text} is outside [{lo_t}, {hi_t}]")
        return v
    parse.__name__ = "integer"
    return parse


def arg_float_list(lo: float = -_INF, hi: float = _INF, *, lo_open: bool = False
                   ) -> Callable[[str], list[float]]:
    """An ``argparse`` ``type=`` for a comma-separated list of finite floats in a range."""
    one = arg_float(lo, hi, lo_open=lo_open)

    def parse(text: str) -> list[float]:
        parts = text.split(",")
        if not text or any(not p.strip() for p in parts):
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")
        values = [one(p.strip()) for p in parts]
        if len(set(values)) != len(values):
            raise argparse.ArgumentTypeError(f"{text!r} lists a value twice")
        return values
    parse.__name__ = "list"
    return parse


# --- the observation accuracy P_o -----------------------------------------------------------

#: The observation accuracy ``P_o`` is in ``(P_OBS_LOW, P_OBS_HIGH]``. Each noisy reading of the
#: CMA POMDP (RM, and the motor margin of a spalled or healthy motor) is right with probability
#: ``P_o``: at 1 the readings are exact; at 0.5 a reading is a coin flip that carries no
#: information (a belief ignores it, and a policy that takes it for the state acts on noise);
#: below 0.5 a reading is more often wrong than right, the same information as the opposite
#: reading at ``1 - P_o``, so not an accuracy. The paper sweeps 1 down to 0.6.
P_OBS_LOW = 0.5
P_OBS_HIGH = 1.0
#: The range as messages and help print it.
P_OBS_RANGE = "(0.5, 1]"


def p_obs_valid(p_obs: Any) -> bool:
    """Whether ``p_obs`` is a real number in :data:`P_OBS_RANGE` (never for a bool or NaN)."""
    return (isinstance(p_obs, int | float) and not isinstance(p_obs, bool)
            and P_OBS_LOW < p_obs <= P_OBS_HIGH)


def p_obs_message(shown: str) -> str:
    """The one message of an observation accuracy outside the range; ``shown`` is how the value
    was given (``"--p-obs 0.4"``, ``"P_o = 0.4"``)."""
    return (f"{shown} is outside {P_OBS_RANGE}, the range of the observation accuracy P_o "
            "(at 0.5 a reading is pure noise)")


def check_p_obs(p_obs: Any, what: str = "P_o =", *,
                error: type[Exception] = UascmaError) -> float:
    """``p_obs`` as a float if it is in :data:`P_OBS_RANGE`, else ``error`` (a
    :class:`~uascma.errors.UascmaError` unless told) with :func:`p_obs_message` of
    ``f"{what} {p_obs}"``."""
    if not p_obs_valid(p_obs):
        raise error(p_obs_message(f"{what} {p_obs}"))
    return float(p_obs)


def arg_p_obs(text: str) -> float:
    """An ``argparse`` ``type=`` for one observation accuracy (:func:`check_p_obs`)."""
    v = arg_float()(text)
    if not p_obs_valid(v):
        raise argparse.ArgumentTypeError(p_obs_message(text))
    return v


arg_p_obs.__name__ = "number"


def arg_p_obs_list(text: str) -> list[float]:
    """An ``argparse`` ``type=`` for a comma-separated list of observation accuracies."""
    values = arg_float_list()(text)
    for v in values:
        if not p_obs_valid(v):
            raise argparse.ArgumentTypeError(p_obs_message(f"{v:g}"))
    return values


arg_p_obs_list.__name__ = "list"


# --- sizes -----------------------------------------------------------------------------------

def physical_memory_bytes() -> int:
    """The machine's physical memory (bytes); 8 GiB if the system does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 * 2**30


def memory_budget_bytes() -> int:
    """The memory budget: ``$UASCMA_MEMORY_BUDGET`` (:func:`uascma.envvars.size_bytes`), else
    half the physical memory."""
    budget = envvars.size_bytes(BUDGET_ENV)
    if budget is not None:
        return budget
    return int(physical_memory_bytes() * DEFAULT_BUDGET_FRACTION)


def _human(n: float) -> str:
    for unit, factor in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= factor:
            return f"{n / factor:.3g} {unit}"
    return f"{n:.0f} B"


def check_size(what: str, count: int | float, bytes_each: float, *,
               budget: int | None = None) -> None:
    """Refuse ``count`` items of ``bytes_each`` bytes if they exceed the memory budget.

    Raises:
        SizeLimitError: saying what was asked (``what``), how much memory it needs, and the limit.
    """
    budget = memory_budget_bytes() if budget is None else budget
    need = float(count) * float(bytes_each)
    if not math.isfinite(need) or need > budget:
        limit = int(budget // max(bytes_each, 1e-300))
        raise SizeLimitError(
            f"{what}: {count:,} x {bytes_each:g} bytes = {_human(need)} exceeds the memory budget "
            f"{_human(budget)} (at most {limit:,}; set {BUDGET_ENV} to change the budget)")


def worker_count(requested: int | None, *, tasks: int | None = None) -> int:
    """Worker processes: the core count by default (and at most the number of tasks); an
    explicit request above the core count is honoured with a warning."""
    cores = max(1, os.cpu_count() or 1)
    if requested is None:
        n = cores
    else:
        n = requested
        if n > cores:
            logger.warning("--workers %d is more than the %d cores of this machine; the "
                           "workers will share them", n, cores)
    if tasks is not None:
        n = min(n, max(1, tasks))
    return max(1, n)


# --- output locations ------------------------------------------------------------------------

class OutFile(type(Path())):  # type: ignore[misc]  # PosixPath or WindowsPath, at run time
    """An ``--out FILE`` argument (checked by :func:`prepare_outputs` before any work)."""


class OutDir(type(Path())):  # type: ignore[misc]  # PosixPath or WindowsPath, at run time
    """An ``--out DIR`` argument (created and checked by :func:`prepare_outputs`)."""


def _out_text(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path is not an output location")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} holds a NUL character")
    return text


def out_file(text: str) -> OutFile:
    """``argparse`` ``type=`` of an output file."""
    return OutFile(_out_text(text))


def out_dir(text: str) -> OutDir:
    """``argparse`` ``type=`` of an output folder."""
    return OutDir(_out_text(text))


def _probe_writable(folder: Path, shown: str) -> None:
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=".uascma-probe-", dir=folder)
    except OSError as exc:
        raise UascmaError(f"{shown}: cannot write in {folder}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(name)


def prepare_output(path: Path, *, folder: bool, option: str = "--out") -> None:
    """Check an output location before the work starts, without leaving anything behind: a
    folder (or a file's folder) that exists must be a writable folder; one that does not must be
    creatable, i.e. its nearest existing ancestor is a writable folder; a file that exists must
    be a regular file, not a symbolic link (it is replaced atomically at the end). A file's
    folder is created here; an output folder is created by the command when it starts writing
    (so that a run refused for another reason leaves no empty folder behind).

    Raises:
        UascmaError: naming the option and the path.
    """
    import stat

    shown = f"{option} {path}"
    try:
        st = path.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:  # e.g. a component is a file (Not a directory)
        raise UascmaError(f"{shown}: {exc.strerror or exc}") from None
    if st is not None:
        if folder and not stat.S_ISDIR(st.st_mode):
            raise UascmaError(f"{shown}: exists and is not a folder")
        if not folder and stat.S_ISDIR(st.st_mode):
            raise UascmaError(f"{shown}: is a folder, not a file")
        if not folder and not stat.S_ISREG(st.st_mode):
            raise UascmaError(f"{shown}: exists and is not a regular file")
        if not folder and path.is_symlink():  # uascma.io.atomic_write never writes through one
            raise UascmaError(f"{shown}: exists and is a symbolic link, not a regular file")
    target = path if folder else path.parent
    existing = target
    while not existing.exists():  # the nearest existing ancestor
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise UascmaError(f"{shown}: cannot create a folder under {existing}, which is not a "
                          "folder")
    _probe_writable(existing, shown)
    if not folder:  # not every writer of a file creates its folder (matplotlib's savefig)
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UascmaError(f"{shown}: cannot create the folder {target}: "
                              f"{exc.strerror or exc}") from None


def prepare_outputs(args: argparse.Namespace) -> None:
    """:func:`prepare_output` on every :class:`OutFile`/:class:`OutDir` argument of ``args``,
    which are then plain paths."""
    for name, value in vars(args).items():
        if isinstance(value, OutFile | OutDir):
            option = "--" + name.replace("_", "-")
            prepare_output(Path(value), folder=isinstance(value, OutDir), option=option)
            setattr(args, name, Path(value))
