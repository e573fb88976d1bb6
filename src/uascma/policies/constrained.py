"""The safety-constrained policy ``constrained-mdp``: the most completions under a failure bound.

Maximise P(complete the original plan) subject to P(failure) <= delta, from the initial state of
the flight (``N|NF|MM1|<battery>|RM1``), over every policy of the CMA MDP, by the occupation-measure
linear program of constrained MDPs (:mod:`uascma.pomdp.cmdp`). Both probabilities are expected
total "rewards" of the transient (flying) part of the chain: a step from ``s`` under ``a``
completes the original plan with ``T[a, s, C]`` when ``s`` is in nominal flight and ``a`` is NoOp,
and fails with ``T[a, s, FL]``. Infinite horizon: the probabilities are those of the whole flight
(until C, T or FL), not of the first 100 decisions.

The objective says nothing about how a flight that does not complete its plan ends, and a
termination (parachute, vehicle lost) never fails while a landing sometimes does, so among the
optimal policies the LP would as happily terminate as land. A second, lexicographic objective
breaks the tie: among the policies with the best completion (to HiGHS's tolerance), the most
safe emergency landings. (Below the unconstrained optimum every unit of failure budget buys
completion, so the tie is rarely there and the constrained policy terminates rather than lands.)

The result is a stationary policy that may randomise (in at most one state: one constraint).
Randomness: :meth:`ConstrainedMDPPolicy.actions` takes one uniform per run; the transition-matrix
simulator passes ``u(run, t)`` from its counter-based stream (seeded by the master seed, keyed by
the run's global index and the decision), so a run's choices do not depend on the batch or the
number of workers. Callers that pass none (the high-fidelity executive) get draws from the
policy's own ``numpy.random.Generator`` seeded with ``seed``: reproducible for the same sequence
of calls on a freshly made policy.

In states the constrained policy never visits from its initial state (zero occupation: they do
not affect its guarantees), it falls back to the reward-optimal MDP policy's action, so that it
is defined everywhere (a high-fidelity abstraction may produce a state the model says is
unreachable).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uascma.errors import UascmaError
from uascma.model.config import ModelConfig
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import initial_belief
from uascma.model.states import ACTION_INDEX, N_TRANSIENT, STATE_INDEX, STATE_NAMES
from uascma.pomdp.cmdp import ConstrainedSolution, OccupationMeasureLP
from uascma.pomdp.mdpsolvers import ValueIteration
from uascma.streams import stream

#: The default failure bound: one failure in a thousand flights.
DEFAULT_MAX_FAILURE = 1e-3

_C, _FL = STATE_INDEX["C"], STATE_INDEX["FL"]
_NOMINAL = np.array([name.startswith("N|") for name in STATE_NAMES])


def completion_and_failure_rewards(transitions: np.ndarray
                                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-step ``(S, A)`` probabilities of completing the original plan now, of failing now and
    of landing safely at an emergency site now."""
    n_a, n_s, _ = transitions.shape
    completion = np.zeros((n_s, n_a))
    completion[:, ACTION_INDEX["NoOp"]] = transitions[ACTION_INDEX["NoOp"], :, _C] * _NOMINAL
    landing = transitions[:, :, _C].T - completion
    failure = transitions[:, :, _FL].T.copy()
    for table in (completion, failure, landing):
        table[N_TRANSIENT:] = 0.0
    return completion, failure, landing


@dataclass(frozen=True)
class ConstrainedSolveInfo:
    """What the LP found: its objective and constraint at the optimum, and the bound."""

    max_failure: float
    p_complete: float
    p_failure: float
    randomised_states: tuple[str, ...]
    battery: str

    def as_dict(self) -> dict:
        """JSON-ready."""
        return {"max_failure": self.max_failure, "p_complete": self.p_complete,
                "p_failure": self.p_failure, "randomised_states": list(self.randomised_states),
                "battery": self.battery}


