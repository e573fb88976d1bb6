"""MDP solvers: value iteration, policy iteration, and the linear program (HiGHS).

Each solver is a small frozen settings object; ``solver.solve(mdp)`` returns an
:class:`MDPPolicy` and ``solver.solve_info(mdp)`` returns ``(policy, SolveInfo)``. All three
respect ``mdp.available``: an unavailable action is never chosen.
"""

from __future__ import annotations

import abc
import time
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
from scipy import sparse  # scipy.optimize (HiGHS) is imported where a linear program runs

from uascma.errors import UascmaError
from uascma.pomdp.tabular import TabularMDP, check_residual, check_solvable

#: Ties between Q-values closer than this are broken towards the lower action index, so that
#: every solver returns the same policy on the same model.
TIE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class MDPPolicy:
    """A deterministic stationary policy with its value and Q-function.

    Attributes:
        actions: ``(S,)`` action index per state.
        values: ``(S,)`` value of the policy (discounted).
        q_values: ``(S, A)`` Q-values; ``-inf`` for unavailable actions.
        states, action_names: names in index order.
    """

    actions: np.ndarray
    values: np.ndarray
    q_values: np.ndarray
    states: tuple[str, ...]
    action_names: tuple[str, ...]

    def action(self, state: int) -> int:
        """Action index for the state index ``state``."""
        return int(self.actions[state])

    def action_name(self, state: str) -> str:
        """Action name for the state called ``state``."""
        return self.action_names[int(self.actions[self.states.index(state)])]

    def as_mapping(self) -> dict[str, str]:
        """``{state name: action name}``."""
        return {s: self.action_names[a] for s, a in zip(self.states, self.actions, strict=True)}


@dataclass(frozen=True)
class SolveInfo:
    """Diagnostics of an MDP solve.

    Attributes:
        algorithm: ``value_iteration``, ``policy_iteration`` or ``linear_program``.
        iterations: sweeps (VI), improvement steps (PI), simplex/IPM iterations (LP).
        bellman_residual: ``max_s |(BV)(s) - V(s)|`` of the returned value function.
        policy_loss_bound: a bound on ``max_s V*(s) - V^pi(s)`` of the returned policy.
        time_s: wall time.
    """

    algorithm: str
    iterations: int
    bellman_residual: float
    policy_loss_bound: float
    time_s: float

    def as_dict(self) -> dict[str, Any]:
        """The diagnostics as a JSON-ready dict."""
        return asdict(self)


def q_values(mdp: TabularMDP, values: np.ndarray) -> np.ndarray:
    """``Q[s, a] = R[s, a] + gamma * sum_s' T[a, s, s'] V[s']``, ``-inf`` where unavailable."""
    q = mdp.rewards + mdp.discount * np.einsum("ast,t->sa", mdp.transitions, values)
    return np.where(mdp.available, q, -np.inf)


def greedy_actions(q: np.ndarray) -> np.ndarray:
    """Index of the best action per row, ties (within :data:`TIE_TOLERANCE`) to the lowest."""
    best = q.max(axis=1, keepdims=True)
    result: np.ndarray = np.argmax(q >= best - TIE_TOLERANCE, axis=1)
    return result


def evaluate_policy(mdp: TabularMDP, actions: np.ndarray) -> np.ndarray:
    """Exact value of a deterministic policy: solve ``(I - gamma T_pi) V = R_pi``."""
    idx = np.arange(mdp.n_states)
    t_pi = mdp.transitions[actions, idx, :]
    r_pi = mdp.rewards[idx, actions]
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.discount * t_pi, r_pi)


def _result(mdp: TabularMDP, values: np.ndarray, actions: np.ndarray | None = None
            ) -> tuple[MDPPolicy, float]:
    q = q_values(mdp, values)
    if actions is None:
        actions = greedy_actions(q)
    residual = float(np.max(np.abs(q.max(axis=1) - values)))
    return MDPPolicy(actions, values, q, mdp.states, mdp.actions), residual


def _check_available(mdp: TabularMDP) -> None:
    if not mdp.available.any(axis=1).all():
        raise UascmaError("every state needs at least one available action")
    check_solvable(mdp.rewards, mdp.transitions, mdp.discount, "MDP")


class _MDPSolver(abc.ABC):
    """What the MDP solvers share: ``solve_info`` checks the model, times the subclass's
    :meth:`values` and reports the greedy policy of the values it returns; ``name`` is the
    solver's in :class:`SolveInfo`."""

    name: ClassVar[str]

    @abc.abstractmethod
    def values(self, mdp: TabularMDP) -> tuple[np.ndarray, int, float | None]:
        """The optimal values ``V*``, the iterations done and, where the stopping rule bounds
        the policy loss by its own residual, that residual (None: the Bellman residual of
        ``V*`` bounds it)."""
        raise NotImplementedError

    def solve(self, mdp: TabularMDP) -> MDPPolicy:
        """The optimal policy of ``mdp``."""
        return self.solve_info(mdp)[0]

    def solve_info(self, mdp: TabularMDP) -> tuple[MDPPolicy, SolveInfo]:
        """The optimal policy and the solve's diagnostics."""
        _check_available(mdp)
        start = time.perf_counter()
        values, iterations, stop_residual = self.values(mdp)
        policy, bellman = _result(mdp, values)
        residual = bellman if stop_residual is None else stop_residual
        loss = 2 * mdp.discount * residual / (1 - mdp.discount)
        return policy, SolveInfo(self.name, iterations, bellman, loss,
                                 time.perf_counter() - start)


