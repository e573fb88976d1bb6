"""Exact verification of the CMA policies: the Markov chain a policy induces on the model.

A policy that is a function of the true state, or of the state and a finite memory updated by the
observations, turns the CMA model into a finite Markov chain. Its states are the (flying state,
memory) pairs reachable from the flight's initial state, plus five outcome states:

========== ===================================================================================
C_original the original plan completed (C reached from nominal flight under NoOp, the
           transition-matrix simulator's definition)
C_landing  a safe emergency landing (C reached on a LandPract or LandASAP plan)
T          terminated (parachute)
FL         failure
E          the end (absorbing)
========== ===================================================================================

C is split in two because "completed the original plan" is a property of the transition into C
(from which state, under which action), not of C. Each outcome state pays its reward once and
goes to E. On this chain :mod:`uascma.pomdp.markov` computes exactly:

- **infinite horizon** (the whole flight, until C, T or FL): ``P(F failure)``, ``P(F T)``,
  ``P(F C_original)``, ``P(F C_landing)`` and the expected *undiscounted* reward, with one sparse
  linear solve for the expected visits of the transient states (every flying step completes its
  plan with probability >= 1/140 or terminates, so absorption is certain);
- **finite horizon** ``K`` (``steps``): the same quantities within ``K`` decisions, counted as the
  transition-matrix simulator counts them (a run still flying after ``K`` decisions is neither
  failed nor completed, and its reward is that of its ``K`` decisions).

Which policies, and how:

- ``true-mdp``, ``noop``, ``constrained-mdp``: functions of the state (memory size 1); the last
  one randomised, with its action probabilities in the chain.
- ``obs-mdp``: a function of the last observation. The memory is that observation (18 values,
  plus "none yet" at the first decision, when it acts on the initial belief's most probable
  state), so the product chain over (state, last observation) is finite: at most 108 x 19 flying
  states. It depends on ``P_o``.
- ``map-mdp``, ``pomdp``, ``qmdp``: functions of the Bayes belief, a continuous quantity; the
  beliefs reachable in ``K`` decisions are as many as the distinct observation histories the
  policy can meet (they grow geometrically with ``K`` for ``P_o < 1``), so no finite chain
  represents them exactly. They are refused with that reason (use ``uascma tmat run`` for them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse

from uascma.errors import UascmaError
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import OBSERVATION_NAMES, build_cma_pomdp, initial_belief
from uascma.model.states import ACTION_INDEX, N_TRANSIENT, STATE_INDEX, STATE_NAMES
from uascma.names import VERIFIABLE_POLICIES  # the one source; re-exported here
from uascma.policies import (
    POLICY_NAMES,
    ConstrainedMDPPolicy,
    NoOpPolicy,
    ObsMDPPolicy,
    PolicySettings,
    TrueMDPPolicy,
    make_policy,
)
from uascma.policies.constrained import solve_constrained
from uascma.pomdp import markov, storm
from uascma.pomdp.tabular import TabularMDP
from uascma.validate import check_p_obs

#: The outcome states of a verification chain, after the (state, memory) pairs.
OUTCOMES: tuple[str, ...] = ("C_original", "C_landing", "T", "FL", "E")


#: Why the belief-based policies are refused.
BELIEF_POLICY_REASON = (
    "acts on the Bayes belief, a continuous quantity: the beliefs it meets are as many as the "
    "distinct observation histories, so the chain it induces is not finite and cannot be "
    "verified exactly; estimate it by Monte Carlo with 'uascma tmat run'")

_NOMINAL = np.array([name.startswith("N|") for name in STATE_NAMES])
_NOOP = ACTION_INDEX["NoOp"]
_C, _T, _FL = (STATE_INDEX[n] for n in ("C", "T", "FL"))


class NotVerifiableError(UascmaError):
    """The policy does not induce a finite chain on the model."""


@dataclass(frozen=True)
class FiniteMemoryController:
    """A policy that acts on the true state and a finite memory updated by the observations.

    Attributes:
        action_probabilities: ``pi(a | s, m)``, shape ``(S, M, A)`` over the model's states.
        memory_update: ``m' = memory_update[m, o']`` after observing ``o'``, shape ``(M, O)``.
        initial_memory: the memory at the first decision.
        memory_names: ``M`` names, for the chain's state names.
    """

    action_probabilities: np.ndarray
    memory_update: np.ndarray
    initial_memory: int = 0
    memory_names: tuple[str, ...] = ("",)

    @classmethod
    def of_state_policy(cls, probabilities: np.ndarray, n_observations: int = 1
                        ) -> FiniteMemoryController:
        """A memoryless controller from ``(S,)`` action indices or ``(S, A)`` probabilities."""
        p = np.asarray(probabilities)
        if p.ndim == 1:
            onehot = np.zeros((len(p), len(ACTION_INDEX)))
            onehot[np.arange(len(p)), p] = 1.0
            p = onehot
        return cls(p[:, None, :].astype(float), np.zeros((1, n_observations), dtype=np.int64))


@dataclass(frozen=True, eq=False)
class InducedChain:
    """The chain a controller induces, restricted to the states reachable from the start.

    Attributes:
        transitions: sparse ``(n, n)`` row-stochastic matrix.
        rewards: ``(n,)`` reward on each visit (a flying state: ``sum_a pi(a) R(s, a)``; an
            outcome state: the end state's reward).
        initial: ``(n,)`` initial distribution.
        names: the ``n`` state names (``state`` or ``state @ memory``, then the outcomes).
        outcome: ``{outcome name: chain index}``.
        model_state: ``(n,)`` the model's state index of each chain state (-1 for outcomes).
    """

    transitions: sparse.csr_array
    rewards: np.ndarray
    initial: np.ndarray
    names: tuple[str, ...]
    outcome: dict[str, int]
    model_state: np.ndarray

    @property
    def n_states(self) -> int:
        return len(self.names)

    def label(self, outcome: str) -> np.ndarray:
        """``(n,)`` bool mask of one outcome state."""
        mask = np.zeros(self.n_states, dtype=bool)
        mask[self.outcome[outcome]] = True
        return mask


def induced_chain(mdp: TabularMDP, controller: FiniteMemoryController, initial: np.ndarray,
                  observations: np.ndarray | None = None) -> InducedChain:
    """Build the chain of ``controller`` on the CMA MDP from ``initial`` ``(S,)``.

    ``observations`` ``O[a, s', o]`` (the POMDP's) drive the memory; not needed for a
    memoryless controller.

    Raises:
        UascmaError: the controller takes an unavailable action in a reachable state.
    """
    pi = np.asarray(controller.action_probabilities, dtype=float)
    n_mem = pi.shape[1]
    update = np.asarray(controller.memory_update, dtype=np.int64)
    if n_mem > 1 and observations is None:
        raise UascmaError("a controller with memory needs the observation model")
    obs = (np.ones((mdp.n_actions, mdp.n_states, 1)) if observations is None
           else np.asarray(observations, dtype=float))
    n_fly = N_TRANSIENT * n_mem
    end = {name: n_fly + k for k, name in enumerate(OUTCOMES)}
    n = n_fly + len(OUTCOMES)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    rewards = np.zeros(n)
    t = mdp.transitions
    for s in range(N_TRANSIENT):
        base = s * n_mem + np.arange(n_mem)
        for a in range(mdp.n_actions):
            w = pi[s, :, a]
            if not w.any():
                continue
            rewards[base] += w * mdp.rewards[s, a]
            nxt = np.flatnonzero(t[a, s, :N_TRANSIENT])
            if len(nxt):
                s2, o2 = np.nonzero(obs[a, nxt] > 0)
                p = t[a, s, nxt[s2]] * obs[a, nxt[s2], o2]
                mem2 = update[:, o2]                                  # (M, k)
                rows.append(np.repeat(base, len(p)))
                cols.append((nxt[s2][None, :] * n_mem + mem2).ravel())
                vals.append((w[:, None] * p[None, :]).ravel())
            c_name = "C_original" if (_NOMINAL[s] and a == _NOOP) else "C_landing"
            for e, name in ((_C, c_name), (_T, "T"), (_FL, "FL")):
                if t[a, s, e] > 0:
                    rows.append(base)
                    cols.append(np.full(n_mem, end[name]))
                    vals.append(w * t[a, s, e])
    for name, e in (("C_original", _C), ("C_landing", _C), ("T", _T), ("FL", _FL)):
        rows.append(np.array([end[name]]))
        cols.append(np.array([end["E"]]))
        vals.append(np.array([1.0]))
        rewards[end[name]] = mdp.rewards[e, 0]
    rows.append(np.array([end["E"]]))
    cols.append(np.array([end["E"]]))
    vals.append(np.array([1.0]))
    p_full = sparse.coo_array((np.concatenate(vals), (np.concatenate(rows),
                                                      np.concatenate(cols))),
                              shape=(n, n)).tocsr()
    p0 = np.zeros(n)
    start = np.asarray(initial, dtype=float)
    for s in np.flatnonzero(start).tolist():
        if s < N_TRANSIENT:
            p0[s * n_mem + controller.initial_memory] += start[s]
        else:
            p0[end[{"C": "C_landing", "T": "T", "FL": "FL", "E": "E"}[STATE_NAMES[s]]]] += start[s]
    keep = markov.reachable_mask(p_full, p0)
    keep[n_fly:] = True
    idx = np.flatnonzero(keep)
    model_state = np.concatenate([np.repeat(np.arange(N_TRANSIENT), n_mem),
                                  np.full(len(OUTCOMES), -1)])
    memory = np.concatenate([np.tile(np.arange(n_mem), N_TRANSIENT),
                             np.full(len(OUTCOMES), -1)])
    fly = idx[idx < n_fly]
    for k in fly:  # reachable flying states must only use available actions
        s, m = divmod(int(k), n_mem)
        bad = np.flatnonzero((pi[s, m] > 0) & ~mdp.available[s])
        if len(bad):
            raise UascmaError(f"the policy takes {mdp.actions[bad[0]]} in {STATE_NAMES[s]}, "
                              "where it is not available")
    names = []
    for k in idx:
        if k >= n_fly:
            names.append(OUTCOMES[k - n_fly])
        elif n_mem == 1:
            names.append(STATE_NAMES[model_state[k]])
        else:
            names.append(f"{STATE_NAMES[model_state[k]]} @ {controller.memory_names[memory[k]]}")
    position = {int(k): i for i, k in enumerate(idx)}
    return InducedChain(
        transitions=markov.as_csr(p_full[idx][:, idx]),
        rewards=rewards[idx],
        initial=p0[idx],
        names=tuple(names),
        outcome={name: position[end[name]] for name in OUTCOMES},
        model_state=model_state[idx],
    )


@dataclass(frozen=True)
class Verification:
    """Exact outcome probabilities and expected undiscounted reward of a policy.

    ``steps`` is ``None`` for the whole flight (infinite horizon), else the number of decisions;
    ``p_flying`` is then the probability of still flying after them.
    """

    policy: str
    battery: str
    p_obs: float | None
    steps: int | None
    p_failure: float
    p_terminate: float
    p_complete: float
    p_safe_landing: float
    expected_reward: float
    p_flying: float
    chain_states: int

    def as_json(self) -> dict[str, float]:
        """The five numbers ``uascma verify --json`` prints."""
        return {"p_failure": self.p_failure, "p_terminate": self.p_terminate,
                "p_complete": self.p_complete, "p_safe_landing": self.p_safe_landing,
                "expected_reward": self.expected_reward}

    def as_dict(self) -> dict:
        """Every field, JSON-ready."""
        return dict(self.__dict__)


def analyse_chain(chain: InducedChain, steps: int | None = None) -> dict[str, float]:
    """Outcome probabilities and expected undiscounted reward of an induced chain.

    Infinite horizon (``steps=None``): each outcome state is visited at most once, so its expected
    visits are its reach probability; one linear solve gives them all and the reward. Finite
    horizon: the distributions ``p_0 .. p_K``; an outcome reached at decision ``k <= K`` counts
    with its reward, a flying state's reward counts for ``t < K``.
    """
    out = {name: chain.outcome[name] for name in OUTCOMES}
    if steps is None:
        absorbing = chain.label("E")
        visits = markov.expected_visits(chain.transitions, chain.initial, absorbing)
        probs = {name: float(visits[k]) for name, k in out.items() if name != "E"}
        reward = float(visits @ chain.rewards)
        flying = 0.0
    else:
        if steps < 1:
            raise UascmaError(f"steps must be >= 1, got {steps}")
        p = markov.propagate(chain.transitions, chain.initial, steps)
        ends = np.zeros(chain.n_states, dtype=bool)
        ends[[out[n] for n in OUTCOMES if n != "E"]] = True
        fly = chain.model_state >= 0
        probs = {name: float(p[:, k].sum()) for name, k in out.items() if name != "E"}
        reward = float((p[:-1, fly] @ chain.rewards[fly]).sum()
                       + (p[:, ends] @ chain.rewards[ends]).sum())
        flying = float(p[-1, fly].sum())
    return {"p_failure": probs["FL"], "p_terminate": probs["T"],
            "p_complete": probs["C_original"], "p_safe_landing": probs["C_landing"],
            "expected_reward": reward, "p_flying": flying}


def controller_for(policy, p_obs: float | None = None) -> tuple[FiniteMemoryController, bool]:
    """The finite-memory controller of a policy object; ``(controller, needs_observations)``.

    Raises:
        NotVerifiableError: the policy acts on the belief (see the module docstring).
    """

    n_s = len(STATE_NAMES)
    if isinstance(policy, TrueMDPPolicy):
        return FiniteMemoryController.of_state_policy(policy.mdp_policy.actions), False
    if isinstance(policy, NoOpPolicy):
        return FiniteMemoryController.of_state_policy(np.full(n_s, _NOOP)), False
    if isinstance(policy, ConstrainedMDPPolicy):
        return FiniteMemoryController.of_state_policy(policy.probabilities), False
    if isinstance(policy, ObsMDPPolicy):
        n_o = len(OBSERVATION_NAMES)
        actions = policy.mdp_policy.actions
        per_memory = np.append(actions[policy.reconstructed_states(np.arange(n_o))],
                               actions[int(np.argmax(policy.initial_belief))])
        pi = np.zeros((n_s, n_o + 1, len(ACTION_INDEX)))
        pi[:, np.arange(n_o + 1), per_memory] = 1.0
        update = np.tile(np.arange(n_o), (n_o + 1, 1))
        return FiniteMemoryController(pi, update, initial_memory=n_o,
                                      memory_names=(*OBSERVATION_NAMES, "none")), True
    raise NotVerifiableError(f"policy {policy.name!r} {BELIEF_POLICY_REASON}")


def verify_policy(name: str, *, battery: str = "G", p_obs: float | None = None,
                  steps: int | None = None, config: ModelConfig | None = None,
                  max_failure: float | None = None, policy: Any = None) -> Verification:
    """Verify the policy called ``name`` from ``N|NF|MM1|<battery>|RM1`` (the tmat start).

    Args:
        name: one of :data:`VERIFIABLE_POLICIES` (the belief-based ones are refused).
        battery: ``G``, ``M`` or ``P``.
        p_obs: observation accuracy, needed by ``obs-mdp`` only.
        steps: ``None`` for the whole flight, else the number of decisions (the tmat limit).
        config: the model config (the paper's when ``None``).
        max_failure: ``constrained-mdp``'s bound (default: the policies' default).
        policy: an already made policy object to verify instead of making ``name``.
    """

    if name not in POLICY_NAMES:
        raise UascmaError(f"unknown policy {name!r} (expected one of {', '.join(POLICY_NAMES)})")
    if name not in VERIFIABLE_POLICIES:
        raise NotVerifiableError(f"policy {name!r} {BELIEF_POLICY_REASON}")
    if battery not in ("G", "M", "P"):
        raise UascmaError(f"battery health must be one of G, M, P, not {battery!r}")
    if name == "obs-mdp" and p_obs is None:
        raise UascmaError("obs-mdp acts on the observations: give the observation accuracy P_o")
    if p_obs is not None:
        check_p_obs(p_obs)
    config = load_model_config() if config is None else config
    settings = PolicySettings() if max_failure is None else PolicySettings(max_failure=max_failure)
    if policy is None:
        policy = make_policy(name, p_obs=1.0 if p_obs is None else p_obs, battery=battery,
                             config=config, settings=settings)
    controller, needs_obs = controller_for(policy)
    mdp = build_cma_mdp(config)
    obs = None
    if needs_obs:
        if p_obs is None:
            raise UascmaError("the policy acts on the observations: give the observation "
                              "accuracy P_o")
        obs = build_cma_pomdp(config, p_obs=p_obs, battery=battery).dense_observations()
    chain = induced_chain(mdp, controller, initial_belief(config, battery), obs)
    numbers = analyse_chain(chain, steps)
    return Verification(name, battery, p_obs if needs_obs else None, steps,
                        chain_states=chain.n_states, **numbers)


def verify_policies(names: Sequence[str], *, battery: str, p_obs: float | None = None,
                    steps: int | None = None, config: ModelConfig | None = None
                    ) -> list[Verification]:
    """:func:`verify_policy` for each name that can be verified (others are skipped)."""
    return [verify_policy(n, battery=battery, p_obs=p_obs, steps=steps, config=config)
            for n in names if n in VERIFIABLE_POLICIES and (n != "obs-mdp" or p_obs is not None)]


@dataclass(frozen=True)
class FailureBounds:
    """The least and the greatest P(failure) over every policy of the model, from the start."""

    battery: str
    p_failure_min: float
    p_failure_max: float

    def as_dict(self) -> dict:
        """JSON-ready."""
        return dict(self.__dict__)


def failure_bounds(*, battery: str = "G", config: ModelConfig | None = None) -> FailureBounds:
    """``Pmin`` and ``Pmax`` of ``F failure`` over all policies of the CMA MDP (value iteration,
    :func:`uascma.pomdp.markov.optimal_reach_probability`), from ``N|NF|MM1|<battery>|RM1``."""
    config = load_model_config() if config is None else config
    mdp = build_cma_mdp(config)
    target = np.zeros(mdp.n_states, dtype=bool)
    target[_FL] = True
    bounds = markov.optimal_reach_probability(mdp.transitions, mdp.available, target)
    s0 = int(np.argmax(initial_belief(config, battery)))
    return FailureBounds(battery, float(bounds.minimum[s0]), float(bounds.maximum[s0]))


#: PCTL queries on a policy's chain, by the key of :meth:`Verification.as_json`.
STORM_CHAIN_QUERIES: dict[str, str] = {
    "p_failure": 'P=? [F "failure"]',
    "p_terminate": 'P=? [F "terminated"]',
    "p_complete": 'P=? [F "complete_original"]',
    "p_safe_landing": 'P=? [F "safe_landing"]',
    "expected_reward": 'R{"reward"}=? [F "end"]',
}


def storm_verification(name: str, *, battery: str = "G", p_obs: float | None = None,
                       config: ModelConfig | None = None) -> dict[str, float]:
    """The whole-flight numbers of :func:`verify_policy` computed by Storm instead, plus
    ``Pmax=? [F "failure"]`` and ``Pmin=? [F "failure"]`` over every policy of the MDP.

    Needs stormpy (``pip install 'uascma[verify]'``); :class:`UascmaError` otherwise.
    """

    storm.stormpy_module()
    config = load_model_config() if config is None else config
    if name not in VERIFIABLE_POLICIES:
        raise NotVerifiableError(f"policy {name!r} {BELIEF_POLICY_REASON}")
    if name == "obs-mdp" and p_obs is None:
        raise UascmaError("obs-mdp acts on the observations: give the observation accuracy P_o")
    policy = make_policy(name, p_obs=1.0 if p_obs is None else p_obs, battery=battery,
                         config=config)
    controller, needs_obs = controller_for(policy)
    mdp = build_cma_mdp(config)
    obs = (build_cma_pomdp(config, p_obs=p_obs, battery=battery).dense_observations()
           if needs_obs and p_obs is not None else None)
    chain = induced_chain(mdp, controller, initial_belief(config, battery), obs)
    labels = {"failure": chain.label("FL"), "terminated": chain.label("T"),
              "complete_original": chain.label("C_original"),
              "safe_landing": chain.label("C_landing"), "end": chain.label("E")}
    start = int(np.argmax(chain.initial))
    dtmc = storm.build_dtmc(chain.transitions, labels, start, chain.rewards)
    out = {key: storm.check(dtmc, query) for key, query in STORM_CHAIN_QUERIES.items()}
    target = np.zeros(mdp.n_states, dtype=bool)
    target[_FL] = True
    model = storm.build_mdp(mdp.transitions, mdp.available, {"failure": target},
                            int(np.argmax(initial_belief(config, battery))))
    out["p_failure_max"] = storm.check(model, 'Pmax=? [F "failure"]')
    out["p_failure_min"] = storm.check(model, 'Pmin=? [F "failure"]')
    return out


def tradeoff_curve(deltas: Sequence[float] | np.ndarray, *, battery: str = "G",
                   config: ModelConfig | None = None, steps: int | None = None) -> list[dict]:
    """The constrained policy for each failure bound, verified independently of its LP.

    Returns one dict per bound: ``max_failure``, the LP's ``lp_p_complete`` and
    ``lp_p_failure``, the chain's ``p_complete``, ``p_failure`` (and the rest of
    :meth:`Verification.as_json`, over ``steps`` decisions or the whole flight) and the states
    where the policy randomises.
    """

    config = load_model_config() if config is None else config
    out = []
    for delta in deltas:
        probs, _, info = solve_constrained(config, battery=battery, max_failure=float(delta))
        policy = ConstrainedMDPPolicy(probs, info)
        v = verify_policy("constrained-mdp", battery=battery, steps=steps, config=config,
                          policy=policy)
        out.append({"max_failure": float(delta), "lp_p_complete": info.p_complete,
                    "lp_p_failure": info.p_failure, **v.as_json(),
                    "randomised_states": list(info.randomised_states)})
    return out
