"""Whether uascma's kernels run compiled or interpreted: the one switch, read here.

Every kernel of the package (the flight's, the fault layer's, the IMM's, the parachute's, the
city planner's lattice search, the belief updater's, POMCP's loops, SARSOP's search) is plain
Python that numba compiles (the planner's reference, interpreted, is SciPy's Dijkstra). The
same source executed by the interpreter is the *reference*: slow, but what the compiled path is
checked against (the tests fly, simulate and solve both ways and compare).

Which one runs is said once per process by ``UASCMA_KERNELS`` (``compiled``, the default, or
``interpreted``; read by :mod:`uascma.envvars`, a bad value is one error naming the variable)
and, per object or call, by one keyword, ``compiled: bool | None = None``: ``True`` or
``False`` decides, ``None`` means the variable's value (:func:`use_compiled`). The keyword is
read when the object is built or the call made, so setting the variable later changes only
what is built from then on.

*How* compiled kernels are compiled is not this switch: numba's JIT with its on-disk cache, or,
for the flight's kernels on the command line, the ahead-of-time bundle (:mod:`uascma.aot`,
``UASCMA_AOT``). Both give the same numbers bit for bit; ``interpreted`` uses neither.
"""

from __future__ import annotations

from uascma import envvars

ENV = envvars.KERNELS
#: the values of :data:`ENV`; the first is the default
MODES = ("compiled", "interpreted")


def mode() -> str:
    """``"compiled"`` or ``"interpreted"``: ``$UASCMA_KERNELS``, ``compiled`` when unset.

    Raises:
        uascma.envvars.EnvironmentVariableError: any other value.
    """
    return envvars.choice(ENV, MODES, MODES[0])


def use_compiled(compiled: bool | None = None) -> bool:
    """Whether to run the compiled kernels: ``compiled`` when given, else the switch's value
    (:func:`mode`)."""
    if compiled is not None:
        return bool(compiled)
    return mode() == "compiled"
