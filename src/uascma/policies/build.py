"""Making a named policy from a model config: solve what it needs, cache what is slow.

SARSOP solves are the slow part (seconds to a minute at low observability), so a solved POMDP
policy is cached as an ``.npz`` keyed by everything it depends on: the config's SHA-256, the
observation accuracy, the battery health of the initial belief, the solver's settings and
search revision (:meth:`uascma.pomdp.sarsop.SARSOPSolver.cache_key`), the SHA-256 of the POMDP's
arrays (:func:`model_digest`) and the package version. The entry records that key inside the
file (its header) as well as in its name: an entry whose recorded key is not the one asked for
(a file copied over another, an entry of an older layout) is not used; it is solved again, with
one line on stderr. Processes that ask for the same policy at once solve it once: the first
solves it under the entry's lock, the others wait and load it
(:func:`uascma.persist.load_or_produce`); a cache folder that cannot be written is one error
before the solve starts. A policy solved
with a timeout depends on the machine's speed; the cache makes a campaign reproducible once it
has been solved.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import sparse

from uascma import __version__
from uascma.errors import ModelFileError, UascmaError
from uascma.io import atomic_write_json
from uascma.io import default_cache_dir as default_cache_dir  # re-exported (one source)
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import build_cma_pomdp
from uascma.names import (  # the one source; re-exported here
    DEFAULT_DESPOT_TRIALS,
    DEFAULT_POMCP_EXPLORATION,
    DEFAULT_POMCP_PRIOR_VISITS,
    DEFAULT_POMCP_SIMULATIONS,
    DEFAULT_POMCPOW_SIMULATIONS,
    DEFAULT_SARSOP_PRECISION,
    DEFAULT_SARSOP_TIMEOUT_S,
    POLICY_NAMES,
)
from uascma.persist import (
    content_key,
    hasher,
    load_or_produce,
    sha256_hex,
    writable_cache_folder,
)
from uascma.policies import policies as policy_classes
from uascma.policies.constrained import DEFAULT_MAX_FAILURE, make_constrained_policy
from uascma.policies.policies import Policy
from uascma.pomdp.despot import DESPOTSettings
from uascma.pomdp.mdpsolvers import ValueIteration
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.pomcp import POMCPSettings
from uascma.pomdp.pomcpow import POMCPOWSettings
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.tabular import TabularPOMDP

logger = logging.getLogger(__name__)

#: The CMA's POMDP policies are SARSOP's pruned lower-bound set, as APPL's ``pomdpsol`` writes
#: a policy (:attr:`uascma.pomdp.sarsop.SARSOPSolver.closed_policy` off). On the CMA model
#: its greedy policy earns what the closed set's does, episode by episode, with far fewer
#: vectors to score at each decision (``benchmarks/bench_sarsop_closed.py``, BENCHMARKS.md).
CMA_CLOSED_POLICY = False
#: The CMA's policies are solved without the trials' descent backups
#: (:attr:`uascma.pomdp.sarsop.SARSOPSolver.descent_backups` off): on the 12 paper cells both
#: searches reach the precision with the same bounds to 1e-4, in times that differ both ways
#: (``benchmarks/bench_sarsop_descent.py``, its table in BENCHMARKS.md), and the published
#: results and the policy caches were made without them.
CMA_DESCENT_BACKUPS = False


def cma_sarsop_solver(precision: float, timeout: float | None,
                      verbose: bool = False) -> SARSOPSolver:
    """The SARSOP settings the CMA's POMDP policies are solved with."""
    return SARSOPSolver(precision=precision, timeout=timeout, closed_policy=CMA_CLOSED_POLICY,
                        descent_backups=CMA_DESCENT_BACKUPS, verbose=verbose)