def solve_constrained(config: ModelConfig, *, battery: str, max_failure: float
                      ) -> tuple[np.ndarray, ConstrainedSolution, ConstrainedSolveInfo]:
    """Solve the CMDP; returns the ``(S, A)`` action probabilities (defined in every state), the
    LP's solution and a summary.

    Raises:
        UascmaError: ``max_failure`` outside [0, 1].
        CMDPInfeasibleError: no policy fails with probability <= ``max_failure`` (the message
            gives the minimum achievable).
    """
    if not 0.0 <= max_failure <= 1.0:
        raise UascmaError(f"the failure bound must be in [0, 1], not {max_failure}")
    mdp = build_cma_mdp(config)
    completion, failure, landing = completion_and_failure_rewards(mdp.transitions)
    transient = np.zeros(mdp.n_states, dtype=bool)
    transient[:N_TRANSIENT] = True
    solution = OccupationMeasureLP().solve(
        mdp.transitions, mdp.available, initial_belief(config, battery), transient,
        completion, failure[None], np.array([max_failure]), secondary=landing)
    fallback = ValueIteration().solve(mdp).actions
    probs = solution.policy.copy()
    unvisited = ~solution.visited
    probs[unvisited] = 0.0
    probs[np.flatnonzero(unvisited), fallback[unvisited]] = 1.0
    info = ConstrainedSolveInfo(max_failure, solution.objective, float(solution.costs[0]),
                                tuple(mdp.states[s] for s in solution.randomised_states), battery)
    return probs, solution, info


@dataclass(eq=False)
class ConstrainedMDPPolicy:
    """A stationary, possibly randomised policy on the true state.

    Attributes:
        probabilities: ``pi(a | s)``, shape ``(S, A)``, rows summing to 1.
        info: what the LP found.
        seed: seed of the fallback stream used when a caller passes no uniforms.
    """

    probabilities: np.ndarray
    info: ConstrainedSolveInfo | None = None
    seed: int = 0
    name: str = "constrained-mdp"
    uses_belief: bool = False
    #: the simulator passes ``uniforms`` (one per run) when a policy asks for them
    uses_random_stream: bool = True
    uses_run_ids: bool = False
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.probabilities, dtype=float)
        if np.any(p < 0) or np.any(np.abs(p.sum(axis=1) - 1.0) > 1e-9):
            raise UascmaError("a constrained policy's rows must be distributions over actions")
        self.probabilities = p
        self._cumulative = np.cumsum(p, axis=1)
        self._cumulative[:, -1] = np.inf
        self._rng = stream(self.seed, "constrained-mdp", "uniforms")

    @property
    def deterministic(self) -> bool:
        """Whether the policy picks one action in every state."""
        return bool(np.all(self.probabilities.max(axis=1) == 1.0))

    def actions(self, states, beliefs, observations, map_states=None, *, uniforms=None,
                run_ids=None):
        """Action indices ``(N,)``; ``uniforms`` ``(N,)`` in [0, 1) drive the random choices
        (see :class:`uascma.protocols.BatchPolicy`)."""
        states = np.asarray(states)
        u = self._rng.random(len(states)) if uniforms is None else np.asarray(uniforms)
        return (self._cumulative[states] <= u[:, None]).sum(axis=1).astype(np.int64)

    def action(self, belief_or_state) -> int:
        """The action at the true state index ``belief_or_state`` (one draw of the policy's own
        generator)."""
        return int(self.actions(np.array([int(belief_or_state)]), None, None)[0])

    def reset(self) -> None:
        """Nothing to forget: the fallback generator runs on across flights (a caller that
        wants each flight's choices on its own stream passes ``uniforms``)."""


def make_constrained_policy(config: ModelConfig, *, battery: str, max_failure: float,
                            seed: int = 0) -> ConstrainedMDPPolicy:
    """Solve the CMDP from the flight's initial state with this battery health."""
    if battery not in ("G", "M", "P"):
        raise UascmaError(f"constrained-mdp needs a known battery health (G, M or P) for its "
                          f"initial state, not {battery!r}")
    probs, _, info = solve_constrained(config, battery=battery, max_failure=max_failure)
    return ConstrainedMDPPolicy(probs, info, seed)


__all__ = [
    "DEFAULT_MAX_FAILURE",
    "ConstrainedMDPPolicy",
    "ConstrainedSolveInfo",
    "completion_and_failure_rewards",
    "make_constrained_policy",
    "solve_constrained",
]