@dataclass(frozen=True)
class ValueIteration(_MDPSolver):
    """Vectorised value iteration with a stopping rule that bounds the policy loss.

    It stops when the Bellman residual ``||V_{k+1} - V_k||_inf`` falls below
    ``epsilon (1 - gamma) / (2 gamma)``; the greedy policy of ``V_{k+1}`` is then
    ``epsilon``-optimal (Puterman 2005, Theorem 6.3.1). ``max_iterations`` is a safeguard that
    raises rather than return an unconverged answer.

    Attributes:
        epsilon: bound on the policy loss ``max_s V*(s) - V^pi(s)``.
        max_iterations: raise :class:`UascmaError` if not converged by then.
    """

    name: ClassVar[str] = "value_iteration"

    epsilon: float = 1e-9
    max_iterations: int = 1_000_000

    def values(self, mdp: TabularMDP) -> tuple[np.ndarray, int, float | None]:
        gamma = mdp.discount
        threshold = self.epsilon * (1 - gamma) / (2 * gamma) if gamma > 0 else np.inf
        values = np.zeros(mdp.n_states)
        residual = np.inf
        for iteration in range(1, self.max_iterations + 1):
            new = q_values(mdp, values).max(axis=1)
            residual = float(np.max(np.abs(new - values)))
            check_residual(residual, "value iteration", iteration)
            values = new
            if residual < threshold:
                break
        else:
            raise UascmaError(f"value iteration did not converge in {self.max_iterations} "
                              f"iterations (residual {residual:.3g})")
        return values, iteration, residual


@dataclass(frozen=True)
class PolicyIteration(_MDPSolver):
    """Howard's policy iteration with exact evaluation; an action changes only if strictly better.

    Attributes:
        max_iterations: raise :class:`UascmaError` if the policy is still changing by then.
    """

    name: ClassVar[str] = "policy_iteration"

    max_iterations: int = 10_000

    def values(self, mdp: TabularMDP) -> tuple[np.ndarray, int, float | None]:
        actions = np.argmax(mdp.available, axis=1)
        for iteration in range(1, self.max_iterations + 1):  # noqa: B007 (used after)
            values = evaluate_policy(mdp, actions)
            q = q_values(mdp, values)
            current = q[np.arange(mdp.n_states), actions]
            improve = q.max(axis=1) > current + TIE_TOLERANCE
            if not improve.any():
                break
            actions = np.where(improve, greedy_actions(q), actions)
        else:
            raise UascmaError(f"policy iteration did not converge in {self.max_iterations} "
                              "iterations")
        # the stable policy is greedy up to the tie tolerance; the canonical tie-break reported
        return values, iteration, None


@dataclass(frozen=True)
class LinearProgram(_MDPSolver):
    """The MDP's primal linear program, solved with HiGHS (scipy.optimize.linprog).

    minimise ``sum_s V(s)`` subject to ``V(s) >= R(s, a) + gamma sum_s' T(s'|s,a) V(s')`` for every
    available ``(s, a)``; its solution is ``V*``.
    """

    name: ClassVar[str] = "linear_program"

    def values(self, mdp: TabularMDP) -> tuple[np.ndarray, int, float | None]:
        from scipy.optimize import linprog

        n = mdp.n_states
        s_idx, a_idx = np.nonzero(mdp.available)
        # gamma T V - V <= -R   for each available (s, a)
        a_ub = mdp.discount * mdp.transitions[a_idx, s_idx, :]
        a_ub[np.arange(len(s_idx)), s_idx] -= 1.0
        res = linprog(
            c=np.ones(n), A_ub=sparse.csr_array(a_ub), b_ub=-mdp.rewards[s_idx, a_idx],
            bounds=[(None, None)] * n, method="highs",
            options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        )
        if res.status != 0:
            raise UascmaError(f"linear program failed: {res.message}")
        return np.asarray(res.x), int(res.nit), None


def explain_state(policy: MDPPolicy, available: np.ndarray, state: str) -> list[dict[str, Any]]:
    """Q-value of every available action in ``state``, best first."""
    s = policy.states.index(state)
    rows = [
        {"action": policy.action_names[a], "q_value": float(policy.q_values[s, a]),
         "optimal": bool(a == policy.actions[s])}
        for a in np.flatnonzero(available[s])
    ]
    return sorted(rows, key=lambda r: -r["q_value"])
