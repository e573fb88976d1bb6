"""DESPOT: online planning over sampled scenarios (Somani, Ye, Hsu and Lee, NeurIPS 2013; Ye,
Somani, Hsu and Lee, "DESPOT: Online POMDP Planning with Regularization", JAIR 2017).

At every decision the planner draws ``K`` *scenarios* from the belief: a start state and a
fixed sequence of random numbers each. Under a scenario an action sequence has one outcome, so
the tree of every action and every observation the scenarios produce (the Determinized Sparse
Partially Observable Tree) has at most ``K`` branches per action, however many observations the
model has. The anytime search (AR-DESPOT) grows the tree by *trials*: from the root, take the
action of the largest upper bound and the observation branch of the largest weighted excess
uncertainty, expanding the leaves met, until the gap left is small for the branch's weight;
then back the bounds up the path. The action taken is the one of the largest lower bound at
the root. Nothing here knows what the model stands for: it reads a
:class:`uascma.pomdp.tabular.TabularPOMDP`.

Bounds of a new node (:func:`uascma.pomdp.online.default_bounds`), both valid for the belief of
the node's scenarios:

- **lower**: the *default policy* ``blind``, repeating the best single action forever (its
  exact value per state, from the blind vectors), so the root's lower bound is always at least
  what the best blind action earns on the sampled scenarios;
- **upper**: ``qmdp`` (the MDP's action values at the node's belief, the default), ``fib`` (the
  fast informed bound, tighter) or ``mdp`` (the MDP's value, looser).

Regularisation: every node a policy needs costs ``regularization`` (``lambda`` of the JAIR
paper) in the regularised bounds the trials and the choice use, which keeps the policy from
fitting the sampled scenarios; 0 (the default, as the authors' code) is plain anytime DESPOT.
A node's regularised upper bound starts at ``max(upper - lambda, default lower)``; the default
policy is charged nothing; the pruning step of the paper's Algorithm 4 is not needed for the
trials to end (they stop at the depth limit or where the excess uncertainty is gone).

Budget: ``trials`` per decision, or ``seconds`` per decision (trials run in chunks until the
time is spent; ``trials``, if also given, caps it). The search also stops once the root's gap
is below ``gap_tolerance``. Reproducibility: the scenarios and their random numbers come from
the 64-bit seed of the search (the named streams of :mod:`uascma.streams`); the same seed and
trial budget give the same tree, compiled or interpreted.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uascma.compiled import use_compiled
from uascma.errors import UascmaError
from uascma.pomdp import despot_kernel as _kernel
from uascma.pomdp.online import (
    LOWER_BOUNDS,
    UPPER_BOUNDS,
    ModelArrays,
    PlannerInfo,
    check_belief,
    check_budget,
    check_choice,
    check_depth_tolerance,
    check_search_budget,
    default_bounds,
    depth_limit,
    first_chunk,
    next_chunk,
    timed_planner,
)
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import named

#: first chunk of trials when the budget is in seconds (it doubles while time remains)
_FIRST_CHUNK = 8


@dataclass(frozen=True)
class DESPOTSettings:
    """How DESPOT searches (see the module docstring).

    Attributes:
        trials: trials per decision (``None``: only ``seconds`` bounds the search).
        seconds: wall-clock seconds per decision (``None``: only ``trials``).
        scenarios: ``K``, the number of sampled scenarios.
        regularization: ``lambda``, the charge per policy node (0: none).
        xi: a trial stops where a node's gap is below ``xi`` times the root's gap, weighted by
            the node's share of the scenarios (``0 < xi < 1``; 0.95 in the JAIR paper).
        lower, upper: the default bounds of a new node (:data:`LOWER_BOUNDS`,
            :data:`UPPER_BOUNDS`).
        depth_tolerance: the tree stops where ``discount**depth < depth_tolerance``.
        gap_tolerance: the search stops when the root's regularised gap is at most this.
        seed: seed of the searches.
        compiled: run the compiled loops (``False``: the same loops interpreted, slow;
            ``None``: the ``UASCMA_KERNELS`` switch).
    """

    trials: int | None = 300
    seconds: float | None = None
    scenarios: int = 500
    regularization: float = 0.0
    xi: float = 0.95
    lower: str = "blind"
    upper: str = "qmdp"
    depth_tolerance: float = 1e-2
    gap_tolerance: float = 1e-9
    seed: int = 0
    compiled: bool | None = None

    def __post_init__(self) -> None:
        check_search_budget(self, "DESPOT", "trials")
        check_budget(self.scenarios, "DESPOT scenarios", integer=True)
        object.__setattr__(self, "scenarios", int(self.scenarios))
        lam = float(self.regularization)
        if not math.isfinite(lam) or lam < 0:
            raise UascmaError(f"the DESPOT regularization must be a finite number >= 0, not "
                              f"{self.regularization!r}")
        if not 0.0 < float(self.xi) < 1.0:
            raise UascmaError(f"DESPOT xi must be in (0, 1), not {self.xi!r}")
        check_choice(self.lower, LOWER_BOUNDS, "DESPOT lower bound")
        check_choice(self.upper, UPPER_BOUNDS, "DESPOT upper bound")
        check_depth_tolerance(self.depth_tolerance, "DESPOT")
        gap = float(self.gap_tolerance)
        if not math.isfinite(gap) or gap < 0:
            raise UascmaError(f"the DESPOT gap tolerance must be a finite number >= 0, not "
                              f"{self.gap_tolerance!r}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"trials": self.trials, "seconds": self.seconds, "scenarios": self.scenarios,
                "regularization": self.regularization, "xi": self.xi, "lower": self.lower,
                "upper": self.upper, "depth_tolerance": self.depth_tolerance,
                "gap_tolerance": self.gap_tolerance, "seed": self.seed}


@dataclass(frozen=True)
class DESPOTResult:
    """One decision's search.

    Attributes:
        action: the chosen action (largest regularised lower bound at the root).
        value: the root's lower bound (the empirical value the chosen policy tree earns on
            the scenarios, at least the default policy's).
        lower, upper: the root's bounds (unregularised) on the scenarios' value.
        action_lower, action_upper: ``(A,)`` each action's bounds at the root (``-inf`` for
            actions not allowed).
        allowed: ``(A,)`` the root's action mask.
        trials, nodes: trials run and belief nodes built.
        seconds: wall time of the search.
    """

    action: int
    value: float
    lower: float
    upper: float
    action_lower: np.ndarray
    action_upper: np.ndarray
    allowed: np.ndarray
    trials: int
    nodes: int
    seconds: float = field(compare=False)


class _Arrays:
    """The growing arrays of one search (see :mod:`uascma.pomdp.despot_kernel`)."""

    def __init__(self, nodes: int, slots: int, n_a: int, n_o: int, k: int):
        self.depth = np.zeros(nodes, dtype=np.int64)
        self.slot_lo = np.zeros(nodes, dtype=np.int64)
        self.slot_n = np.zeros(nodes, dtype=np.int64)
        self.l0 = np.zeros(nodes)
        self.u0 = np.zeros(nodes)
        self.lower = np.zeros(nodes)
        self.upper = np.zeros(nodes)
        self.ell = np.zeros(nodes)
        self.mu = np.zeros(nodes)
        self.parent = np.full(nodes, -1, dtype=np.int64)
        self.expanded = np.zeros(nodes, dtype=np.bool_)
        self.mask = np.zeros((nodes, n_a), dtype=np.bool_)
        self.reward = np.zeros((nodes, n_a))
        self.child = np.full((nodes, n_a, n_o), -1, dtype=np.int64)
        self.slot_k = np.zeros(slots, dtype=np.int64)
        self.slot_s = np.zeros(slots, dtype=np.int64)
        self.counters = np.zeros(2, dtype=np.int64)
        self.scratch_s = np.zeros(k, dtype=np.int64)
        self.scratch_o = np.zeros(k, dtype=np.int64)
        self.scratch_n = np.zeros(n_o, dtype=np.int64)

    _NODE = ("depth", "slot_lo", "slot_n", "l0", "u0", "lower", "upper", "ell", "mu", "parent",
             "expanded", "mask", "reward", "child")

    def grow(self) -> None:
        """Double the node and the slot arrays (the kernel asked for room)."""
        for name in self._NODE:
            x = getattr(self, name)
            fill = -1 if name in ("parent", "child") else 0
            pad = np.full((x.shape[0], *x.shape[1:]), fill, dtype=x.dtype)
            setattr(self, name, np.concatenate([x, pad]))
        for name in ("slot_k", "slot_s"):
            x = getattr(self, name)
            setattr(self, name, np.concatenate([x, np.zeros_like(x)]))

    def record(self) -> _kernel.Tree:
        return _kernel.Tree(**{name: getattr(self, name) for name in _kernel.Tree._fields})


class DESPOTPlanner:
    """DESPOT over a tabular POMDP (see the module docstring).

    Args:
        pomdp: the model.
        settings: budget, scenarios, regularisation, bounds.
        bounds: ``(lower_vectors, upper_vectors)`` ``(M, S)`` to use instead of the settings'
            default bounds (for example an offline policy's alpha vectors as the lower bound);
            they must be valid bounds of the model's value for the search's bounds to be.
    """

    def __init__(self, pomdp: TabularPOMDP, settings: DESPOTSettings | None = None,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None):
        self.pomdp = pomdp
        self.settings = DESPOTSettings() if settings is None else settings
        s = self.settings
        self.arrays = ModelArrays.of(pomdp)
        low, up = default_bounds(pomdp, s.lower, s.upper) if bounds is None else bounds
        self.lower_vectors = np.ascontiguousarray(low, dtype=np.float64)
        self.upper_vectors = np.ascontiguousarray(up, dtype=np.float64)
        for name, v in (("lower", self.lower_vectors), ("upper", self.upper_vectors)):
            if v.ndim != 2 or v.shape[1] != pomdp.n_states or not np.isfinite(v).all():
                raise ValueError(f"the DESPOT {name} bound vectors must be a finite "
                                 f"(M, {pomdp.n_states}) array, not of shape {v.shape}")
        self._all_available = bool(np.all(self.arrays.available))
        self._lower_by_state = np.ascontiguousarray(self.lower_vectors.T)
        self._upper_by_state = np.ascontiguousarray(self.upper_vectors.T)
        self.max_depth = depth_limit(self.arrays.discount, s.depth_tolerance)
        funcs = _kernel.COMPILED if use_compiled(s.compiled) else None
        self._f = funcs if funcs is not None else dict(_kernel.PYTHON)
        self.compiled = funcs is not None
        #: the arrays' size the last search grew them to: the next one starts there, so that a
        #: run of decisions does not grow them again at each (doubling by copies cost about a
        #: third of a RockSample(5,7) decision)
        self._capacity: tuple[int, int] | None = None

    @property
    def seed(self) -> int:
        return self.settings.seed

    def action(self, belief: np.ndarray) -> int:
        """The action of one search from ``belief`` seeded by ``settings.seed`` (the planner as
        a :class:`uascma.protocols.Policy`)."""
        return self.search(belief, self.settings.seed).action

    def search(self, root: np.ndarray, seed: int, capacity: tuple[int, int] | None = None
               ) -> DESPOTResult:
        """Search from the belief ``root`` ``(S,)`` with the settings' budget and ``seed``.
        ``capacity``: the initial ``(nodes, slots)`` of the arrays (they grow as needed; the
        tree does not depend on it; ``None``: the size the previous search reached, or an
        estimate from the model for the first)."""
        start = time.perf_counter()
        s = self.settings
        b = check_belief(root, self.pomdp.n_states)
        k = s.scenarios
        n_a, n_o = self.pomdp.n_actions, self.pomdp.n_observations
        seed = int(seed) & 0xFFFFFFFFFFFFFFFF
        states = named(seed, "scenarios").generator().choice(len(b), size=k, p=b)
        u = np.empty((k, self.max_depth, 2))
        rng = np.array([named(seed, "uniforms").word()], dtype=np.uint64)
        with np.errstate(over="ignore"):
            self._f["fill_uniforms"](u, rng)
        if capacity is None:
            capacity = self._capacity or (max(64, 8 * n_a * min(n_o, k)), 4 * n_a * k + k)
        nodes, slots = capacity
        arrays = _Arrays(max(nodes, 1), max(slots, k), n_a, n_o, k)
        arrays.slot_k[:k] = np.arange(k)
        arrays.slot_s[:k] = np.sort(states)
        arrays.counters[:] = (1, k)
        a = self.arrays
        model = _kernel.Model(
            rewards=a.rewards, available=a.available, t_rows=a.t_rows, o_rows=a.o_rows,
            lower_by_state=self._lower_by_state, upper_by_state=self._upper_by_state,
            discount=a.discount, max_depth=self.max_depth, n_scenarios=k,
            lam=float(s.regularization), xi=float(s.xi),
            all_available=self._all_available)
        self._f["init_node"](0, 0, 0, k, -1, model, arrays.record())
        while not self._f["room_for"](0, model, arrays.record()):
            arrays.grow()
        # the root is always expanded, so every allowed action has its bounds
        self._f["expand"](0, model, arrays.record(), u)
        self._f["backup"](0, model, arrays.record())
        budget = s.trials
        done = 0
        chunk = first_chunk(budget, s.seconds, _FIRST_CHUNK, "DESPOT")
        trials = self._f["trials"]
        while True:
            if budget is not None:
                chunk = min(chunk, budget - done)
            ran, status = trials(chunk, model, arrays.record(), u, float(s.gap_tolerance))
            done += ran
            if status == 2:
                arrays.grow()
            if status == 1 or (budget is not None and done >= budget):
                break
            if s.seconds is not None and status != 2:
                chunk = next_chunk(start, s.seconds, done, chunk)
                if chunk == 0:
                    break
        self._capacity = (arrays.depth.shape[0], arrays.slot_k.shape[0])
        return self._result(model, arrays, done, time.perf_counter() - start)

    def _result(self, model: _kernel.Model, arrays: _Arrays, done: int, seconds: float
                ) -> DESPOTResult:
        tree = arrays.record()
        allowed = arrays.mask[0].copy()
        n_a = self.pomdp.n_actions
        lam = float(self.settings.regularization)
        value = self._f["action_value"]
        low = np.full(n_a, -np.inf)
        up = np.full(n_a, -np.inf)
        reg = np.full(n_a, -np.inf)
        for a in np.flatnonzero(allowed):
            low[a] = value(0, a, tree, 0, lam)
            up[a] = value(0, a, tree, 1, lam)
            reg[a] = value(0, a, tree, 2, lam)
        action = int(np.argmax(reg))
        return DESPOTResult(action, float(arrays.lower[0]), float(arrays.lower[0]),
                            float(arrays.upper[0]), low, up, allowed, done,
                            int(arrays.counters[0]), seconds)


@dataclass(frozen=True)
class DESPOTSolver:
    """DESPOT as a :class:`uascma.protocols.Solver`: ``solve(pomdp)`` is the online
    :class:`DESPOTPlanner`."""

    settings: DESPOTSettings = field(default_factory=DESPOTSettings)

    def solve(self, pomdp: TabularPOMDP) -> DESPOTPlanner:
        """The planner of ``pomdp``."""
        return DESPOTPlanner(pomdp, self.settings)

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[DESPOTPlanner, PlannerInfo]:
        """The planner and the time it took to build it."""
        return timed_planner(lambda: self.solve(pomdp), "despot", self.settings)


__all__ = ["DESPOTPlanner", "DESPOTResult", "DESPOTSettings", "DESPOTSolver"]