@dataclass(frozen=True)
class PolicySettings:
    """How the POMDP policies are solved.

    Attributes:
        sarsop_precision: SARSOP's target gap at b0 (reward units).
        sarsop_timeout: SARSOP's time limit in seconds (``None``: none).
        cache_dir: folder of solved policies; ``None`` disables the cache.
        verbose: show SARSOP's progress table on stderr.
        max_failure: ``constrained-mdp``'s bound on P(failure) over the whole flight.
        pomcp_simulations, pomcp_seconds: ``pomcp``'s budget per decision (simulations, or
            seconds with ``pomcp_simulations=None``; both: whichever comes first).
        pomcp_exploration: ``pomcp``'s UCB constant (``None``: the one-step reward range).
        pomcp_rollout: ``mdp`` or ``random`` default policy of the rollouts.
        pomcp_belief: ``particle`` or ``exact``.
        pomcp_particles: size of the particle belief.
        pomcp_prior_visits: new tree nodes start at the MDP's Q-values as if tried this often.
        pomcp_choose: ``value`` (largest root Q) or ``visits`` (most simulated root action).
        pomcp_seed: seed of the searches (each run and decision derives its own).
        despot_trials: ``despot``'s trials per decision (of its default 500 scenarios).
        pomcpow_simulations: ``pomcpow``'s simulations per decision (with ``pomcp``'s UCB
            constant ``pomcp_exploration``).
    """

    sarsop_precision: float = DEFAULT_SARSOP_PRECISION
    sarsop_timeout: float | None = DEFAULT_SARSOP_TIMEOUT_S
    cache_dir: Path | None = None
    verbose: bool = False
    max_failure: float = DEFAULT_MAX_FAILURE
    pomcp_simulations: int | None = DEFAULT_POMCP_SIMULATIONS
    pomcp_seconds: float | None = None
    pomcp_exploration: float | None = DEFAULT_POMCP_EXPLORATION
    # the generic planner's own defaults (uascma.pomdp.pomcp.POMCPSettings: one source)
    pomcp_rollout: str = POMCPSettings.rollout
    pomcp_belief: str = POMCPSettings.belief
    pomcp_particles: int = POMCPSettings.particles
    pomcp_prior_visits: int = DEFAULT_POMCP_PRIOR_VISITS
    pomcp_choose: str = POMCPSettings.choose
    pomcp_seed: int = POMCPSettings.seed
    despot_trials: int = DEFAULT_DESPOT_TRIALS
    pomcpow_simulations: int = DEFAULT_POMCPOW_SIMULATIONS

    def __post_init__(self) -> None:
        self.pomcp_settings()  # a bad budget is an error when the settings are made
        self.despot_settings()
        self.pomcpow_settings()

    def despot_settings(self) -> DESPOTSettings:
        """The :class:`uascma.pomdp.despot.DESPOTSettings` of ``despot`` (validated)."""
        return DESPOTSettings(trials=self.despot_trials, seed=self.pomcp_seed)

    def pomcpow_settings(self) -> POMCPOWSettings:
        """The :class:`uascma.pomdp.pomcpow.POMCPOWSettings` of ``pomcpow`` (validated)."""
        return POMCPOWSettings(simulations=self.pomcpow_simulations,
                               exploration=self.pomcp_exploration, seed=self.pomcp_seed)

    def pomcp_settings(self) -> POMCPSettings:
        """The :class:`uascma.pomdp.pomcp.POMCPSettings` of ``pomcp`` (validated)."""
        return POMCPSettings(simulations=self.pomcp_simulations, seconds=self.pomcp_seconds,
                             exploration=self.pomcp_exploration, rollout=self.pomcp_rollout,
                             belief=self.pomcp_belief, particles=self.pomcp_particles,
                             prior_visits=self.pomcp_prior_visits, choose=self.pomcp_choose,
                             seed=self.pomcp_seed)


def model_digest(pomdp: TabularPOMDP) -> str:
    """SHA-256 of a POMDP's arrays and names: two models with the same digest are the same
    model (the policy cache's check that an entry was solved for the model asked for)."""
    h = hasher()
    for matrix in (*pomdp.transitions, *pomdp.observations):
        m = sparse.csr_array(matrix)
        m.sort_indices()
        for part in (m.shape, m.indptr.astype(np.int64), m.indices.astype(np.int64),
                     m.data.astype(np.float64)):
            h.update(np.ascontiguousarray(part).tobytes())
    for array in (pomdp.rewards, pomdp.initial_belief, pomdp.available):
        h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    h.update(json.dumps([pomdp.discount, pomdp.states, pomdp.actions, pomdp.observation_names,
                         list(pomdp.terminal)]).encode())
    return h.hexdigest()


def _key_differences(found: dict | None, key: dict) -> str:
    """What a cache entry's recorded key says that the key asked for does not."""
    if found is None:
        return "it records no key"
    def shown(value: object) -> str:
        if isinstance(value, dict):
            return "other settings"
        text = repr(value)
        return text[:13] + "...'" if isinstance(value, str) and len(value) > 16 else text

    wanted = json.loads(json.dumps(key, sort_keys=True))
    diff = [f"{k} {shown(found.get(k))}, not {shown(v)}" for k, v in wanted.items()
            if found.get(k) != v]
    diff += [f"{k} {shown(found[k])}" for k in found if k not in wanted]
    return "it was solved for " + "; ".join(diff) if diff else "its key differs"


