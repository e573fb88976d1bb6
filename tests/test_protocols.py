"""Every solver, policy and belief updater implements the protocols of :mod:`uascma.protocols`,
and the calls through them give what the objects' own methods give.

The generic solvers are called on the Tiger problem, the paper's policies on the CMA POMDP; a
solver class added to :mod:`uascma.pomdp` without being listed here fails
:func:`test_every_solver_class_of_the_pomdp_package_is_checked`.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import uascma.pomdp
from exact_pomdp import ExactValueIteration
from uascma import protocols
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.names import POLICY_NAMES
from uascma.persist import LockContext
from uascma.policies import PolicySettings, make_policy
from uascma.pomdp.blind import BlindLowerBound
from uascma.pomdp.despot import DESPOTSettings, DESPOTSolver
from uascma.pomdp.fib import FIBSolver
from uascma.pomdp.mdpsolvers import LinearProgram, PolicyIteration, ValueIteration, _MDPSolver
from uascma.pomdp.pomcp import POMCPSettings, POMCPSolver
from uascma.pomdp.pomcpow import POMCPOWSettings, POMCPOWSolver
from uascma.pomdp.qmdp import QMDPSolver, UpperBoundSolver
from uascma.pomdp.registry import MDP_SOLVERS, POMDP_SOLVERS
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.toy_models import tiger_pomdp
from uascma.pomdp.updater import CompiledUpdater, DiscreteUpdater
from uascma.protocols import (
    BatchPolicy,
    Policy,
    PolicyTable,
    SolveDiagnostics,
    Solver,
    TabularPolicy,
    Updater,
)

MDP_SOLVER_OBJECTS = [ValueIteration(), PolicyIteration(), LinearProgram()]
POMDP_SOLVER_OBJECTS = [
    QMDPSolver(), FIBSolver(), BlindLowerBound(), ExactValueIteration(max_horizon=8),
    SARSOPSolver(precision=1e-2, timeout=60.0),
    POMCPSolver(POMCPSettings(simulations=200, particles=100, compiled=False)),
    DESPOTSolver(DESPOTSettings(trials=20, scenarios=50, compiled=False)),
    POMCPOWSolver(POMCPOWSettings(simulations=200, compiled=False)),
]
#: classes of uascma.pomdp with a ``solve`` method that are not Solvers of one problem object,
#: and why
NOT_SOLVERS = {
    # the constrained MDP's linear program takes the arrays of its objective and constraints
    "OccupationMeasureLP": "solve(transitions, available, initial, transient, rewards, ...)",
    # bases whose subclasses are the solvers (each checked below): the MDP solvers' solve and
    # solve_info over their values, the upper bounds' over their swept vectors
    "_MDPSolver": "the base of ValueIteration, PolicyIteration and LinearProgram",
    "UpperBoundSolver": "the base of QMDPSolver and FIBSolver",
}


def _name(obj) -> str:
    return type(obj).__name__


@pytest.fixture(scope="module")
def tiger():
    return tiger_pomdp()


def test_every_solver_class_of_the_pomdp_package_is_checked():
    # the package's solvers (the exact oracle is a test module: tests/exact_pomdp.py)
    checked = {_name(s) for s in MDP_SOLVER_OBJECTS + POMDP_SOLVER_OBJECTS
               if type(s).__module__.startswith("uascma.")}
    found = set()
    for info in pkgutil.walk_packages(uascma.pomdp.__path__, "uascma.pomdp."):
        module = importlib.import_module(info.name)
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == info.name and callable(getattr(cls, "solve", None)):
                found.add(name)
    assert found - set(NOT_SOLVERS) == checked


def test_the_solver_bases_are_abstract():
    # a subclass that forgets the method its base's solve is built on fails when it is made,
    # not when it is first solved
    for base in (_MDPSolver, UpperBoundSolver, LockContext):
        assert inspect.isabstract(base), base
        with pytest.raises(TypeError, match="abstract"):
            base()


@pytest.mark.parametrize("solver", MDP_SOLVER_OBJECTS, ids=_name)
def test_mdp_solvers_are_solvers_of_policies(solver, tiger):
    mdp = tiger.underlying_mdp()
    assert isinstance(solver, Solver)
    policy, info = protocols.solve_info(solver, mdp)
    assert isinstance(policy, Policy) and isinstance(info, SolveDiagnostics)
    assert isinstance(info.as_dict(), dict)
    again = protocols.solve(solver, mdp)
    # a known state: open the door away from the tiger, whichever the solver
    assert protocols.action(again, 0) == mdp.actions.index("open-right")
    assert protocols.action(policy, 1) == mdp.actions.index("open-left")


@pytest.mark.parametrize("solver", POMDP_SOLVER_OBJECTS, ids=_name)
def test_pomdp_solvers_are_solvers_of_belief_policies(solver, tiger):
    assert isinstance(solver, Solver)
    policy, info = protocols.solve_info(solver, tiger)
    assert isinstance(policy, Policy) and isinstance(info, SolveDiagnostics)
    assert isinstance(info.as_dict(), dict)
    a = protocols.action(policy, tiger.initial_belief)
    assert 0 <= a < tiger.n_actions
    if not isinstance(solver, BlindLowerBound):  # a blind policy never listens
        # almost sure of the tiger on the left: open the right door
        assert protocols.action(policy, np.array([0.999, 0.001])) == tiger.actions.index(
            "open-right")
    assert isinstance(protocols.solve(solver, tiger), Policy)


def test_the_registry_makes_solvers():
    for entry in (*MDP_SOLVERS.values(), *POMDP_SOLVERS.values()):
        solver = entry.make(precision=0.5, timeout=5.0, verbose=False)
        assert isinstance(solver, Solver), entry.name
    assert POMDP_SOLVERS["sarsop"].make(precision=0.25, timeout=3.0).precision == 0.25


@pytest.mark.parametrize("kernels_compiled", [False, True])
def test_updaters_agree_through_the_protocol(kernels_compiled, tiger):
    discrete = DiscreteUpdater.for_pomdp(tiger)
    compiled = CompiledUpdater(tiger.dense_transitions(), tiger.dense_observations(),
                               compiled=kernels_compiled)
    b = tiger.initial_belief
    for updater in (discrete, compiled):
        assert isinstance(updater, Updater)
    for a, o in [(0, 0), (0, 0), (0, 1), (1, 0)]:
        nb = protocols.update(discrete, b, a, o)
        assert np.allclose(protocols.update(compiled, b, a, o), nb, atol=1e-12)
        b = nb
    assert np.allclose(protocols.update(discrete, tiger.initial_belief, 0, 0), [0.85, 0.15])


# ---- the paper's policies on the CMA POMDP ----

SETTINGS = PolicySettings(sarsop_precision=1.0, sarsop_timeout=20.0, pomcp_simulations=20,
                          pomcp_particles=50)


@pytest.fixture(scope="module")
def cma():
    pomdp = build_cma_pomdp(load_model_config(), p_obs=0.8, battery="G")
    policies = {name: make_policy(name, p_obs=0.8, battery="G", settings=SETTINGS)
                for name in POLICY_NAMES}
    return pomdp, policies


def test_every_named_policy_is_a_batch_policy(cma):
    pomdp, policies = cma
    rng = np.random.default_rng(0)
    n = 6
    states = rng.choice(np.flatnonzero(pomdp.initial_belief > 0), n)
    beliefs = np.zeros((n, pomdp.n_states))
    beliefs[np.arange(n), states] = 1.0
    observations = rng.integers(pomdp.n_observations, size=n)
    for name, policy in policies.items():
        assert isinstance(policy, BatchPolicy) and isinstance(policy, Policy), name
        assert policy.name == name
        policy.reset()
        a = np.asarray(policy.actions(states, beliefs, observations, np.argmax(beliefs, axis=1),
                                      uniforms=rng.random(n), run_ids=np.arange(n)))
        assert a.shape == (n,) and pomdp.available[states, a].all(), name
        # one decision through the protocol: the policy's own input
        single = {"state": int(states[0]), "belief": beliefs[0],
                  "observation": int(observations[0]), "nothing": None}
        x = single[_reads(name)]
        assert pomdp.available[states[0], protocols.action(policy, x)], name


def _reads(name: str) -> str:
    """What ``action`` takes for the named policy (the package docstring's definitions)."""
    return {"true-mdp": "state", "constrained-mdp": "state", "obs-mdp": "observation",
            "noop": "nothing"}.get(name, "belief")


def test_single_decisions_agree_with_the_batch(cma):
    pomdp, policies = cma
    rng = np.random.default_rng(1)
    for name in ("true-mdp", "map-mdp", "obs-mdp", "noop", "pomdp", "qmdp"):
        policy = policies[name]
        for _ in range(5):
            s = int(rng.choice(np.flatnonzero(pomdp.initial_belief > 0)))
            b = rng.dirichlet(np.ones(3))
            belief = np.zeros(pomdp.n_states)
            belief[[s, s + 1, s + 2]] = b
            o = int(rng.integers(pomdp.n_observations))
            batch = int(policy.actions(np.array([s]), belief[None], np.array([o]))[0])
            x = {"state": s, "belief": belief, "observation": o, "nothing": None}[_reads(name)]
            assert protocols.action(policy, x) == batch, name
    obs = policies["obs-mdp"]
    assert protocols.action(obs, None) == int(obs.actions(np.zeros(1, int), None, None)[0])


def test_tabular_policies_give_their_decisions_as_a_table(cma):
    pomdp, policies = cma
    tabular = {name for name, p in policies.items() if isinstance(p, TabularPolicy)}
    assert tabular == {"true-mdp", "map-mdp", "obs-mdp", "noop"}
    rng = np.random.default_rng(2)
    n = 50
    states = rng.integers(pomdp.n_states, size=n)
    beliefs = rng.dirichlet(np.ones(pomdp.n_states), size=n)
    observations = rng.integers(pomdp.n_observations, size=n)
    for name in sorted(tabular):
        policy = policies[name]
        table = policy.policy_table()
        assert isinstance(table, PolicyTable) and table.actions.shape == (pomdp.n_states,)
        if table.reads == "state":
            expected = table.actions[states]
        elif table.reads == "map_state":
            expected = table.actions[np.argmax(beliefs, axis=1)]
        else:
            expected = table.actions[table.observation_states[observations]]
            first = policy.actions(states, beliefs, None)
            assert (first == table.first_action).all()
        assert (policy.actions(states, beliefs, observations) == expected).all(), name


def test_a_policy_table_says_what_it_reads():
    with pytest.raises(ValueError, match="reads must be one of"):
        PolicyTable("belief", np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="observation_states"):
        PolicyTable("observation", np.zeros(3, dtype=np.int64))
