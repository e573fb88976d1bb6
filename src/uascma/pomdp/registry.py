"""The solvers by name: what ``uascma solve mdp`` and ``uascma solve pomdp`` offer.

Each entry says which of the command's settings the solver takes and how to make it from them;
the command line calls the made solver through :class:`uascma.protocols.Solver` only, so a new
solver is one entry here. Nothing is imported until a solver is made (the parser reads the
names and the help, and ``uascma --help`` imports no NumPy).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uascma.protocols import Solver

#: the settings a solver entry may take (the command line's ``--precision``, ``--timeout``,
#: ``--timeout-clock``, ``--quiet``): the target gap at b0, a time limit in seconds, whether
#: the limit counts wall or CPU seconds, whether to show progress
SETTINGS = ("precision", "timeout", "timeout_clock", "verbose")


@dataclass(frozen=True)
class SolverEntry:
    """A named solver.

    Attributes:
        name: its name on the command line.
        summary: a few words for the help.
        settings: which of :data:`SETTINGS` it takes.
        factory: ``factory(**settings)`` makes the solver (only the settings it takes).
    """

    name: str
    summary: str
    settings: tuple[str, ...]
    factory: Callable[..., Solver]

    def make(self, **settings: Any) -> Solver:
        """The solver, given the settings it takes (the others are left out)."""
        return self.factory(**{k: v for k, v in settings.items() if k in self.settings})


def _value_iteration(**_: Any) -> Solver:
    from uascma.pomdp.mdpsolvers import ValueIteration

    return ValueIteration()


def _policy_iteration(**_: Any) -> Solver:
    from uascma.pomdp.mdpsolvers import PolicyIteration

    return PolicyIteration()


def _linear_program(**_: Any) -> Solver:
    from uascma.pomdp.mdpsolvers import LinearProgram

    return LinearProgram()


def _sarsop(**settings: Any) -> Solver:
    from uascma.pomdp.sarsop import SARSOPSolver

    return SARSOPSolver(**settings)


def _qmdp(**_: Any) -> Solver:
    from uascma.pomdp.qmdp import QMDPSolver

    return QMDPSolver()


def _fib(**_: Any) -> Solver:
    from uascma.pomdp.fib import FIBSolver

    return FIBSolver()


def _entries(*entries: SolverEntry) -> dict[str, SolverEntry]:
    return {e.name: e for e in entries}


#: the MDP solvers, by name (the first is the default)
MDP_SOLVERS = _entries(
    SolverEntry("vi", "value iteration", (), _value_iteration),
    SolverEntry("pi", "policy iteration", (), _policy_iteration),
    SolverEntry("lp", "linear program (HiGHS)", (), _linear_program),
)

#: the POMDP solvers, by name (the first is the default)
POMDP_SOLVERS = _entries(
    SolverEntry("sarsop", "point-based, lower and upper bounds", SETTINGS, _sarsop),
    SolverEntry("qmdp", "a fast upper bound", (), _qmdp),
    SolverEntry("fib", "a tighter fast upper bound", (), _fib),
)


def taking(entries: dict[str, SolverEntry], setting: str) -> tuple[str, ...]:
    """The names of the solvers of ``entries`` that take ``setting``."""
    return tuple(name for name, e in entries.items() if setting in e.settings)


__all__ = ["MDP_SOLVERS", "POMDP_SOLVERS", "SETTINGS", "SolverEntry", "taking"]