def _solve_sarsop(config: ModelConfig, p_obs: float, battery: str,
                  settings: PolicySettings, observation_model: np.ndarray | None = None,
                  pomdp: TabularPOMDP | None = None) -> AlphaVectorPolicy:
    solver = cma_sarsop_solver(settings.sarsop_precision, settings.sarsop_timeout,
                               settings.verbose)
    if pomdp is None:
        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery,
                                observation_model=observation_model)
    # the solver's settings and search revision: a policy of another search is not this one's
    key = {"config_sha256": config.sha256, "p_obs": p_obs, "battery": battery,
           "sarsop": solver.cache_key(), "version": __version__,
           "model_sha256": model_digest(pomdp)}
    if observation_model is not None:  # a learned observation model
        key["observation_model_sha256"] = sha256_hex(
            np.ascontiguousarray(observation_model, dtype=float).tobytes())

    def solve() -> tuple[AlphaVectorPolicy, Any]:
        policy, info = solver.solve_info(pomdp)
        # said when the settings ask for the solver's progress, a debug record otherwise
        logger.log(logging.INFO if settings.verbose else logging.DEBUG,
                   "sarsop P_o=%s battery=%s: [%.5f, %.5f] in %.1f s (%s)", p_obs, battery,
                   info.lower, info.upper, info.time_s, info.stopped_by)
        return policy, info

    if settings.cache_dir is None:
        return solve()[0]
    path = Path(settings.cache_dir) / "policies" / f"sarsop-{content_key(key)[:20]}.npz"
    said: list[str] = []

    def load(p: Path) -> tuple[AlphaVectorPolicy, Any] | None:
        if not p.exists():
            return None
        try:
            cached, header = AlphaVectorPolicy.load_with_header(p)
        except ModelFileError as exc:  # a corrupt cache entry is rebuilt, not fatal
            if not said:
                logger.warning("%s; solving the policy again", exc)
            said.append(str(exc))
            return None
        recorded = None if header is None else header.get("key")
        if recorded == json.loads(json.dumps(key, sort_keys=True)):
            return cached, None
        if not said:
            logger.info("the cached policy %s is not the one asked for (%s); solving it "
                        "again", p, _key_differences(recorded, key))
        said.append(str(p))
        return None

    def produce() -> tuple[AlphaVectorPolicy, Any]:
        writable_cache_folder(path.parent, what="policy cache")  # before a long solve
        return solve()

    def store(solved: tuple[AlphaVectorPolicy, Any], p: Path) -> None:
        policy, info = solved
        policy.save(p, header={"key": key})
        atomic_write_json(p.with_suffix(".json"), {**key, **info.as_dict()})

    return load_or_produce(path, load, produce, store, what="policy cache entry")[0]


def make_policy(name: str, *, p_obs: float, battery: str, config: ModelConfig | None = None,
                settings: PolicySettings | None = None,
                observation_model: np.ndarray | None = None) -> Policy:
    """Build the policy called ``name`` (one of :data:`POLICY_NAMES`).

    Args:
        name: the policy's name.
        p_obs: observation accuracy of the POMDP the belief-based policies are solved for.
        battery: ``G``, ``M``, ``P`` or ``unknown``: the initial belief's battery health.
        config: the model config (the paper's when ``None``).
        settings: how to solve the POMDP policies.
        observation_model: a ``(112, 18)`` observation matrix to make the belief-based policies
            for instead of the paper's model at ``p_obs`` (a learned one, docs/observations.md).
    """
    om = observation_model
    if name not in POLICY_NAMES:
        raise UascmaError(f"unknown policy {name!r} (expected one of {', '.join(POLICY_NAMES)})")
    config = load_model_config() if config is None else config
    settings = PolicySettings() if settings is None else settings
    if name == "noop":
        return policy_classes.NoOpPolicy()
    if name == "constrained-mdp":
        return make_constrained_policy(config, battery=battery, max_failure=settings.max_failure)
    if name == "pomcp":
        from uascma.policies.online import POMCPPolicy
        from uascma.pomdp.pomcp import POMCPPlanner

        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery, observation_model=om)
        rollout = ValueIteration().solve(build_cma_mdp(config)).actions
        return POMCPPolicy(POMCPPlanner(pomdp, settings.pomcp_settings(), rollout),
                           seed=settings.pomcp_seed)
    if name in ("despot", "pomcpow"):
        from uascma.policies.online import OnlinePlannerPolicy
        from uascma.pomdp.despot import DESPOTPlanner
        from uascma.pomdp.pomcpow import POMCPOWPlanner

        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery, observation_model=om)
        planner = (DESPOTPlanner(pomdp, settings.despot_settings()) if name == "despot"
                   else POMCPOWPlanner(pomdp, settings.pomcpow_settings()))
        return OnlinePlannerPolicy(planner, name=name)
    if name in ("pomdp", "qmdp"):
        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery, observation_model=om)
        if name == "qmdp":
            from uascma.pomdp.qmdp import QMDPSolver

            alpha = QMDPSolver().solve(pomdp)
        else:
            alpha = _solve_sarsop(config, p_obs, battery, settings, om, pomdp)
        return policy_classes.AlphaVectorBeliefPolicy(alpha, pomdp.available, name=name)
    mdp_policy = ValueIteration().solve(build_cma_mdp(config))
    if name == "true-mdp":
        return policy_classes.TrueMDPPolicy(mdp_policy)
    if name == "map-mdp":
        return policy_classes.MAPMDPPolicy(mdp_policy)
    pomdp = build_cma_pomdp(config, p_obs=p_obs, battery=battery, observation_model=om)
    return policy_classes.ObsMDPPolicy(mdp_policy, pomdp.initial_belief)


def settings_dict(settings: PolicySettings) -> dict:
    """The settings as JSON-ready values."""
    d = asdict(settings)
    d["cache_dir"] = None if settings.cache_dir is None else str(settings.cache_dir)
    return d
