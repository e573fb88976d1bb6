"""Say so when numba compiles uascma's kernels (the first command of a new install).

The kernels are compiled with ``cache=True``: the first run writes them to ``__pycache__`` (or
``$NUMBA_CACHE_DIR``) and every later process loads them in milliseconds. That first run takes
seconds to half a minute, so the commands that use kernels call :func:`announce_compilation`
before they start; then, the moment numba actually compiles a uascma kernel (its cache held no
usable entry: none written yet, or one for another version of the source), one line goes to
stderr::

    uascma: compiling kernels, once (about 30 s)

at most once per process, and never when every kernel loads from the cache (numba's
``numba:compile`` event fires only on a cache miss). It is shown when stderr is a terminal
(unless :func:`hush` was called: ``uascma -q``); ``UASCMA_COMPILE_NOTICE=1`` shows it always,
``=0`` never.

This on-disk cache is the package's one mechanism for compiled kernels; ``uascma warm``
(:mod:`uascma.cli.warm`) fills it beforehand, for an image or a shared ``NUMBA_CACHE_DIR``. The
flight's ahead-of-time bundle (:mod:`uascma.aot`) is a backup on top of it, where
``numba.pycc`` can still be imported. Whether kernels run compiled at all is
:mod:`uascma.compiled`'s switch.

The figures are the commands' cold starts on the 2-core reference machine (BENCHMARKS.md:
``fly``'s in "Start-up and speed targets", where its build of the compiled flight kernels is
timed; the others in "Cold start").

The notice is printed, not logged (:mod:`logging`): the variable's ``=1`` means "always", in a
program that configured no logging as much as on the command line, and a program that imports
uascma and asks for the notice gets it without configuring anything.

The command line compiles at LLVM optimisation level 2 (:func:`use_cli_opt_level`, numba's
``NUMBA_OPT``, unless the user has set it): a fifth less compilation than numba's default 3,
kernels as fast, and results bit for bit the same (no fast-math at either level; BENCHMARKS.md,
"Cold start"). A program that imports uascma keeps numba's default.

A solver's time limit is on its own work, not on compilation: :func:`compile_seconds` is the wall
time this process has spent compiling uascma's kernels so far (read off the same event), which a
:class:`Deadline` subtracts from the time elapsed.
"""

from __future__ import annotations

import sys
import time
import types
from collections.abc import Callable

from uascma import envvars

ENV = envvars.COMPILE_NOTICE

#: seconds of compilation of each command's kernels (BENCHMARKS.md, "Cold start")
COMPILE_SECONDS = {"fly": 25.0, "tmat": 7.0, "sarsop": 50.0}

#: the command line's LLVM optimisation level (``NUMBA_OPT``) unless the user has set one
CLI_OPT_LEVEL = "2"

_state = {"listening": False, "announced": False, "wanted": False, "clock": False,
          "hushed": False, "about_s": 10.0}
#: the compile clock: seconds of finished compilations, the nesting depth of the one running
#: and when its outermost compilation started
_clock = {"seconds": 0.0, "depth": 0, "since": 0.0}


def use_cli_opt_level() -> None:
    """Set ``NUMBA_OPT`` to :data:`CLI_OPT_LEVEL` for this process and its workers, unless it is
    set or numba is already imported (numba reads it once, at import)."""
    if "numba" not in sys.modules:
        envvars.set_default("NUMBA_OPT", CLI_OPT_LEVEL)


def hush(on: bool = True) -> None:
    """No notice on a terminal either (``uascma -q``), unless ``UASCMA_COMPILE_NOTICE=1`` asks
    for it; ``hush(False)`` undoes it."""
    _state["hushed"] = on


def _wanted() -> bool:
    value = envvars.flag(ENV)
    if value is not None:
        return value
    return not _state["hushed"] and sys.stderr is not None and sys.stderr.isatty()


def _is_ours(event) -> bool:
    dispatcher = (event.data or {}).get("dispatcher")
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module == "uascma" or module.startswith("uascma.")


def _notice(about_s: float) -> str:
    return f"uascma: compiling kernels, once (about {about_s:.0f} s)"


def announce_compilation(what: str) -> None:
    """From now on in this process, the first compilation of a uascma kernel prints the notice,
    with the figure of ``what`` (a key of :data:`COMPILE_SECONDS`). numba is not imported for
    this: if it is not loaded yet, the listener is registered when it is (:func:`numba_ready`),
    and a build of compiled kernels (:mod:`uascma.aot`) prints it too (:func:`announce_build`)."""
    _state["about_s"] = COMPILE_SECONDS.get(what, 10.0)
    _state["wanted"] = True
    track_compile_time()


