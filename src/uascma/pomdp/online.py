"""What the online planners share: the model's arrays laid out for their loops, the default
bounds they start from, and an agent that plays a planner with the exact Bayes belief.

The planners (:mod:`uascma.pomdp.pomcp`, :mod:`uascma.pomdp.despot`,
:mod:`uascma.pomdp.pomcpow`) each search from a belief at every decision and have the same
face: ``search(belief, seed)`` returns a result with the ``action`` and a ``value`` estimate,
``action(belief)`` is the planner as a :class:`uascma.protocols.Policy`, and a ``*Solver``
dataclass makes the planner from a :class:`~uascma.pomdp.tabular.TabularPOMDP` (the
:class:`uascma.protocols.Solver` protocol). :class:`ExactBeliefAgent` drives any of them
through an episode with the exact belief of :class:`uascma.pomdp.updater.DiscreteUpdater`
(cheap for a tabular model), seeding decision ``k`` of episode ``e`` with the named stream
``(seed, "episode", e, "step", k, "search")``, as :class:`uascma.pomdp.pomcp.POMCPAgent` does.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np
from scipy import sparse

from uascma.errors import UascmaError
from uascma.pomdp import pomcp_kernel
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import named

P = TypeVar("P")

#: the default lower bounds of a search node: the best blind action (repeated forever)
LOWER_BOUNDS = ("blind",)
#: the default upper bounds: the fully observable MDP's value (``mdp``), its action values at
#: the belief (``qmdp``), the fast informed bound (``fib``)
UPPER_BOUNDS = ("qmdp", "fib", "mdp")


def csr_cumulative(rows: np.ndarray | sparse.sparray) -> pomcp_kernel.Rows:
    """The rows as CSR with cumulative probabilities, each row's last entry ``inf`` (a row
    with no entry gets column 0): what ``pomcp_kernel.sample_row`` draws from."""
    m = sparse.csr_array(rows)
    m.eliminate_zeros()
    m.sort_indices()
    counts = np.diff(m.indptr)
    empty = counts == 0
    if empty.any():  # one entry (column 0, probability 1) for each empty row
        m = sparse.csr_array(m + sparse.csr_array(
            (np.ones(int(empty.sum())), (np.flatnonzero(empty), np.zeros(int(empty.sum()),
                                                                        dtype=np.int64))),
            shape=m.shape))
        m.sort_indices()
    ptr = m.indptr.astype(np.int64)
    cum = m.data.astype(np.float64).copy()
    for r in range(m.shape[0]):  # the cumulative sums row by row (rows are short)
        lo, hi = ptr[r], ptr[r + 1]
        cum[lo:hi] = np.cumsum(cum[lo:hi])
        cum[hi - 1] = np.inf
    return pomcp_kernel.Rows(ptr, m.indices.astype(np.int64), cum)


@dataclass(frozen=True, eq=False)
class ModelArrays:
    """A tabular POMDP's arrays as the planners' loops read them.

    Attributes:
        t_rows: ``T[a][s, :]`` at row ``a S + s``; ``o_rows``: ``O[a][s', :]`` at ``a S + s'``.
        rewards: ``(S, A)``; available: ``(S, A)`` bool; terminal: ``(S,)`` bool.
        discount: the model's.
    """

    t_rows: pomcp_kernel.Rows
    o_rows: pomcp_kernel.Rows
    rewards: np.ndarray
    available: np.ndarray
    terminal: np.ndarray
    discount: float

    @classmethod
    def of(cls, pomdp: TabularPOMDP) -> ModelArrays:
        """The arrays of ``pomdp``."""
        terminal = np.zeros(pomdp.n_states, dtype=np.bool_)
        terminal[list(pomdp.terminal)] = True
        return cls(csr_cumulative(sparse.vstack(list(pomdp.transitions), format="csr")),
                   csr_cumulative(sparse.vstack(list(pomdp.observations), format="csr")),
                   np.ascontiguousarray(pomdp.rewards, dtype=np.float64),
                   np.ascontiguousarray(pomdp.available, dtype=np.bool_), terminal,
                   float(pomdp.discount))


def depth_limit(discount: float, tolerance: float) -> int:
    """The depth where ``discount**depth`` falls below ``tolerance`` (1 for a zero discount):
    a search ignores a tail worth at most that fraction of the value."""
    if not 0.0 < tolerance < 1.0:
        raise UascmaError(f"the depth tolerance must be in (0, 1), not {tolerance!r}")
    if discount == 0.0:
        return 1
    return max(1, math.ceil(math.log(tolerance) / math.log(discount)))


def default_bounds(pomdp: TabularPOMDP, lower: str = "blind", upper: str = "qmdp"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``(lower_vectors, upper_vectors)``, each ``(M, S)``: a belief's default bounds are
    ``max_m vectors[m] . b``, valid bounds of its optimal value.

    ``lower``: ``blind`` (one vector per action, the exact value of repeating it:
    :func:`uascma.pomdp.value_bounds.blind_vectors`). ``upper``: ``qmdp`` (the MDP's action
    values), ``fib`` (the fast informed bound), ``mdp`` (one vector, the MDP's value
    ``max_a Q(s, a)``: looser than ``qmdp``).
    """
    from uascma.pomdp.beliefs import compile_pomdp
    from uascma.pomdp.fib import fib_vectors
    from uascma.pomdp.value_bounds import blind_vectors, qmdp_vectors

    if lower not in LOWER_BOUNDS:
        raise UascmaError(f"lower bound {lower!r}: expected one of {', '.join(LOWER_BOUNDS)}")
    if upper not in UPPER_BOUNDS:
        raise UascmaError(f"upper bound {upper!r}: expected one of {', '.join(UPPER_BOUNDS)}")
    model = compile_pomdp(pomdp)
    low = blind_vectors(model)[0]
    if upper == "fib":
        up = fib_vectors(model)[0]
    else:
        up = qmdp_vectors(model)[0]
        if upper == "mdp":
            up = up.max(axis=0, keepdims=True)
    return np.ascontiguousarray(low), np.ascontiguousarray(up)


def check_budget(value: Any, what: str, *, integer: bool = False) -> None:
    """Raise :class:`UascmaError` unless ``value`` is a positive finite number (a whole one when
    ``integer``); ``what`` names it in the message."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UascmaError(f"{what} must be a positive number, not {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(x) or x <= 0:
        raise UascmaError(f"{what} must be a positive finite number, not {value!r}")
    if integer and x != int(x):
        raise UascmaError(f"{what} must be a whole number of simulations, not {value!r}")


def check_search_budget(settings: Any, what: str, count: str) -> None:
    """Check a frozen planner settings' budget per decision and store it normalised: the whole
    number ``settings.<count>`` (simulations, trials) or ``settings.seconds``, at least one of
    them; ``what`` (the planner's name) begins the messages."""
    n = getattr(settings, count)
    if n is None and settings.seconds is None:
        raise UascmaError(f"{what} needs a budget: {count} or seconds per decision")
    if n is not None:
        check_budget(n, f"{what} {count} per decision", integer=True)
        object.__setattr__(settings, count, int(n))
    if settings.seconds is not None:
        check_budget(settings.seconds, f"{what} seconds per decision")
        object.__setattr__(settings, "seconds", float(settings.seconds))


def check_exploration(value: Any, what: str) -> None:
    """Raise :class:`UascmaError` unless the UCB constant ``value`` is ``None`` (the planner's
    default) or a finite number >= 0."""
    if value is not None:
        c = float(value)
        if not math.isfinite(c) or c < 0:
            raise UascmaError(f"the {what} exploration constant must be a finite number "
                              f">= 0, not {value!r}")


def check_choice(value: Any, choices: tuple[str, ...], what: str) -> None:
    """Raise :class:`UascmaError` unless ``value`` is one of ``choices``; ``what`` names the
    setting ("POMCP rollout")."""
    if value not in choices:
        raise UascmaError(f"{what} {value!r}: expected one of {', '.join(choices)}")


def check_depth_tolerance(value: Any, what: str) -> None:
    """Raise :class:`UascmaError` unless the depth tolerance ``value`` (the search stops where
    ``discount**depth`` falls below it) is in (0, 1); ``what`` is the planner's name."""
    if not 0.0 < value < 1.0:
        raise UascmaError(f"{what} depth tolerance must be in (0, 1), not {value!r}")


def timed_planner(build: Callable[[], P], solver: str, settings: Any) -> tuple[P, PlannerInfo]:
    """An online solver's ``solve_info``: the planner ``build()`` makes and a
    :class:`PlannerInfo` with the time it took and ``settings.as_dict()``."""
    start = time.perf_counter()
    planner = build()
    return planner, PlannerInfo(time.perf_counter() - start, solver, settings.as_dict())


def first_chunk(count: int | None, seconds: float | None, first: int, what: str) -> int:
    """The first chunk of a decision's work: all ``count`` iterations (simulations, trials)
    when the budget is a count, else ``first`` (capped by ``count``) to measure the rate by."""
    if seconds is not None:
        return min(first, count or first)
    if count is not None:
        return count
    raise UascmaError(f"{what} needs a budget: a count or seconds per decision")


def next_chunk(start: float, seconds: float, done: int, chunk: int) -> int:
    """The next chunk of a budget of ``seconds`` from ``start`` (``time.perf_counter``) after
    ``done`` iterations, the last ``chunk`` of them: at most twice that, at most what the rate
    so far fits in the time left; 0 when the time is spent."""
    elapsed = time.perf_counter() - start
    if elapsed >= seconds:
        return 0
    rate = done / max(elapsed, 1e-9)
    return int(max(1, min(2 * chunk, rate * (seconds - elapsed))))


def check_belief(belief: Any, n_states: int) -> np.ndarray:
    """``belief`` as a probability vector ``(S,)`` (normalised), or a ``ValueError``."""
    b = np.asarray(belief, dtype=np.float64)
    if b.shape != (n_states,) or not np.isfinite(b).all() or (b < 0).any() or b.sum() <= 0:
        raise ValueError("the root belief must be a non-negative vector over the states with "
                         "positive mass")
    result: np.ndarray = b / b.sum()
    return result


@dataclass(frozen=True)
class PlannerInfo:
    """What an online planner's ``solve_info`` reports: an online planner computes nothing
    ahead of its decisions but its default bounds, so the time to build it and its settings."""

    time_s: float
    solver: str
    settings: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"time_s": float(self.time_s), "solver": self.solver, **self.settings}


class OnlinePlanner(Protocol):
    """What :class:`ExactBeliefAgent` needs of a planner."""

    pomdp: TabularPOMDP

    @property
    def seed(self) -> int:
        """The planner's own seed (its settings'), from which the agent names each search's."""
        ...

    def search(self, root: np.ndarray, seed: int) -> Any:
        """One decision's search from the belief ``root`` ``(S,)`` with the random stream
        ``seed``: a result with the chosen ``action``."""
        ...


class ExactBeliefAgent:
    """An online planner as an agent with the exact Bayes belief (see the module docstring).

    ``a = agent.act(); ...; agent.update(a, o)``; ``keep`` ``(S,)`` conditions the belief after
    each step (for example "the flight goes on").
    """

    def __init__(self, planner: OnlinePlanner, keep: np.ndarray | None = None):
        from uascma.pomdp.updater import DiscreteUpdater

        self.planner = planner
        self._updater = DiscreteUpdater.for_pomdp(planner.pomdp, keep)
        self.episode = -1
        self.step = 0
        self.belief = np.asarray(planner.pomdp.initial_belief, dtype=float)
        self.last_result: Any = None
        self.reset()

    def reset(self, belief: np.ndarray | None = None) -> None:
        """Start an episode from ``belief`` (the model's ``b0`` by default)."""
        self.episode += 1
        self.step = 0
        b0 = self.planner.pomdp.initial_belief if belief is None else belief
        self.belief = check_belief(b0, self.planner.pomdp.n_states)
        self.last_result = None

    def act(self) -> int:
        """Search from the current belief; the action."""
        seed = named(int(self.planner.seed) & 0xFFFFFFFFFFFFFFFF, "episode", self.episode,
                     "step", self.step, "search").word()
        self.last_result = self.planner.search(self.belief, seed)
        return int(self.last_result.action)

    def update(self, action: int, observation: int) -> None:
        """Condition the belief on the real ``action`` and ``observation``."""
        self.belief = self._updater.update(self.belief, action, observation)
        self.step += 1


def dead_states(pomdp: TabularPOMDP) -> np.ndarray:
    """The states that are absorbing under every action and pay nothing: an episode that
    reaches one earns nothing more (a ``.pomdp`` file's way of ending, as RockSample's exit)."""
    stay = np.ones(pomdp.n_states, dtype=bool)
    for t in pomdp.transitions:
        stay &= np.isclose(np.asarray(sparse.csr_array(t).diagonal()), 1.0)
    result: np.ndarray = np.flatnonzero(stay & np.all(np.asarray(pomdp.rewards) == 0, axis=1))
    return result


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: its discounted return, its steps and each decision's wall time (s)."""

    discounted_return: float
    steps: int
    decision_seconds: tuple[float, ...]


def play_episode(agent: Any, pomdp: TabularPOMDP, rng: np.random.Generator,
                 tolerance: float = 1e-3, max_steps: int | None = None) -> EpisodeResult:
    """Play one episode of ``agent`` (``reset``, ``act``, ``update``) in ``pomdp``'s own
    dynamics from a state drawn from ``b0``, until a terminal or a dead state
    (:func:`dead_states`: nothing can happen there any more), ``max_steps`` or the step where
    ``discount**t`` falls below ``tolerance``; ``rng`` draws the true states and
    observations."""
    t = pomdp.transitions
    o = pomdp.observations
    terminal = set(int(s) for s in pomdp.terminal) | set(dead_states(pomdp).tolist())
    horizon = depth_limit(float(pomdp.discount), tolerance)
    if max_steps is not None:
        horizon = min(horizon, max_steps)
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    s = int(rng.choice(pomdp.n_states, p=b0 / b0.sum()))
    agent.reset()
    g, w = 0.0, 1.0
    times = []
    steps = 0
    for _ in range(horizon):
        if s in terminal:
            break
        start = time.perf_counter()
        a = agent.act()
        times.append(time.perf_counter() - start)
        g += w * float(pomdp.rewards[s, a])
        w *= float(pomdp.discount)
        row = t[a][[s], :].toarray().ravel()
        s = int(rng.choice(len(row), p=row / row.sum()))
        obs = o[a][[s], :].toarray().ravel()
        z = int(rng.choice(len(obs), p=obs / obs.sum()))
        agent.update(a, z)
        steps += 1
    return EpisodeResult(g, steps, tuple(times))


__all__ = [
    "LOWER_BOUNDS",
    "UPPER_BOUNDS",
    "EpisodeResult",
    "ExactBeliefAgent",
    "ModelArrays",
    "OnlinePlanner",
    "PlannerInfo",
    "check_belief",
    "check_budget",
    "check_choice",
    "check_depth_tolerance",
    "check_exploration",
    "check_search_budget",
    "csr_cumulative",
    "dead_states",
    "default_bounds",
    "depth_limit",
    "first_chunk",
    "next_chunk",
    "play_episode",
    "timed_planner",
]
