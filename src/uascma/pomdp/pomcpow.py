"""POMCPOW: Monte Carlo tree search with progressive widening and weighted beliefs in the tree
(Sunberg and Kochenderfer, "Online algorithms for POMDPs with continuous state, action, and
observation spaces", ICAPS 2018).

Beside POMCP (:mod:`uascma.pomdp.pomcp`) it changes three things:

- **Action progressive widening**: a history node lets in a new action (in the order of the
  QMDP values at the root belief, best first) only while it has at most
  ``k_action * N(h)**alpha_action`` actions; ``k_action = None`` lets every action in.
- **Observation progressive widening**: an action node takes the observation the generative
  model produced only while it has at most ``k_observation * N(ha)**alpha_observation``
  observation children; past that it follows an existing child, drawn in proportion to how
  often the model produced it.
- **Weighted beliefs in the tree**: every node below the root keeps the states that reached it,
  each weighted by the probability ``O(o | s', a)`` of the node's observation, and a
  simulation that passes the node goes on from a state drawn from that weighted collection,
  not from the state it brought: deeper nodes see their belief, not one lucky history.

A new node is estimated by ``leaf``: ``blind`` (the exact value, from the node's state on, of
repeating the action the blind lower bound finds best at the root belief: a real policy's
value, with no rollout noise), or a rollout of the MDP's policy (``mdp``) or of uniform
actions (``random``), POMCP's. The action taken is the root action of the largest ``Q``.
Nothing here knows what the model stands for: it reads a
:class:`uascma.pomdp.tabular.TabularPOMDP`. Reproducibility as for POMCP: the same seed and
simulation budget give the same tree, compiled or interpreted.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uascma.compiled import use_compiled
from uascma.errors import UascmaError
from uascma.pomdp import pomcp_kernel
from uascma.pomdp import pomcpow_kernel as _kernel
from uascma.pomdp.online import (
    ModelArrays,
    PlannerInfo,
    check_belief,
    check_budget,
    check_choice,
    check_depth_tolerance,
    check_exploration,
    check_search_budget,
    default_bounds,
    depth_limit,
    first_chunk,
    next_chunk,
    timed_planner,
)
from uascma.pomdp.tabular import TabularPOMDP

#: first chunk of simulations when the budget is in seconds (it doubles while time remains)
_FIRST_CHUNK = 32
#: how a new node is estimated
LEAVES = ("blind", "mdp", "random")


@dataclass(frozen=True)
class POMCPOWSettings:
    """How POMCPOW searches (see the module docstring).

    Attributes:
        simulations: simulations per decision (``None``: only ``seconds`` bounds the search).
        seconds: wall-clock seconds per decision (``None``: only ``simulations``).
        exploration: UCB constant ``c``; ``None``: ``max R - min R`` over available actions.
        k_action, alpha_action: action widening (``k_action=None``: every action at once).
        k_observation, alpha_observation: observation widening.
        leaf: ``blind``, ``mdp`` or ``random`` (the module docstring).
        depth_tolerance: simulations stop where ``discount**depth < depth_tolerance``.
        seed: seed of the searches.
        compiled: run the compiled loops (``False``: the same loops interpreted, slow;
            ``None``: the ``UASCMA_KERNELS`` switch).
    """

    simulations: int | None = 2000
    seconds: float | None = None
    exploration: float | None = None
    k_action: float | None = None
    alpha_action: float = 0.5
    k_observation: float = 4.0
    alpha_observation: float = 0.25
    leaf: str = "blind"
    depth_tolerance: float = 1e-2
    seed: int = 0
    compiled: bool | None = None

    def __post_init__(self) -> None:
        check_search_budget(self, "POMCPOW", "simulations")
        check_exploration(self.exploration, "POMCPOW")
        for name in ("k_action", "k_observation"):
            value = getattr(self, name)
            if value is not None:
                check_budget(value, f"POMCPOW {name}")
        for name in ("alpha_action", "alpha_observation"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise UascmaError(f"POMCPOW {name} must be in [0, 1], not "
                                  f"{getattr(self, name)!r}")
        check_choice(self.leaf, LEAVES, "POMCPOW leaf")
        check_depth_tolerance(self.depth_tolerance, "POMCPOW")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"simulations": self.simulations, "seconds": self.seconds,
                "exploration": self.exploration, "k_action": self.k_action,
                "alpha_action": self.alpha_action, "k_observation": self.k_observation,
                "alpha_observation": self.alpha_observation, "leaf": self.leaf,
                "depth_tolerance": self.depth_tolerance, "seed": self.seed}


@dataclass(frozen=True)
class POMCPOWResult:
    """One decision's search: the chosen ``action``, its ``Q`` (``value``), the root's
    ``q_values`` and ``visits`` ``(A,)`` (``nan`` / 0 for actions never tried), its action mask,
    the simulations run, the nodes built and the wall time."""

    action: int
    value: float
    q_values: np.ndarray
    visits: np.ndarray
    allowed: np.ndarray
    simulations: int
    nodes: int
    seconds: float = field(compare=False)


class _Arrays:
    """The growing arrays of one search (see :mod:`uascma.pomdp.pomcpow_kernel`)."""

    _NODE = ("h_visits", "h_mask", "added", "n_added", "q_visits", "q_value", "n_obs", "child",
             "obs_count", "p_lo", "p_n", "p_cap", "p_wmax")

    def __init__(self, nodes: int, particles: int, n_a: int, n_o: int):
        self.h_visits = np.zeros(nodes, dtype=np.int64)
        self.h_mask = np.zeros((nodes, n_a), dtype=np.bool_)
        self.added = np.zeros((nodes, n_a), dtype=np.bool_)
        self.n_added = np.zeros(nodes, dtype=np.int64)
        self.q_visits = np.zeros((nodes, n_a), dtype=np.int64)
        self.q_value = np.zeros((nodes, n_a))
        self.n_obs = np.zeros((nodes, n_a), dtype=np.int64)
        self.child = np.full((nodes, n_a, n_o), -1, dtype=np.int64)
        self.obs_count = np.zeros(nodes, dtype=np.int64)
        self.p_lo = np.zeros(nodes, dtype=np.int64)
        self.p_n = np.zeros(nodes, dtype=np.int64)
        self.p_cap = np.zeros(nodes, dtype=np.int64)
        self.p_wmax = np.zeros(nodes)
        self.p_state = np.zeros(particles, dtype=np.int64)
        self.p_weight = np.zeros(particles)
        self.counters = np.array([1, 0], dtype=np.int64)  # the root exists

    def grow_nodes(self, more: int) -> None:
        """Room for ``more`` nodes beyond those built (at least doubling)."""
        have = self.h_visits.shape[0]
        want = int(self.counters[0]) + max(more, 1)
        if want <= have:
            return
        new = max(want, 2 * have)
        for name in self._NODE:
            x = getattr(self, name)
            fill = -1 if name == "child" else 0
            pad = np.full((new - have, *x.shape[1:]), fill, dtype=x.dtype)
            setattr(self, name, np.concatenate([x, pad]))

    def grow_particles(self) -> None:
        """Double the particle arrays."""
        self.p_state = np.concatenate([self.p_state, np.zeros_like(self.p_state)])
        self.p_weight = np.concatenate([self.p_weight, np.zeros_like(self.p_weight)])

    def record(self) -> _kernel.Tree:
        return _kernel.Tree(**{name: getattr(self, name) for name in _kernel.Tree._fields})


class POMCPOWPlanner:
    """POMCPOW over a tabular POMDP (see the module docstring).

    Args:
        pomdp: the model.
        settings: budget, exploration, widening, leaf estimates.
    """

    def __init__(self, pomdp: TabularPOMDP, settings: POMCPOWSettings | None = None):
        self.pomdp = pomdp
        self.settings = POMCPOWSettings() if settings is None else settings
        s = self.settings
        self.arrays = ModelArrays.of(pomdp)
        a = self.arrays
        self.max_depth = depth_limit(a.discount, s.depth_tolerance)
        self.blind, self.qmdp = default_bounds(pomdp, "blind", "qmdp")
        if s.exploration is not None:
            self.exploration = float(s.exploration)
        else:
            r = a.rewards[a.available]
            self.exploration = float(r.max() - r.min()) if r.size else 1.0
        n_s, n_a, n_o = pomdp.n_states, pomdp.n_actions, pomdp.n_observations
        self.o_prob = np.ascontiguousarray(np.stack(
            [np.asarray(o.toarray(), dtype=np.float64) for o in pomdp.observations])
            .reshape(n_a, n_s, n_o))
        rollout_actions = np.zeros(n_s, dtype=np.int64)
        if s.leaf == "mdp":
            from uascma.pomdp.mdpsolvers import ValueIteration

            rollout_actions = np.asarray(
                ValueIteration().solve(pomdp.underlying_mdp()).actions, dtype=np.int64)
        self._search = pomcp_kernel.Search(
            rewards=a.rewards, available=a.available, terminal=a.terminal,
            rollout_actions=rollout_actions, random_rollout=s.leaf == "random",
            discount=a.discount, max_depth=self.max_depth, exploration=self.exploration,
            q_prior=np.zeros((n_s, n_a)), prior_visits=0)
        funcs = _kernel.COMPILED if use_compiled(s.compiled) else None
        self._f = funcs if funcs is not None else dict(_kernel.PYTHON)
        self.compiled = funcs is not None

    @property
    def seed(self) -> int:
        return self.settings.seed

    def action(self, belief: np.ndarray) -> int:
        """The action of one search from ``belief`` seeded by ``settings.seed`` (the planner as
        a :class:`uascma.protocols.Policy`)."""
        return self.search(belief, self.settings.seed).action

    def root_mask(self, states: np.ndarray) -> np.ndarray:
        """Actions available in every state of ``states`` (if none is, the first state's)."""
        mask: np.ndarray = np.logical_and.reduce(self.arrays.available[states], axis=0)
        if mask.any():
            return mask
        result: np.ndarray = self.arrays.available[states[0]].copy()
        return result

    def search(self, root: np.ndarray, seed: int, capacity: tuple[int, int] | None = None
               ) -> POMCPOWResult:
        """Search from the belief ``root`` ``(S,)`` with the settings' budget and ``seed``.
        ``capacity``: the initial ``(nodes, particle slots)`` of the arrays (they grow as
        needed; the tree does not depend on it)."""
        start = time.perf_counter()
        s = self.settings
        b = check_belief(root, self.pomdp.n_states)
        states = np.flatnonzero(b > 0).astype(np.int64)
        cum = np.cumsum(b[states])
        cum[-1] = np.inf
        n_a, n_o = self.pomdp.n_actions, self.pomdp.n_observations
        order = np.argsort(-(self.qmdp @ b), kind="stable").astype(np.int64)
        values = self.blind[int(np.argmax(self.blind @ b))]
        leaf = _kernel.Leaf(search=self._search, use_values=s.leaf == "blind",
                            values=np.ascontiguousarray(values))
        k_action = math.inf if s.k_action is None else float(s.k_action)
        widening = _kernel.Widening(k_action, float(s.alpha_action), float(s.k_observation),
                                    float(s.alpha_observation), order)
        budget = s.simulations
        chunk = first_chunk(budget, s.seconds, _FIRST_CHUNK, "POMCPOW")
        nodes, slots = (chunk + 1, 16 * (chunk + 1)) if capacity is None else capacity
        arrays = _Arrays(nodes, slots, n_a, n_o)
        arrays.h_mask[0] = self.root_mask(states)
        rng = np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64)
        path = pomcp_kernel.Path(h=np.zeros(self.max_depth + 1, dtype=np.int64),
                                 a=np.zeros(self.max_depth + 1, dtype=np.int64),
                                 r=np.zeros(self.max_depth + 1))
        undo = _kernel.Undo(*(np.zeros(self.max_depth + 1, dtype=t)
                              for t in (np.int64, np.bool_, np.bool_, np.float64)))
        simulate = self._f["simulate"]
        t_rows, o_rows = self.arrays.t_rows, self.arrays.o_rows
        done = 0
        while True:
            if budget is not None:
                chunk = min(chunk, budget - done)
            with np.errstate(over="ignore"):
                ran, status = simulate(chunk, states, cum, t_rows, o_rows, self.o_prob, leaf,
                                       widening, arrays.record(), rng, path, undo)
            done += ran
            if status == 2:
                arrays.grow_nodes(chunk - ran)
                continue
            if status == 3:
                arrays.grow_particles()
                continue
            if budget is not None and done >= budget:
                break
            if s.seconds is not None:
                chunk = next_chunk(start, s.seconds, done, chunk)
                if chunk == 0:
                    break
                arrays.grow_nodes(chunk)
        return self._result(arrays, done, time.perf_counter() - start)

    def _result(self, arrays: _Arrays, done: int, seconds: float) -> POMCPOWResult:
        allowed = arrays.h_mask[0].copy()
        visits = arrays.q_visits[0].copy()
        q = np.where(visits > 0, arrays.q_value[0], np.nan)
        tried = allowed & (visits > 0)
        if tried.any():
            scores = np.where(tried, arrays.q_value[0], -np.inf)
            action = int(np.argmax(scores))
            value = float(scores.max())
        else:  # the root is terminal (or the search ran no simulation): no estimate
            action = int(np.flatnonzero(allowed)[0]) if allowed.any() else 0
            value = 0.0
        return POMCPOWResult(action, value, q, visits, allowed, done, int(arrays.counters[0]),
                             seconds)


@dataclass(frozen=True)
class POMCPOWSolver:
    """POMCPOW as a :class:`uascma.protocols.Solver`: ``solve(pomdp)`` is the online
    :class:`POMCPOWPlanner`."""

    settings: POMCPOWSettings = field(default_factory=POMCPOWSettings)

    def solve(self, pomdp: TabularPOMDP) -> POMCPOWPlanner:
        """The planner of ``pomdp``."""
        return POMCPOWPlanner(pomdp, self.settings)

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[POMCPOWPlanner, PlannerInfo]:
        """The planner and the time it took to build it."""
        return timed_planner(lambda: self.solve(pomdp), "pomcpow", self.settings)


__all__ = ["LEAVES", "POMCPOWPlanner", "POMCPOWResult", "POMCPOWSettings", "POMCPOWSolver"]
