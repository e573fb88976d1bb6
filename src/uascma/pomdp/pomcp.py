"""POMCP: online Monte Carlo tree search for any tabular POMDP (Silver and Veness, NeurIPS 2010).

At every decision the planner grows a search tree of histories from the current belief: each
*simulation* draws a state from the belief, descends the tree choosing actions by UCB1
(``Q(h, a) + c sqrt(ln N(h) / N(h, a))``), samples the next state and observation from the
model's own ``T`` and ``O``, adds the first history it has not seen, estimates it by a rollout of
a default policy, and backs the discounted return up the path. The action of the largest
``Q`` at the root is taken. Nothing here knows what the model stands for: it reads only a
:class:`uascma.pomdp.tabular.TabularPOMDP` (a ``.pomdp`` file through
:mod:`uascma.pomdp.cassandra`, or the CMA model).

Choices (all in :class:`POMCPSettings`):

- **budget**: ``simulations`` per decision, or ``seconds`` per decision (then the tree grows in
  chunks of simulations until the time is spent; ``simulations``, if also given, caps it). A
  budget that is not a positive finite number is an error.
- **exploration** ``c``: the UCB constant; by default the range of one step's reward over the
  available actions, ``max R - min R`` (Silver and Veness set ``c`` to the range of returns seen;
  a one-step range is known before any search and scales with the model).
- **rollouts**: the fully observable MDP's optimal policy (value iteration on the underlying
  MDP) applied to the simulated state, the default; or a uniformly random available action.
  Rollouts and the tree stop at terminal states and at the depth where ``discount**depth``
  falls below ``depth_tolerance`` (the tail it ignores is at most that fraction of the value).
- **action masks**: the root allows the actions available in *every* state of the belief's
  support (as :class:`uascma.policies.AlphaVectorBeliefPolicy` does); a deeper node allows the
  actions available in every state that has reached it. A simulation never takes an action
  unavailable in its own state, so the masks are never violated.
- **belief**: ``"particle"`` (a set of ``particles`` states, updated after each real step from
  the particles the tree already holds for the real ``(a, o)``, as POMCP does) or ``"exact"``
  (the root states are drawn from a probability vector: the exact Bayes belief when the caller
  has one).

Particle deprivation and reinvigoration (:meth:`ParticleBelief.update`): after the real step
``(a, o)`` the new particles are the successor states of the simulations whose first step was
``(a, o)``. When fewer than ``particles`` of them exist, the set is topped up by *rejection*:
states drawn from the previous particles are pushed through ``T[a]``, an observation drawn from
``O[a]``, and the successor kept when it matches ``o`` (at most ``reinvigoration_draws`` times
``particles`` draws). If that finds nothing (``o`` is very unlikely under the particles: a rare
fault), the particles are drawn from one exact Bayes step of their empirical distribution,
``P(s') ~ O[a][s', o] sum_i T[a][s_i, s']`` (cheap for a tabular model); if that is zero
everywhere (the particles say ``o`` cannot happen), from the prediction alone: the observation
is ignored, as :class:`uascma.pomdp.updater.DiscreteUpdater` does for an impossible one.
A short set is filled up to ``particles`` by resampling it with replacement. The update
therefore never fails and always returns ``particles`` states; :class:`BeliefUpdateInfo`
says which route it took.

Reproducibility: every search is driven by one 64-bit seed (a SplitMix64 stream, see
:mod:`uascma.pomdp.pomcp_kernel`); the same seed and budget in simulations give the same tree,
compiled or interpreted. A budget in seconds depends on the machine's speed. The seeds are named
streams (:func:`stream_seed`, :mod:`uascma.streams`): a decision's search, its particle update
and its initial particles each take their own name under the decision's seed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import sparse

from uascma.compiled import use_compiled
from uascma.errors import UascmaError
from uascma.pomdp import pomcp_kernel as _kernel
from uascma.pomdp.online import (
    PlannerInfo,
    check_budget,
    check_choice,
    check_depth_tolerance,
    check_exploration,
    check_search_budget,
    csr_cumulative,
    first_chunk,
    next_chunk,
    timed_planner,
)
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import named

#: first chunk of simulations when the budget is in seconds (it doubles while time remains)
_FIRST_CHUNK = 32

BELIEFS = ("particle", "exact")
ROLLOUTS = ("mdp", "random")


@dataclass(frozen=True)
class POMCPSettings:
    """How POMCP searches (see the module docstring).

    Attributes:
        simulations: simulations per decision (``None``: only ``seconds`` bounds the search).
        seconds: wall-clock seconds per decision (``None``: only ``simulations``).
        exploration: UCB constant ``c``; ``None``: ``max R - min R`` over available actions.
        rollout: ``"mdp"`` (the underlying MDP's optimal policy) or ``"random"``.
        belief: ``"particle"`` or ``"exact"``.
        particles: size of a particle belief.
        depth_tolerance: simulations stop where ``discount**depth < depth_tolerance``.
        reinvigoration_draws: rejection draws per missing particle before importance resampling.
        prior_visits: a new node starts each action at the underlying MDP's ``Q(s, a)`` as if
            tried this many times (0: untried actions are tried first, plain POMCP).
        choose: the action taken: ``"value"`` (largest root ``Q``, Silver and Veness) or
            ``"visits"`` (most simulated at the root, the "robust child" of MCTS).
        seed: seed of the searches (each decision derives its own stream from it).
        compiled: run the compiled loops (``False``: the same loops interpreted, slow;
            ``None``: the ``UASCMA_KERNELS`` switch, :func:`uascma.compiled.use_compiled`).
    """

    simulations: int | None = 1000
    seconds: float | None = None
    exploration: float | None = None
    rollout: str = "mdp"
    belief: str = "particle"
    particles: int = 1000
    depth_tolerance: float = 1e-3
    reinvigoration_draws: int = 20
    prior_visits: int = 0
    choose: str = "value"
    seed: int = 0
    compiled: bool | None = None

    def __post_init__(self) -> None:
        check_search_budget(self, "POMCP", "simulations")
        check_exploration(self.exploration, "POMCP")
        check_choice(self.rollout, ROLLOUTS, "POMCP rollout")
        check_choice(self.belief, BELIEFS, "POMCP belief")
        check_budget(self.particles, "POMCP particles", integer=True)
        check_budget(self.reinvigoration_draws, "POMCP reinvigoration draws", integer=True)
        if not (isinstance(self.prior_visits, int) and self.prior_visits >= 0):
            raise UascmaError(f"POMCP prior visits must be a whole number >= 0, not "
                              f"{self.prior_visits!r}")
        if self.choose not in ("value", "visits"):
            raise UascmaError(f"POMCP choose {self.choose!r}: expected value or visits")
        check_depth_tolerance(self.depth_tolerance, "POMCP")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"simulations": self.simulations, "seconds": self.seconds,
                "exploration": self.exploration, "rollout": self.rollout,
                "belief": self.belief, "particles": self.particles,
                "depth_tolerance": self.depth_tolerance, "prior_visits": self.prior_visits,
                "choose": self.choose, "seed": self.seed}


def stream_seed(seed: int, *names: str | int) -> int:
    """The 64-bit seed of the named stream ``names`` of ``seed`` (taken modulo 2**64):
    :meth:`uascma.streams.Stream.word`."""
    return named(int(seed) & 0xFFFFFFFFFFFFFFFF, *names).word()


@dataclass(frozen=True)
class SearchResult:
    """One decision's search.

    Attributes:
        action: the chosen action (largest root ``Q`` among the allowed, visited actions).
        value: that ``Q``: the root value estimate.
        q_values, visits: ``(A,)`` root statistics (``nan`` / 0 for actions never tried).
        allowed: ``(A,)`` the root's action mask.
        simulations, nodes: simulations run and history nodes built.
        seconds: wall time of the search.
        first_steps: ``(K, 3)`` ``(a, o, s')`` of each simulation's first step.
    """

    action: int
    value: float
    q_values: np.ndarray
    visits: np.ndarray
    allowed: np.ndarray
    simulations: int
    nodes: int
    seconds: float
    first_steps: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class BeliefUpdateInfo:
    """How a particle update went: particles taken from the tree, added by rejection, whether
    importance resampling or the observation-ignoring fallback was needed."""

    from_tree: int
    rejection: int
    importance: bool = False
    ignored_observation: bool = False

    @property
    def reinvigorated(self) -> bool:
        return self.rejection > 0 or self.importance or self.ignored_observation


class _Tree:
    """The growing arrays of one search (see :mod:`uascma.pomdp.pomcp_kernel`)."""

    def __init__(self, capacity: int, n_a: int, n_o: int):
        self.h_visits = np.zeros(capacity, dtype=np.int64)
        self.h_mask = np.zeros((capacity, n_a), dtype=np.bool_)
        self.q_visits = np.zeros((capacity, n_a), dtype=np.int64)
        self.q_value = np.zeros((capacity, n_a))
        self.child = np.full((capacity, n_a, n_o), -1, dtype=np.int64)
        self.rec = np.zeros((3, capacity), dtype=np.int64)
        self.counters = np.array([1, 0], dtype=np.int64)  # the root exists

    @property
    def capacity(self) -> int:
        return self.h_visits.shape[0]

    def grow(self, needed: int) -> None:
        """Make room for ``needed`` more nodes and records."""
        have = self.capacity
        want = int(max(self.counters) + needed)
        if want <= have:
            return
        new = max(want, 2 * have)

        def pad(x: np.ndarray, fill: float, axis: int = 0) -> np.ndarray:
            shape = list(x.shape)
            shape[axis] = new - x.shape[axis]
            return np.concatenate([x, np.full(shape, fill, dtype=x.dtype)], axis=axis)

        self.h_visits = pad(self.h_visits, 0)
        self.h_mask = pad(self.h_mask, False)
        self.q_visits = pad(self.q_visits, 0)
        self.q_value = pad(self.q_value, 0.0)
        self.child = pad(self.child, -1)
        self.rec = pad(self.rec, 0, axis=1)


class POMCPPlanner:
    """POMCP over a tabular POMDP (see the module docstring).

    Args:
        pomdp: the model (its ``T``, ``O``, ``R``, ``available``, ``terminal``, discount).
        settings: budget, exploration, rollouts, belief.
        rollout_actions: ``(S,)`` the default policy's action per state; ``None`` with
            ``rollout="mdp"`` solves the underlying MDP by value iteration.
    """

    def __init__(self, pomdp: TabularPOMDP, settings: POMCPSettings | None = None,
                 rollout_actions: np.ndarray | None = None):
        self.pomdp = pomdp
        self.settings = POMCPSettings() if settings is None else settings
        s = self.settings
        n_s, n_a = pomdp.n_states, pomdp.n_actions
        self.t_rows = csr_cumulative(sparse.vstack(list(pomdp.transitions), format="csr"))
        self.o_rows = csr_cumulative(sparse.vstack(list(pomdp.observations), format="csr"))
        self.rewards = np.ascontiguousarray(pomdp.rewards, dtype=np.float64)
        self.available = np.ascontiguousarray(pomdp.available, dtype=np.bool_)
        self.terminal = np.zeros(n_s, dtype=np.bool_)
        self.terminal[list(pomdp.terminal)] = True
        self.discount = float(pomdp.discount)
        self.max_depth = (1 if self.discount == 0.0 else
                          math.ceil(math.log(s.depth_tolerance) / math.log(self.discount)))
        if s.exploration is not None:
            self.exploration = float(s.exploration)
        else:
            r = self.rewards[self.available]
            self.exploration = float(r.max() - r.min()) if r.size else 1.0
        self.q_prior = np.zeros((n_s, n_a))
        if (rollout_actions is None and s.rollout == "mdp") or s.prior_visits > 0:
            from uascma.pomdp.mdpsolvers import ValueIteration

            mdp_policy = ValueIteration().solve(pomdp.underlying_mdp())
            self.q_prior = np.where(self.available, mdp_policy.q_values, 0.0)
            if rollout_actions is None and s.rollout == "mdp":
                rollout_actions = mdp_policy.actions
        self.rollout_actions = (np.zeros(n_s, dtype=np.int64) if rollout_actions is None
                                else np.asarray(rollout_actions, dtype=np.int64))
        if self.rollout_actions.shape != (n_s,):
            raise ValueError(f"rollout_actions has shape {self.rollout_actions.shape}, "
                             f"expected {(n_s,)}")
        if not self.available[np.arange(n_s), self.rollout_actions].all():
            raise ValueError("the rollout policy takes an unavailable action")
        self._obs_dense = None
        self._n_a = n_a

        funcs = _kernel.COMPILED if use_compiled(s.compiled) else None
        self._f = funcs if funcs is not None else dict(_kernel.PYTHON)
        self.compiled = funcs is not None

    @property
    def seed(self) -> int:
        """The settings' seed (what :class:`uascma.pomdp.online.ExactBeliefAgent` derives its
        decisions' seeds from)."""
        return self.settings.seed

    # ---- the search ----

    def action(self, belief: np.ndarray | ParticleBelief) -> int:
        """The action of one search from ``belief`` (a probability vector ``(S,)`` or a
        :class:`ParticleBelief`) seeded by ``settings.seed``: the planner as a
        :class:`uascma.protocols.Policy` (the same belief gives the same action)."""
        return self.search(belief, self.settings.seed).action

    def root_mask(self, states: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Actions available in every state of ``states``; if none is, the actions of the most
        weighted state (the first one without weights)."""
        mask: np.ndarray = np.logical_and.reduce(self.available[np.unique(states)], axis=0)
        if mask.any():
            return mask
        k = 0 if weights is None else int(np.argmax(weights))
        result: np.ndarray = self.available[states[k]].copy()
        return result

    def search(self, root: np.ndarray | ParticleBelief, seed: int) -> SearchResult:
        """Search from ``root`` (a probability vector ``(S,)``, or a :class:`ParticleBelief`)
        with the budget of the settings and the 64-bit ``seed``."""
        start = time.perf_counter()
        if isinstance(root, ParticleBelief):
            states = np.asarray(root.particles, dtype=np.int64)
            weights = None
            cum = np.arange(1, len(states) + 1, dtype=np.float64) / len(states)
        else:
            b = np.asarray(root, dtype=np.float64)
            if b.shape != (self.pomdp.n_states,) or not np.isfinite(b).all() or b.sum() <= 0:
                raise ValueError("the root belief must be a non-negative vector over the "
                                 "states with positive mass")
            states = np.flatnonzero(b > 0).astype(np.int64)
            weights = b[states]
            cum = np.cumsum(weights) / weights.sum()
        cum = cum.copy()
        cum[-1] = np.inf
        s = self.settings
        budget = s.simulations
        n_a, n_o = self._n_a, self.pomdp.n_observations
        first = first_chunk(budget, s.seconds, _FIRST_CHUNK, "POMCP")
        tree = _Tree(first + 1, n_a, n_o)
        tree.h_mask[0] = self.root_mask(states, weights)
        if s.prior_visits > 0:  # the root's prior: the belief's mean of the MDP's Q (QMDP)
            w = (np.full(len(states), 1.0 / len(states)) if weights is None
                 else weights / weights.sum())
            tree.q_value[0] = w @ self.q_prior[states]
            tree.q_visits[0] = np.where(tree.h_mask[0], s.prior_visits, 0)
            tree.h_visits[0] = tree.q_visits[0].sum()
        rng = np.array([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64)
        path_h = np.zeros(self.max_depth + 1, dtype=np.int64)
        path_a = np.zeros(self.max_depth + 1, dtype=np.int64)
        path_r = np.zeros(self.max_depth + 1)
        done, chunk = 0, first
        simulate = self._f["simulate"]
        t_rows, o_rows = _kernel.Rows(*self.t_rows), _kernel.Rows(*self.o_rows)
        search = _kernel.Search(
            rewards=self.rewards, available=self.available, terminal=self.terminal,
            rollout_actions=self.rollout_actions, random_rollout=s.rollout == "random",
            discount=self.discount, max_depth=self.max_depth, exploration=self.exploration,
            q_prior=self.q_prior, prior_visits=s.prior_visits)
        path = _kernel.Path(h=path_h, a=path_a, r=path_r)
        while True:
            if budget is not None:
                chunk = min(chunk, budget - done)
            tree.grow(chunk)
            with np.errstate(over="ignore"):
                simulate(chunk, states, cum, t_rows, o_rows, search, _kernel.Tree(
                    h_visits=tree.h_visits, h_mask=tree.h_mask, q_visits=tree.q_visits,
                    q_value=tree.q_value, child=tree.child, counters=tree.counters,
                    rec_a=tree.rec[0], rec_o=tree.rec[1], rec_s=tree.rec[2]), rng, path)
            done += chunk
            if budget is not None and done >= budget:
                break
            if s.seconds is not None:
                chunk = next_chunk(start, s.seconds, done, chunk)
                if chunk == 0:
                    break
        return self._result(tree, done, time.perf_counter() - start)

    def _result(self, tree: _Tree, done: int, seconds: float) -> SearchResult:
        allowed = tree.h_mask[0].copy()
        visits = tree.q_visits[0].copy()
        q = np.where(visits > 0, tree.q_value[0], np.nan)
        tried = allowed & (visits > 0)
        if tried.any():
            scores = np.where(tried, tree.q_value[0], -np.inf)
            if self.settings.choose == "visits":
                action = int(np.argmax(np.where(tried, visits, -1)))
            else:
                action = int(np.argmax(scores))
            value = float(scores.max())
        else:  # the root is terminal (or the search ran no simulation): no estimate
            action = int(np.flatnonzero(allowed)[0])
            value = 0.0
        n_rec = int(tree.counters[1])
        return SearchResult(action, value, q, visits, allowed, done, int(tree.counters[0]),
                            seconds, tree.rec[:, :n_rec].T.copy())

    # ---- particle beliefs ----

    def initial_particles(self, belief: np.ndarray | None = None, seed: int = 0
                          ) -> ParticleBelief:
        """``particles`` states drawn from ``belief`` (the model's ``b0`` by default)."""
        b = self.pomdp.initial_belief if belief is None else np.asarray(belief, dtype=float)
        rng = named(seed & 0xFFFFFFFFFFFFFFFF, "initial-particles").generator()
        return ParticleBelief(rng.choice(len(b), size=self.settings.particles, p=b / b.sum()))

    def predict_distribution(self, particles: np.ndarray, action: int) -> np.ndarray:
        """``sum_i T[a][s_i, :] / K``: the exact prediction of the particles' distribution."""
        counts = np.bincount(particles, minlength=self.pomdp.n_states).astype(float)
        result: np.ndarray = (self.pomdp.transitions[action].T @ counts) / len(particles)
        return result

    def observation_column(self, action: int, observation: int) -> np.ndarray:
        """``P(o | s', a)`` for every reached state ``s'``."""
        return np.asarray(self.pomdp.observations[action][:, [observation]].toarray()).ravel()


@dataclass(frozen=True, eq=False)
class ParticleBelief:
    """A belief as an unweighted set of states (repeats carry the weight)."""

    particles: np.ndarray

    def probabilities(self, n_states: int) -> np.ndarray:
        """The empirical distribution ``(S,)``."""
        return np.bincount(self.particles, minlength=n_states) / len(self.particles)

    def update(self, planner: POMCPPlanner, result: SearchResult | np.ndarray | None,
               action: int,
               observation: int, seed: int, keep: np.ndarray | None = None
               ) -> tuple[ParticleBelief, BeliefUpdateInfo]:
        """The particle belief after the real ``action`` and ``observation``.

        Args:
            planner: the planner (its model and settings).
            result: the search that chose ``action`` (its first steps are the tree's particles
                for the real ``(a, o)``), or those first steps as a ``(K, 3)`` array of
                ``(a, o, s')``; ``None`` uses rejection only.
            seed: 64-bit seed of the reinvigoration draws.
            keep: optional ``(S,)`` bool: states the real system can be in now (a state
                outside is never kept; e.g. "the episode has not ended").
        Returns:
            ``(new belief, how it was made)`` (see the module docstring).
        """
        n = planner.settings.particles
        n_s = planner.pomdp.n_states
        keep_mask = (np.ones(n_s, dtype=np.bool_) if keep is None
                     else np.asarray(keep, dtype=np.bool_))
        out = np.zeros(n, dtype=np.int64)
        have = 0
        steps = result.first_steps if isinstance(result, SearchResult) else result
        if steps is not None and len(steps):
            match = steps[(steps[:, 0] == action) & (steps[:, 1] == observation), 2]
            match = match[keep_mask[match]]
            have = min(len(match), n)
            out[:have] = match[:have]
        from_tree = have
        rng = np.array([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64)
        f = planner._f
        t_rows, o_rows = _kernel.Rows(*planner.t_rows), _kernel.Rows(*planner.o_rows)
        prev = np.asarray(self.particles, dtype=np.int64)
        importance = ignored = False
        with np.errstate(over="ignore"):
            if have < n:
                have = int(f["propagate"](prev, int(action), int(observation),
                                          (n - have) * planner.settings.reinvigoration_draws,
                                          keep_mask, t_rows, o_rows, rng, out, have, n))
            rejection = have - from_tree
            if have == 0:  # one exact Bayes step from the particles' empirical distribution
                predicted = planner.predict_distribution(prev, action) * keep_mask
                posterior = predicted * planner.observation_column(action, observation)
                if posterior.sum() > 0:
                    importance = True
                else:  # the particles say o cannot happen: ignore it (keep the prediction)
                    ignored = True
                    posterior = predicted if predicted.sum() > 0 else \
                        planner.predict_distribution(prev, action)
                choice = named(seed & 0xFFFFFFFFFFFFFFFF, "importance").generator().choice(
                    n_s, size=n, p=posterior / posterior.sum())
                return (ParticleBelief(choice.astype(np.int64)),
                        BeliefUpdateInfo(from_tree, 0, importance, ignored))
        if have < n:  # a short set: resample it with replacement up to the set size
            fill = named(seed & 0xFFFFFFFFFFFFFFFF, "refill").generator().integers(
                0, have, n - have)
            out[have:] = out[fill]
        return ParticleBelief(out), BeliefUpdateInfo(from_tree, rejection)


class POMCPAgent:
    """POMCP as an online agent: search, act, update its own belief (particle or exact).

    The loop a Gymnasium environment or a ``.pomdp`` benchmark drives:
    ``a = agent.act(); ...; agent.update(a, o)``. Decision ``k`` of episode ``e`` is searched
    with the seed ``stream_seed(settings.seed, "episode", e, "step", k, "search")`` (its
    particle update ``... "update"``, the episode's initial particles ``"episode", e,
    "initial"``), so an episode is reproducible.

    Args:
        planner: the planner.
        keep: optional ``(S,)`` mask the belief is conditioned on after each step (see
            :meth:`ParticleBelief.update`).
    """

    def __init__(self, planner: POMCPPlanner, keep: np.ndarray | None = None):
        self.planner = planner
        self.keep = keep
        self.episode = -1
        self.last_result: SearchResult | None = None
        self.updates: list[BeliefUpdateInfo] = []
        self.reset()

    def reset(self, belief: np.ndarray | None = None) -> None:
        """Start an episode from ``belief`` (the model's ``b0`` by default)."""
        self.episode += 1
        self.step = 0
        self.last_result = None
        self.updates = []
        seed = self.planner.settings.seed
        b0 = self.planner.pomdp.initial_belief if belief is None else np.asarray(belief, float)
        if self.planner.settings.belief == "exact":
            from uascma.pomdp.updater import DiscreteUpdater

            self._updater = DiscreteUpdater.for_pomdp(self.planner.pomdp, self.keep)
            self.belief: np.ndarray | ParticleBelief = b0 / b0.sum()
        else:
            self.belief = self.planner.initial_particles(
                b0, stream_seed(seed, "episode", self.episode, "initial"))

    def act(self) -> int:
        """Search from the current belief and return the action."""
        self.last_result = self.planner.search(
            self.belief, stream_seed(self.planner.settings.seed, "episode", self.episode,
                                     "step", self.step, "search"))
        return self.last_result.action

    def update(self, action: int, observation: int) -> None:
        """Condition the belief on the real ``action`` and ``observation``."""
        if isinstance(self.belief, ParticleBelief):
            seed = stream_seed(self.planner.settings.seed, "episode", self.episode, "step",
                               self.step, "update")
            self.belief, info = self.belief.update(self.planner, self.last_result, action,
                                                   observation, seed, self.keep)
            self.updates.append(info)
        else:
            self.belief = self._updater.update(self.belief, action, observation)
        self.step += 1
        self.last_result = None

    def belief_vector(self) -> np.ndarray:
        """The current belief as probabilities ``(S,)``."""
        if isinstance(self.belief, ParticleBelief):
            return self.belief.probabilities(self.planner.pomdp.n_states)
        return np.asarray(self.belief)


@dataclass(frozen=True)
class POMCPSolver:
    """POMCP as a :class:`uascma.protocols.Solver`: ``solve(pomdp)`` is the online
    :class:`POMCPPlanner`, which searches at each decision (its ``action(belief)``).

    Attributes:
        settings: budget, exploration, rollouts, belief.
        rollout_actions: ``(S,)`` the rollouts' action per state (``None``: see
            :class:`POMCPPlanner`).
    """

    settings: POMCPSettings = field(default_factory=POMCPSettings)
    rollout_actions: np.ndarray | None = None

    def solve(self, pomdp: TabularPOMDP) -> POMCPPlanner:
        """The planner of ``pomdp``."""
        return POMCPPlanner(pomdp, self.settings, self.rollout_actions)

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[POMCPPlanner, PlannerInfo]:
        """The planner and the time it took to build it."""
        return timed_planner(lambda: self.solve(pomdp), "pomcp", self.settings)


def with_budget(settings: POMCPSettings, simulations: int | None = None,
                seconds: float | None = None) -> POMCPSettings:
    """``settings`` with another budget."""
    return replace(settings, simulations=simulations, seconds=seconds)


__all__ = [
    "BELIEFS",
    "ROLLOUTS",
    "BeliefUpdateInfo",
    "POMCPAgent",
    "POMCPPlanner",
    "POMCPSettings",
    "POMCPSolver",
    "ParticleBelief",
    "PlannerInfo",
    "SearchResult",
    "check_budget",
    "stream_seed",
    "with_budget",
]
