"""The interfaces every solver, policy and belief updater implements, and the calls that use them.

The split is the one of POMDPs.jl: a **solver** holds the settings of an algorithm and turns a
problem into a **policy** (:func:`solve`; :func:`solve_info` also returns the solve's
diagnostics); a policy maps what it knows, a belief, a state, or a more abstract policy state
such as the last observation, to an action (:func:`action`); an **updater** turns a belief, the
action taken and the observation received into the next belief (:func:`update`). A caller that
goes through these three calls works with every solver and policy of the package, and with any
other object that has the methods (the protocols are structural: nothing needs to subclass
them).

Two more protocols name what the simulators need beyond one decision:

- :class:`BatchPolicy`: one action per run for a batch of runs, what the transition-matrix
  simulator, the high-fidelity executive and the campaigns call (the paper's policies of
  :mod:`uascma.policies`);
- :class:`TabularPolicy`: a policy whose every action is a lookup in a table, handed over as
  arrays (:class:`PolicyTable`), so that a compiled loop evaluates it without calling Python.

Actions, states and observations are indices into the model's lists; a belief is a probability
vector over the states. This module sits low in the layers (docs/architecture.md) so that the
generic solvers, the policies and every simulator and command can import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

#: what a :class:`PolicyTable` looks its action up by
TABLE_READS = ("state", "map_state", "observation")


@runtime_checkable
class SolveDiagnostics(Protocol):
    """What a solve reports next to its policy (bounds, iterations, time: solver-specific)."""

    def as_dict(self) -> dict[str, Any]:
        """The diagnostics as JSON-ready values."""
        ...


@runtime_checkable
class Policy(Protocol):
    """A map from what the policy knows to an action index.

    ``belief_or_state`` is the policy's own input: a state index for a policy of a fully
    observable model, a belief ``(S,)`` for a belief policy, the last observation index (or
    ``None`` before the first) for a policy that acts on observations; each policy's docstring
    says which.
    """

    def action(self, belief_or_state: Any) -> int:
        """The action index to take."""
        ...


@runtime_checkable
class Solver(Protocol):
    """The settings of an algorithm that turns a problem into a :class:`Policy`."""

    def solve(self, problem: Any) -> Policy:
        """The policy of ``problem``."""
        ...

    def solve_info(self, problem: Any) -> tuple[Policy, SolveDiagnostics]:
        """The policy of ``problem`` and the solve's diagnostics."""
        ...


@runtime_checkable
class Updater(Protocol):
    """A belief filter: the belief after an action and an observation."""

    def update(self, belief: np.ndarray, action: int, observation: int) -> np.ndarray:
        """The posterior belief ``(S,)`` (a new array)."""
        ...


@runtime_checkable
class BatchPolicy(Policy, Protocol):
    """A policy the simulators call for ``N`` runs at once.

    Attributes:
        name: the policy's name (records, messages).
        uses_belief: whether the policy reads the belief (a caller may skip belief updates
            otherwise).
        uses_random_stream: whether the policy draws random numbers; the caller then passes one
            uniform in [0, 1) per run and decision (``uniforms``) from a stream of its own, so
            the choices depend on the caller's seed, the run and the decision only.
        uses_run_ids: whether the policy keeps state per run (a particle belief); the caller
            then passes the runs still going on only, told apart by ``run_ids``. Otherwise a
            caller may pass rows of runs that have ended too, and ignore their actions.
    """

    # read-only: a policy may be a frozen dataclass
    @property
    def name(self) -> str: ...
    @property
    def uses_belief(self) -> bool: ...
    @property
    def uses_random_stream(self) -> bool: ...
    @property
    def uses_run_ids(self) -> bool: ...

    def actions(self, states: np.ndarray, beliefs: np.ndarray,
                observations: np.ndarray | None, map_states: np.ndarray | None = None, *,
                uniforms: np.ndarray | None = None, run_ids: np.ndarray | None = None
                ) -> np.ndarray:
        """Action indices ``(N,)`` for ``N`` runs.

        ``states`` ``(N,)`` true state indices, ``beliefs`` ``(N, S)``, ``observations``
        ``(N,)`` the last observation indices (``None`` at the first decision),
        ``map_states`` ``argmax(beliefs, axis=1)`` when the caller has it, ``uniforms`` ``(N,)``
        (see ``uses_random_stream``; ``None``: the policy draws from its own generator),
        ``run_ids`` ``(N,)`` tell the runs apart for a policy that keeps state per run (a run
        not passed again has ended; ``None``: the rows of the batch are the runs).
        """
        ...

    def reset(self) -> None:
        """Forget what the policy kept of earlier flights (nothing for a stateless policy)."""
        ...


@dataclass(frozen=True, eq=False)
class PolicyTable:
    """A policy whose action is a table lookup (see :class:`TabularPolicy`).

    Attributes:
        reads: ``"state"``: ``actions[s]`` at the true state ``s``; ``"map_state"``:
            ``actions[argmax(b)]`` (ties: the lowest index); ``"observation"``:
            ``actions[observation_states[o]]`` at the last observation ``o``, and
            ``first_action`` before any observation.
        actions: ``(S,)`` action index per state.
        observation_states: ``(O,)`` the state index each observation stands for
            (``reads="observation"`` only).
        first_action: the action of the first decision (``reads="observation"`` only).
    """

    reads: str
    actions: np.ndarray
    observation_states: np.ndarray | None = None
    first_action: int = 0

    def __post_init__(self) -> None:
        if self.reads not in TABLE_READS:
            raise ValueError(f"reads must be one of {', '.join(TABLE_READS)}, not "
                             f"{self.reads!r}")
        if self.reads == "observation" and self.observation_states is None:
            raise ValueError("a table that reads the observation needs observation_states")


@runtime_checkable
class TabularPolicy(Protocol):
    """A policy that can hand its decisions over as a :class:`PolicyTable`."""

    def policy_table(self) -> PolicyTable:
        """The table the policy's every decision is a lookup in."""
        ...


def solve(solver: Solver, problem: Any) -> Policy:
    """The policy ``solver`` computes for ``problem``."""
    return solver.solve(problem)


def solve_info(solver: Solver, problem: Any) -> tuple[Policy, SolveDiagnostics]:
    """The policy ``solver`` computes for ``problem``, and the solve's diagnostics."""
    return solver.solve_info(problem)


def action(policy: Policy, belief_or_state: Any) -> int:
    """The action ``policy`` takes at ``belief_or_state`` (see :class:`Policy`)."""
    return int(policy.action(belief_or_state))


def update(updater: Updater, belief: np.ndarray, action: int, observation: int) -> np.ndarray:
    """The belief ``updater`` gives after ``action`` and ``observation``."""
    return updater.update(belief, action, observation)


__all__ = [
    "TABLE_READS",
    "BatchPolicy",
    "Policy",
    "PolicyTable",
    "SolveDiagnostics",
    "Solver",
    "TabularPolicy",
    "Updater",
    "action",
    "solve",
    "solve_info",
    "update",
]