def track_compile_time() -> None:
    """From now on in this process, :func:`compile_seconds` counts the compilations of uascma's
    kernels (registered when numba is imported, if it is not yet: :func:`numba_ready`)."""
    _state["clock"] = True
    if "numba" in sys.modules:
        numba_ready()


def compile_seconds() -> float:
    """Wall seconds this process has spent compiling uascma kernels since
    :func:`track_compile_time` (a compilation that calls others counts once, the one running
    up to now). Loading a kernel from numba's cache is not compiling: it does not count."""
    running = time.perf_counter() - _clock["since"] if _clock["depth"] else 0.0
    return float(_clock["seconds"]) + running


#: the clocks a :class:`Deadline` can count: wall time, or this process's CPU time (user plus
#: system, all its threads), as APPL's ``pomdpsol --timeout`` counts
DEADLINE_CLOCKS = ("wall", "cpu")


class Deadline:
    """A time limit on work, not on compilation: the seconds elapsed since its creation less
    those spent compiling uascma's kernels meanwhile (:func:`compile_seconds`). ``timeout``
    ``None``: no limit. ``clock="cpu"`` counts the process's CPU seconds instead of wall
    seconds (a loaded machine then stretches the limit's wall time, not its work); the
    compilation's wall seconds are taken off either clock."""

    def __init__(self, timeout: float | None, clock: str = "wall") -> None:
        if clock not in DEADLINE_CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(DEADLINE_CLOCKS)}, got {clock!r}")
        track_compile_time()
        self.timeout = timeout
        self.clock = clock
        self.start = time.perf_counter()
        self._cpu_start = time.process_time()
        self._compiled_before = compile_seconds()

    def compiling(self) -> float:
        """Seconds spent compiling since the start."""
        return compile_seconds() - self._compiled_before

    def elapsed(self) -> float:
        """Seconds of work since the start: wall (or CPU) time less :meth:`compiling`."""
        if self.clock == "cpu":
            return time.process_time() - self._cpu_start - self.compiling()
        return time.perf_counter() - self.start - self.compiling()

    def remaining(self) -> float | None:
        """Seconds of work left (negative once passed; ``None`` without a limit)."""
        return None if self.timeout is None else self.timeout - self.elapsed()

    def passed(self) -> bool:
        """Whether the limit is reached."""
        return self.timeout is not None and self.elapsed() >= self.timeout


def announce_build(what: str) -> None:
    """A build of compiled kernels starts (:mod:`uascma.aot`): the notice, once, if wanted, with
    the figure of ``what`` (a key of :data:`COMPILE_SECONDS`)."""
    _state["about_s"] = COMPILE_SECONDS.get(what, _state["about_s"])
    if _wanted() and not _state["announced"]:
        _state["announced"] = True
        print(_notice(_state["about_s"]), file=sys.stderr, flush=True)


def numba_ready() -> None:
    """numba is imported: listen for compilations if :func:`announce_compilation` asked to."""
    if _state["listening"] or not (_state["clock"] or (_state["wanted"] and _wanted())):
        return
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba is a dependency
        return

    class _FirstCompile(event.Listener):
        def on_start(self, ev) -> None:
            if not _is_ours(ev):
                return
            if _clock["depth"] == 0:
                _clock["since"] = time.perf_counter()
            _clock["depth"] += 1
            if not _state["announced"] and _state["wanted"] and _wanted():
                _state["announced"] = True
                print(_notice(_state["about_s"]), file=sys.stderr, flush=True)

        def on_end(self, ev) -> None:
            """A compilation ends: the compile clock counts it (the outermost one)."""
            if not _is_ours(ev) or _clock["depth"] == 0:
                return
            _clock["depth"] -= 1
            if _clock["depth"] == 0:
                _clock["seconds"] += time.perf_counter() - _clock["since"]

    event.register("numba:compile", _FirstCompile())
    _state["listening"] = True


def cache_twin(fn: Callable, suffix: str) -> Callable:
    """A copy of ``fn`` named ``<name><suffix>``: the same code, globals, defaults and closure.

    numba's disk cache keys a compiled function by its module, qualified name, source line and
    argument types, not by the compile options: two dispatchers of one function, one compiled
    with ``parallel=True`` and one without, would share their cache entries, and whichever was
    written first would serve both (a serial kernel that runs OpenMP threads after all, which
    makes a later ``fork()`` abort). Compiling the twin for the second gives it entries of its
    own.
    """
    twin = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix,
                              fn.__defaults__, fn.__closure__)
    twin.__qualname__ = fn.__qualname__ + suffix
    twin.__module__ = fn.__module__
    twin.__doc__ = fn.__doc__
    twin.__kwdefaults__ = fn.__kwdefaults__
    return twin
