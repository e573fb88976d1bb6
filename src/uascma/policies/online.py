"""The online planners behind the batch interface: ``pomcp`` (:mod:`uascma.pomdp.pomcp`, with
its own particle beliefs, :class:`POMCPPolicy`), ``despot`` and ``pomcpow``
(:mod:`uascma.pomdp.despot`, :mod:`uascma.pomdp.pomcpow`, from the simulators' exact belief,
:class:`OnlinePlannerPolicy`).

The simulators call ``actions(states, beliefs, observations, map_states, uniforms=...)`` for a
batch of runs; POMCP plans one run at a time, so the call loops over the runs, each with its own
search tree and its own seed. A run's seed at a decision is derived from the uniform the caller
passes for it (the transition-matrix simulator's counter-based ``u(run, t, policy)``, the
high-fidelity executive's policy stream), so a run's choices depend on the master seed, the run
and the decision only: not on the batch, the other runs or the number of workers. The policy
never reads the true state.

Beliefs (``POMCPSettings.belief``):

- ``"exact"``: the root states of every search are drawn from the belief the caller passes (the
  simulators' Bayes filter, conditioned on the flight going on). Stateless.
- ``"particle"``: each run keeps its own particle set, updated after every step from the tree's
  particles for the action taken and the observation received, with the reinvigoration of
  :meth:`uascma.pomdp.pomcp.ParticleBelief.update`, and conditioned on the flight going on (no
  particle in C, T, FL or E). A run is told apart by the ``run_ids`` the transition-matrix
  simulator passes (else by its row in the batch) and starts afresh at its first decision
  (``observations is None``), on :meth:`POMCPPolicy.reset`, or when its particle set shares no
  state with the caller's belief (a new flight through a reused policy, or an action the caller
  replaced: then the particles are drawn anew from that belief, counted in ``resyncs``).

The unknown battery-health prior (``battery="unknown"``) needs nothing special: the root belief
is the model's ``b0`` spread over G, M and P, and the tree's simulations draw the battery health
from it, where an offline policy needs a solve per prior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uascma.errors import UascmaError
from uascma.model.states import END_STATES, STATE_NAMES
from uascma.names import DEFAULT_POMCP_SIMULATIONS
from uascma.pomdp.online import check_budget
from uascma.pomdp.pomcp import (
    BeliefUpdateInfo,
    ParticleBelief,
    POMCPPlanner,
    stream_seed,
)
from uascma.streams import stream

_FLYING = np.array([name not in END_STATES for name in STATE_NAMES])


def decision_seed(base: int, uniform: float) -> int:
    """The seed of one search: the planner's seed and the caller's uniform for the run and
    decision (``action`` draws its own), the same for a single belief and for a batch."""
    return stream_seed(base, "decision", int(uniform * 2.0**53))


@dataclass
class _Run:
    particles: ParticleBelief
    action: int = -1
    #: the search's first steps ``(a, o, s')`` for the action taken (int32: a run's memory)
    steps: np.ndarray | None = None


@dataclass(eq=False)
class POMCPPolicy:
    """POMCP over the CMA POMDP, one tree per run and decision (see the module docstring).

    Attributes:
        planner: the planner (model, budget, exploration, rollouts, belief).
        seed: seed of the decisions when a caller passes no uniforms.
    """

    planner: POMCPPlanner
    seed: int = 0
    name: str = "pomcp"
    uses_belief: bool = True
    uses_random_stream: bool = True
    uses_run_ids: bool = True
    #: the root value estimates ``(N,)`` of the last call's searches
    last_values: np.ndarray = field(init=False, repr=False)
    resyncs: int = field(init=False, default=0)
    #: how the particle updates went: ``{"from_tree", "rejection", "importance",
    #: "ignored_observation"}`` counts of updates that took each route
    update_counts: dict[str, int] = field(init=False, repr=False)
    _runs: dict[int, _Run] = field(init=False, default_factory=dict, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = stream(self.seed, "pomcp", "uniforms")
        self.update_counts = dict.fromkeys(("from_tree", "rejection", "importance",
                                            "ignored_observation"), 0)
        self.last_values = np.zeros(0)
        n_s = self.planner.pomdp.n_states
        self._keep = _FLYING if len(_FLYING) == n_s else np.ones(n_s, dtype=bool)

    def reset(self) -> None:
        """Forget every run's particle set (a new batch of flights starts)."""
        self._runs.clear()

    def _count(self, info: BeliefUpdateInfo) -> None:
        c = self.update_counts
        if info.ignored_observation:
            c["ignored_observation"] += 1
        elif info.importance:
            c["importance"] += 1
        elif info.rejection:
            c["rejection"] += 1
        else:
            c["from_tree"] += 1

    def _root(self, key: int, belief: np.ndarray, observation: int | None, seed: int
              ) -> ParticleBelief:
        planner = self.planner
        run = self._runs.get(key)
        if observation is None or run is None or run.action < 0:
            particles = planner.initial_particles(belief, stream_seed(seed, "initial"))
        else:
            particles, info = run.particles.update(planner, run.steps, run.action,
                                                   int(observation), stream_seed(seed, "update"),
                                                   self._keep)
            self._count(info)
            if not np.any(belief[particles.particles] > 0):
                self.resyncs += 1
                particles = planner.initial_particles(belief, stream_seed(seed, "initial"))
        self._runs[key] = _Run(particles)
        return particles

    def action(self, belief_or_state) -> int:
        """One search from the belief ``belief_or_state`` ``(S,)``, as the first decision of a
        run (seeded from the policy's generator; the runs' particle sets are left alone)."""
        belief = np.asarray(belief_or_state, dtype=float)
        seed = decision_seed(self.planner.settings.seed, self._rng.random())
        root = (self.planner.initial_particles(belief, stream_seed(seed, "initial"))
                if self.planner.settings.belief == "particle" else belief)
        return int(self.planner.search(root, seed).action)

    def actions(self, states, beliefs, observations, map_states=None, *, uniforms=None,
                run_ids=None):
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`. ``uniforms``
        ``(N,)`` seed each run's search; ``run_ids`` ``(N,)`` tell the runs apart (particle
        belief)."""
        beliefs = np.asarray(beliefs, dtype=float)
        n = beliefs.shape[0]
        u = self._rng.random(n) if uniforms is None else np.asarray(uniforms, dtype=float)
        keys = np.arange(n) if run_ids is None else np.asarray(run_ids)
        particle = self.planner.settings.belief == "particle"
        out = np.zeros(n, dtype=np.int64)
        values = np.zeros(n)
        base = self.planner.settings.seed
        for i in range(n):
            seed = decision_seed(base, u[i])
            if particle:
                obs = None if observations is None else int(observations[i])
                root = self._root(int(keys[i]), beliefs[i], obs, seed)
                result = self.planner.search(root, seed)
                run = self._runs[int(keys[i])]
                steps = result.first_steps
                run.action = result.action
                run.steps = steps[steps[:, 0] == result.action].astype(np.int32)
            else:
                result = self.planner.search(beliefs[i], seed)
            out[i] = result.action
            values[i] = result.value
        if particle and run_ids is not None:  # runs not asked about have ended: forget them
            alive = {int(k) for k in keys}
            for k in [k for k in self._runs if k not in alive]:
                del self._runs[k]
        self.last_values = values
        return out


@dataclass(eq=False)
class OnlinePlannerPolicy:
    """An online planner that searches from the caller's exact belief (``despot``:
    :class:`uascma.pomdp.despot.DESPOTPlanner`, ``pomcpow``:
    :class:`uascma.pomdp.pomcpow.POMCPOWPlanner`) behind the batch interface: one search per
    run and decision, seeded from the caller's uniform for the run as ``pomcp``'s are, so a
    run's choices depend on the master seed, the run and the decision only. Stateless: the
    simulators' Bayes filter is the belief. The policy never reads the true state.

    Attributes:
        planner: anything with ``search(belief, seed)`` returning a result with ``action`` and
            ``value``, and ``settings.seed``.
        name: the policy's name.
        seed: seed of the decisions when a caller passes no uniforms.
    """

    planner: Any
    name: str
    seed: int = 0
    uses_belief: bool = True
    uses_random_stream: bool = True
    uses_run_ids: bool = False
    #: the root value estimates ``(N,)`` of the last call's searches
    last_values: np.ndarray = field(init=False, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = stream(self.seed, self.name, "uniforms")
        self.last_values = np.zeros(0)

    def reset(self) -> None:
        """Nothing to forget: every search starts from the belief it is given."""

    def action(self, belief_or_state) -> int:
        """One search from the belief ``belief_or_state`` ``(S,)``."""
        seed = decision_seed(self.planner.settings.seed, self._rng.random())
        return int(self.planner.search(np.asarray(belief_or_state, dtype=float), seed).action)

    def actions(self, states, beliefs, observations, map_states=None, *, uniforms=None,
                run_ids=None):
        """Action indices ``(N,)``; see :class:`uascma.protocols.BatchPolicy`. ``uniforms``
        ``(N,)`` seed each run's search."""
        beliefs = np.asarray(beliefs, dtype=float)
        n = beliefs.shape[0]
        u = self._rng.random(n) if uniforms is None else np.asarray(uniforms, dtype=float)
        out = np.zeros(n, dtype=np.int64)
        values = np.zeros(n)
        base = self.planner.settings.seed
        for i in range(n):
            result = self.planner.search(beliefs[i], decision_seed(base, u[i]))
            out[i] = result.action
            values[i] = result.value
        self.last_values = values
        return out


__all__ = ["OnlinePlannerPolicy", "POMCPPolicy"]


# ---- command-line options (the parser's half: uascma.cli.pomcp, which imports nothing heavy)

def pomcp_options(args) -> dict:
    """The :class:`uascma.policies.PolicySettings` fields the ``--pomcp-*`` options set."""

    sims, seconds = getattr(args, "pomcp_sims", None), getattr(args, "pomcp_seconds", None)

    if sims is not None:
        check_budget(sims, "--pomcp-sims", integer=True)
        sims = int(sims)
    if seconds is not None:
        check_budget(seconds, "--pomcp-seconds")
    if sims is None and seconds is None:
        sims = DEFAULT_POMCP_SIMULATIONS
    c = getattr(args, "pomcp_exploration", None)
    if c is not None and not (math.isfinite(c) and c >= 0):
        raise UascmaError(f"--pomcp-exploration must be a finite number >= 0, not {c!r}")
    out = {"pomcp_simulations": sims, "pomcp_seconds": seconds}
    k = getattr(args, "pomcp_prior_visits", None)
    if k is not None and k < 0:
        raise UascmaError(f"--pomcp-prior-visits must be a whole number >= 0, not {k!r}")
    for key in ("exploration", "rollout", "belief", "prior_visits"):
        value = getattr(args, f"pomcp_{key}", None)
        if value is not None:
            out[f"pomcp_{key}"] = value
    for flag, attr, key in (("--despot-trials", "despot_trials", "despot_trials"),
                            ("--pomcpow-sims", "pomcpow_sims", "pomcpow_simulations")):
        value = getattr(args, attr, None)
        if value is not None:
            check_budget(value, flag, integer=True)
            out[key] = int(value)
    return out
