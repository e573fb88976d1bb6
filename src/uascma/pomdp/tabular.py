"""Tabular MDP and POMDP types, and the consistency check every built model goes through.

A model is compiled once into arrays; every tabular solver reads only these arrays (the
``SparseTabularMDP``/``SparseTabularPOMDP`` idea of POMDPTools).

Shapes and conventions
----------------------
- ``S`` states, ``A`` actions, ``O`` observations, all named.
- MDP transitions ``T[a, s, s']`` dense, shape ``(A, S, S)``; rewards ``R[s, a]``, shape ``(S, A)``.
- POMDP transitions ``T[a]`` sparse CSR ``(S, S)``; observation probabilities ``O[a]`` sparse CSR
  ``(S, O)`` holding ``P(o | s', a)`` (indexed by the state *reached*); rewards ``R[s, a]`` dense.
- ``available[s, a]`` (bool) marks the actions a policy may take in ``s``. Rows of unavailable
  actions must still be valid distributions so that solvers that ignore the mask stay correct;
  how a model fills them is the model's business (the CMA model documents its choice).
- An *absorbing* state has ``T[a, s, s] = 1`` for every action. A model may declare some
  states ``terminal`` (the episode is over there): they must be absorbing and pay zero reward.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from uascma.errors import ModelConsistencyError, UascmaError
from uascma.validate import check_size

if TYPE_CHECKING:  # SciPy is imported by the code that builds sparse models, not here: the
    from scipy import sparse  # MDP (``uascma model info``) needs none of it

#: Tolerance on probability sums used by every consistency check.
PROBABILITY_TOLERANCE = 1e-9


class _Named:
    """The sizes of a model with named states and actions (:class:`TabularMDP`,
    :class:`TabularPOMDP`)."""

    states: tuple[str, ...]
    actions: tuple[str, ...]

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)


@dataclass(frozen=True, eq=False)
class TabularMDP(_Named):
    """A finite discounted MDP as dense arrays.

    Attributes:
        transitions: ``T[a, s, s']``, shape ``(A, S, S)``, rows summing to 1.
        rewards: ``R[s, a]``, shape ``(S, A)``.
        discount: discount factor in ``[0, 1)``.
        available: ``available[s, a]``, shape ``(S, A)``, bool.
        states: the ``S`` state names, in index order.
        actions: the ``A`` action names, in index order.
        terminal: indices of the declared terminal states (absorbing, zero reward).
    """

    transitions: np.ndarray
    rewards: np.ndarray
    discount: float
    available: np.ndarray
    states: tuple[str, ...]
    actions: tuple[str, ...]
    terminal: tuple[int, ...] = ()

    def state_index(self, name: str) -> int:
        """Index of the state called ``name``; raises ``KeyError`` naming it otherwise."""
        try:
            return self.states.index(name)
        except ValueError:
            raise KeyError(f"unknown state {name!r}") from None

    def action_index(self, name: str) -> int:
        """Index of the action called ``name``; raises ``KeyError`` naming it otherwise."""
        try:
            return self.actions.index(name)
        except ValueError:
            raise KeyError(f"unknown action {name!r}") from None

    def absorbing_states(self) -> np.ndarray:
        """Indices of the states that every action keeps in place with probability 1."""
        diag = self.transitions[:, np.arange(self.n_states), np.arange(self.n_states)]
        return np.flatnonzero(np.all(np.abs(diag - 1.0) <= PROBABILITY_TOLERANCE, axis=0))


@dataclass(frozen=True, eq=False)
class TabularPOMDP(_Named):
    """A finite discounted POMDP as sparse arrays.

    Attributes:
        transitions: ``T[a]`` sparse ``(S, S)`` per action.
        observations: ``O[a]`` sparse ``(S, O)`` per action: ``P(o | s', a)``.
        rewards: ``R[s, a]``, dense ``(S, A)`` (expected over ``s'`` and ``o`` when the source
            format gives ``R(s, a, s', o)``).
        initial_belief: ``b0``, shape ``(S,)``.
        discount: discount factor in ``[0, 1)``.
        states, actions, observation_names: names in index order.
        available: ``available[s, a]`` bool, all True when the model has no action mask.
        terminal: indices of the declared terminal states (absorbing, zero reward).
    """

    transitions: tuple[sparse.csr_array, ...]
    observations: tuple[sparse.csr_array, ...]
    rewards: np.ndarray
    initial_belief: np.ndarray
    discount: float
    states: tuple[str, ...]
    actions: tuple[str, ...]
    observation_names: tuple[str, ...]
    available: np.ndarray = field(default=None)  # type: ignore[arg-type]  # all, by __post_init__
    terminal: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.available is None:
            object.__setattr__(
                self, "available", np.ones((len(self.states), len(self.actions)), dtype=bool)
            )

    @property
    def n_observations(self) -> int:
        return len(self.observation_names)

    def dense_transitions(self) -> np.ndarray:
        """``T`` as a dense ``(A, S, S)`` array (only for small models)."""
        n_s = self.n_states
        check_size(f"dense transitions ({self.n_actions} actions x {n_s} x {n_s} states)",
                   self.n_actions * n_s * n_s, 8)
        return np.stack([t.toarray() for t in self.transitions])

    def dense_observations(self) -> np.ndarray:
        """``O`` as a dense ``(A, S, O)`` array (only for small models)."""
        n_s = self.n_states
        check_size(f"dense observations ({self.n_actions} actions x {n_s} states x "
                   f"{self.n_observations} observations)",
                   self.n_actions * n_s * self.n_observations, 8)
        return np.stack([o.toarray() for o in self.observations])

    def underlying_mdp(self) -> TabularMDP:
        """The fully observable MDP with the same transitions, rewards and discount."""
        return TabularMDP(
            transitions=self.dense_transitions(),
            rewards=self.rewards.copy(),
            discount=self.discount,
            available=self.available.copy(),
            states=self.states,
            actions=self.actions,
            terminal=self.terminal,
        )


def _check_rows(name: str, rows_min: np.ndarray, row_sums: np.ndarray, labels: Sequence[str],
                problems: list[str]) -> None:
    bad_neg = np.flatnonzero(rows_min < -PROBABILITY_TOLERANCE)
    for i in bad_neg[:5]:
        problems.append(f"{name}: row {labels[i]} has a negative probability ({rows_min[i]:.3g})")
    bad_sum = np.flatnonzero(np.abs(row_sums - 1.0) > PROBABILITY_TOLERANCE)
    for i in bad_sum[:5]:
        problems.append(f"{name}: row {labels[i]} sums to {row_sums[i]:.12g}, not 1")
    extra = len(bad_neg) + len(bad_sum) - min(len(bad_neg), 5) - min(len(bad_sum), 5)
    if extra > 0:
        problems.append(f"{name}: {extra} more bad rows")


def _issparse(matrix: object) -> bool:
    """Whether ``matrix`` is a SciPy sparse array; no SciPy import if none was ever made."""
    sp = sys.modules.get("scipy.sparse")
    return sp is not None and sp.issparse(matrix)


def _row_stats(matrix: np.ndarray | sparse.sparray) -> tuple[np.ndarray, np.ndarray]:
    if _issparse(matrix):
        from scipy import sparse

        m = sparse.csr_array(matrix)
        sums = np.asarray(m.sum(axis=1)).ravel()
        # min over each row including its implicit zeros: only negatives matter here
        mins = np.asarray(m.min(axis=1).toarray()).ravel() if m.nnz else np.zeros(m.shape[0])
        return mins, sums
    arr = np.asarray(matrix, dtype=float)
    return arr.min(axis=1), arr.sum(axis=1)


@dataclass(frozen=True)
class ConsistencyReport:
    """Result of :func:`check_mdp` / :func:`check_pomdp`: ``ok`` and the list of problems."""

    problems: tuple[str, ...]
    n_states: int
    n_actions: int
    n_observations: int | None = None
    absorbing_states: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.problems

    def raise_if_failed(self) -> None:
        """Raise :class:`ModelConsistencyError` listing the problems, if there are any."""
        if self.problems:
            raise ModelConsistencyError(
                "model is inconsistent: " + "; ".join(self.problems)
            )

    def as_dict(self) -> dict[str, Any]:
        """The report as a JSON-ready dict."""
        return {
            "ok": self.ok,
            "problems": list(self.problems),
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "n_observations": self.n_observations,
            "absorbing_states": list(self.absorbing_states),
        }


def _check_common(transitions: Sequence[Any] | np.ndarray, rewards: np.ndarray,
                  discount: float,
                  available: np.ndarray, states: Sequence[str], actions: Sequence[str],
                  terminal: Sequence[int], problems: list[str]) -> list[int]:
    n_s, n_a = len(states), len(actions)
    if len(set(states)) != n_s:
        problems.append("state names are not unique")
    if len(set(actions)) != n_a:
        problems.append("action names are not unique")
    if not (0.0 <= discount < 1.0):
        problems.append(f"discount {discount} is not in [0, 1)")
    if rewards.shape != (n_s, n_a):
        problems.append(f"rewards have shape {rewards.shape}, expected {(n_s, n_a)}")
    elif not np.all(np.isfinite(rewards)):
        problems.append("rewards contain NaN or infinity")
    if available.shape != (n_s, n_a):
        problems.append(f"available has shape {available.shape}, expected {(n_s, n_a)}")
        return []
    no_action = np.flatnonzero(~available.any(axis=1))
    for i in no_action[:5]:
        problems.append(f"state {states[i]} has no available action")
    if len(transitions) != n_a:
        problems.append(f"{len(transitions)} transition matrices for {n_a} actions")
        return []
    absorbing_sets = []
    for a, t in enumerate(transitions):
        if t.shape != (n_s, n_s):
            problems.append(f"T[{actions[a]}] has shape {t.shape}, expected {(n_s, n_s)}")
            return []
        mins, sums = _row_stats(t)
        _check_rows(f"T[{actions[a]}]", mins, sums, states, problems)
        diag = t.diagonal() if _issparse(t) else np.diagonal(t)
        absorbing_sets.append(np.abs(np.asarray(diag) - 1.0) <= PROBABILITY_TOLERANCE)
    absorbing = np.logical_and.reduce(absorbing_sets)
    for i in terminal:
        if not 0 <= i < n_s:
            problems.append(f"terminal state index {i} is out of range")
            continue
        if not absorbing[i]:
            problems.append(f"terminal state {states[i]} is not absorbing under every action")
        if rewards.shape == (n_s, n_a) and np.any(np.abs(rewards[i]) > PROBABILITY_TOLERANCE):
            problems.append(f"terminal state {states[i]} has non-zero reward")
    return [int(i) for i in np.flatnonzero(absorbing)]


def check_mdp(mdp: TabularMDP) -> ConsistencyReport:
    """Check that ``mdp`` is a well-formed MDP.

    Checks: every transition row is a distribution (no negatives, sums to 1 within
    :data:`PROBABILITY_TOLERANCE`); the declared terminal states are absorbing under every action
    and pay zero reward; every state has an available action; shapes, names and discount are
    valid. The report lists every absorbing state found.
    """
    problems: list[str] = []
    absorbing = _check_common(list(mdp.transitions), mdp.rewards, mdp.discount, mdp.available,
                              mdp.states, mdp.actions, mdp.terminal, problems)
    return ConsistencyReport(tuple(problems), mdp.n_states, mdp.n_actions,
                             absorbing_states=tuple(mdp.states[i] for i in absorbing))


def check_pomdp(pomdp: TabularPOMDP) -> ConsistencyReport:
    """Check a POMDP: everything :func:`check_mdp` checks, plus observations and ``b0``.

    Every ``O[a]`` row (one per reached state) must be a distribution over observations, and the
    initial belief must be a distribution over states.
    """
    problems: list[str] = []
    absorbing = _check_common(list(pomdp.transitions), pomdp.rewards, pomdp.discount,
                              pomdp.available, pomdp.states, pomdp.actions, pomdp.terminal,
                              problems)
    n_s, n_o = pomdp.n_states, pomdp.n_observations
    if len(set(pomdp.observation_names)) != n_o:
        problems.append("observation names are not unique")
    if len(pomdp.observations) != pomdp.n_actions:
        problems.append(f"{len(pomdp.observations)} observation matrices for "
                        f"{pomdp.n_actions} actions")
    else:
        for a, o in enumerate(pomdp.observations):
            if o.shape != (n_s, n_o):
                problems.append(f"O[{pomdp.actions[a]}] has shape {o.shape}, expected "
                                f"{(n_s, n_o)}")
                continue
            mins, sums = _row_stats(o)
            _check_rows(f"O[{pomdp.actions[a]}]", mins, sums, pomdp.states, problems)
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    if b0.shape != (n_s,):
        problems.append(f"initial belief has shape {b0.shape}, expected {(n_s,)}")
    else:
        if np.any(b0 < -PROBABILITY_TOLERANCE):
            problems.append("initial belief has a negative probability")
        if abs(b0.sum() - 1.0) > PROBABILITY_TOLERANCE:
            problems.append(f"initial belief sums to {b0.sum():.12g}, not 1")
    return ConsistencyReport(tuple(problems), n_s, pomdp.n_actions, n_o,
                             absorbing_states=tuple(pomdp.states[i] for i in absorbing))


class SolverError(UascmaError):
    """A model a solver cannot work with (non-finite numbers), or a solve that diverged."""


#: Largest ``max |R| / (1 - discount)`` accepted: beyond it a Bellman backup may overflow.
MAX_VALUE_SCALE = 1e300


def check_solvable(rewards: np.ndarray, transitions: Sequence[Any] | np.ndarray,
                   discount: float,
                   what: str = "model") -> None:
    """Refuse a model whose values cannot be computed in floating point: a non-finite reward
    or transition probability, or a reward scale whose discounted sum overflows.

    Raises:
        SolverError: naming what is wrong and the largest reward.
    """
    rewards = np.asarray(rewards, dtype=float)
    if not np.isfinite(rewards).all():
        raise SolverError(f"{what}: the rewards hold NaN or infinity")
    for a, t in enumerate(transitions):
        data = t.data if _issparse(t) else np.asarray(t)
        if not np.isfinite(data).all():
            raise SolverError(f"{what}: the transition probabilities of action {a} hold NaN "
                              "or infinity")
    if not 0.0 <= discount < 1.0:
        raise SolverError(f"{what}: discount {discount} is not in [0, 1)")
    scale = float(np.abs(rewards).max(initial=0.0)) / (1.0 - discount)
    if not scale <= MAX_VALUE_SCALE:
        raise SolverError(f"{what}: rewards up to {np.abs(rewards).max():.3g} with discount "
                          f"{discount} give values up to {scale:.3g}, beyond what a double can "
                          "sum; scale the reward weights down")


def check_residual(residual: float, algorithm: str, iteration: int) -> None:
    """Stop a solve whose residual became NaN or infinite (it diverged in floating point)."""
    if not np.isfinite(residual):
        raise SolverError(f"{algorithm} diverged: the residual is {residual} at iteration "
                          f"{iteration} (non-finite values); check the model's rewards")

