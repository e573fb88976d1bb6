"""DESPOT (uascma.pomdp.despot) and POMCPOW (uascma.pomdp.pomcpow), checked against closed
forms, SARSOP's policy and their own interpreted loops; the shared agent and bounds of
uascma.pomdp.online."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import sparse

from uascma.errors import UascmaError
from uascma.pomdp.despot import DESPOTPlanner, DESPOTSettings, DESPOTSolver
from uascma.pomdp.online import (
    ExactBeliefAgent,
    ModelArrays,
    csr_cumulative,
    default_bounds,
    depth_limit,
    play_episode,
)
from uascma.pomdp.pomcp import POMCPPlanner, POMCPSettings
from uascma.pomdp.pomcpow import POMCPOWPlanner, POMCPOWSettings, POMCPOWSolver
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

#: SARSOP's bounds at b0 for Tiger (BENCHMARKS.md, the SARSOP section)
TIGER_LOWER, TIGER_UPPER = 19.3711, 19.3721


def one_step_pomdp(rewards: np.ndarray, belief: np.ndarray) -> TabularPOMDP:
    """States 0..n-1 and an absorbing, zero-reward end state n: every action ends the episode
    after one reward, so the optimal action at ``b`` is ``argmax_a sum_s b(s) R(s, a)``."""
    n, n_a = rewards.shape
    t = np.zeros((n + 1, n + 1))
    t[:, n] = 1.0
    o = np.zeros((n + 1, 2))
    o[:, 0] = 1.0
    model = TabularPOMDP(
        transitions=tuple(sparse.csr_array(t) for _ in range(n_a)),
        observations=tuple(sparse.csr_array(o) for _ in range(n_a)),
        rewards=np.vstack([rewards, np.zeros((1, n_a))]), initial_belief=np.append(belief, 0.0),
        discount=0.95, states=(*(f"s{i}" for i in range(n)), "end"),
        actions=tuple(f"a{i}" for i in range(n_a)), observation_names=("o0", "o1"),
        terminal=(n,))
    check_pomdp(model).raise_if_failed()
    return model


def planners(model, compiled=None, **kw):
    return (DESPOTPlanner(model, DESPOTSettings(trials=kw.get("trials", 40),
                                                scenarios=kw.get("scenarios", 100),
                                                compiled=compiled)),
            POMCPOWPlanner(model, POMCPOWSettings(simulations=kw.get("simulations", 400),
                                                  compiled=compiled)))


def same_result(a, b) -> None:
    assert a.action == b.action and a.nodes == b.nodes
    for name in ("action_lower", "action_upper", "q_values", "visits"):
        if hasattr(a, name):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-9)


# ---- closed forms ------------------------------------------------------------------------------

def test_one_step_pomdp_despot_finds_the_optimal_action_and_the_scenarios_value():
    rewards = np.array([[1.0, 0.0, 0.4], [0.0, 1.0, 0.4]])
    belief = np.array([0.62, 0.38])
    model = one_step_pomdp(rewards, belief)
    k = 4000
    r = DESPOTPlanner(model, DESPOTSettings(trials=5, scenarios=k)).search(
        np.append(belief, 0.0), seed=3)
    assert r.action == 0
    # the lower bound of a0 is the mean of K Bernoulli(0.62) rewards: its value after one step
    # is exact (the end state is worth 0), so lower and upper agree
    se = math.sqrt(0.62 * 0.38 / k)
    assert abs(r.action_lower[0] - 0.62) < 5 * se
    assert r.action_upper[0] == pytest.approx(r.action_lower[0], abs=1e-9)
    assert r.action_lower[2] == pytest.approx(0.4, abs=1e-12)  # a2 pays 0.4 in every state
    assert r.lower == pytest.approx(r.upper, abs=1e-9)


def test_one_step_pomdp_pomcpow_finds_the_optimal_action_and_value():
    rewards = np.array([[1.0, 0.0, 0.4], [0.0, 1.0, 0.4]])
    belief = np.array([0.62, 0.38])
    model = one_step_pomdp(rewards, belief)
    r = POMCPOWPlanner(model, POMCPOWSettings(simulations=20_000, exploration=0.5)).search(
        np.append(belief, 0.0), seed=1)
    assert r.action == 0
    se = math.sqrt(0.62 * 0.38 / r.visits[0])
    assert abs(r.value - 0.62) < 5 * se
    assert r.q_values[2] == pytest.approx(0.4, abs=1e-12)


def test_depth_limit_is_where_the_discount_falls_below_the_tolerance():
    assert depth_limit(0.95, 1e-2) == 90  # 0.95**90 = 0.0099 < 0.01 <= 0.95**89
    assert 0.95 ** 90 < 1e-2 <= 0.95 ** 89
    assert depth_limit(0.0, 1e-2) == 1
    with pytest.raises(UascmaError):
        depth_limit(0.95, 1.0)


def test_csr_cumulative_rows_sample_the_distribution():
    rows = np.array([[0.0, 0.25, 0.75], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0]])
    ptr, idx, cum = csr_cumulative(rows)
    assert ptr.tolist() == [0, 2, 3, 5]
    assert idx.tolist() == [1, 2, 0, 0, 1]  # the empty row gets column 0
    np.testing.assert_array_equal(cum, [0.25, np.inf, np.inf, 0.5, np.inf])


def test_default_bounds_bracket_sarsop_on_tiger():
    model = tiger_pomdp()
    b = model.initial_belief
    low, up = default_bounds(model, "blind", "qmdp")
    assert (low @ b).max() <= TIGER_LOWER
    for upper in ("qmdp", "fib", "mdp"):
        assert (default_bounds(model, "blind", upper)[1] @ b).max() >= TIGER_UPPER
    # the MDP value is looser than QMDP, QMDP looser than the fast informed bound
    fib = (default_bounds(model, upper="fib")[1] @ b).max()
    mdp = (default_bounds(model, upper="mdp")[1] @ b).max()
    assert fib <= (up @ b).max() + 1e-12 <= mdp + 2e-12
    with pytest.raises(UascmaError, match="upper bound"):
        default_bounds(model, upper="sawtooth")


# ---- the compiled loops against the interpreted ones ---------------------------------------------

@pytest.mark.parametrize("which", [0, 1])
def test_same_seed_same_tree_compiled_or_interpreted(which):
    models = [tiger_pomdp()] + [random_pomdp(np.random.default_rng(i), n_states=4, n_actions=3,
                                             n_observations=3, discount=0.9)
                                for i in range(3)]
    for model in models:
        fast = planners(model, compiled=True)[which]
        slow = planners(model, compiled=False)[which]
        a = fast.search(model.initial_belief, seed=7)
        b = slow.search(model.initial_belief, seed=7)
        same_result(a, b)
        c = fast.search(model.initial_belief, seed=8)
        assert (c.nodes, c.action) != (a.nodes, a.action) or not np.allclose(
            getattr(c, "action_lower", getattr(c, "q_values", None)),
            getattr(a, "action_lower", getattr(a, "q_values", None)), equal_nan=True)


@pytest.mark.parametrize("which", [0, 1])
def test_tree_does_not_depend_on_the_initial_capacity(which):
    model = tiger_pomdp()
    planner = planners(model, trials=60, simulations=600)[which]
    ample = planner.search(model.initial_belief, seed=11)
    tiny = planner.search(model.initial_belief, seed=11, capacity=(2, 4) if which else (1, 1))
    same_result(ample, tiny)


def test_despot_s_next_search_starts_at_the_size_the_last_reached():
    """A planner's arrays start each search at the size its previous search grew them to;
    the search is the one a fresh planner makes."""
    model = tiger_pomdp()
    used = planners(model, trials=60, simulations=600)[0]
    first = used.search(model.initial_belief, seed=3)
    grown = used._capacity
    assert grown is not None and grown[0] > 64  # the first search grew them
    again = used.search(model.initial_belief, seed=11)
    assert used._capacity == grown  # started there and needed no more
    fresh = planners(model, trials=60, simulations=600)[0].search(model.initial_belief, seed=11)
    same_result(again, fresh)
    assert first.nodes > 0


def test_cma_masks_are_never_violated(paper_config):
    from uascma.model.pomdp import build_cma_pomdp

    model = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    rng = np.random.default_rng(2)
    for planner in planners(model, trials=20, simulations=300):
        for _ in range(5):
            support = rng.choice(model.n_states - 4, size=3, replace=False)
            b = np.zeros(model.n_states)
            b[support] = rng.dirichlet(np.ones(3))
            r = planner.search(b, seed=int(rng.integers(1 << 30)))
            assert model.available[support, r.action].all()


# ---- against SARSOP --------------------------------------------------------------------------

def tiger_sarsop_actions(beliefs):
    from uascma.pomdp.sarsop import SARSOPSolver

    policy = SARSOPSolver(precision=1e-4, timeout=30).solve(tiger_pomdp())
    return [int(policy.action(b)) for b in beliefs]


def test_tiger_decisions_agree_with_sarsop():
    """Listen while unsure, open the other door when sure: at beliefs of the tiger on the left
    of 0.5 (b0), 0.85 (one growl), 0.97 (two), 0.15 and 0.03 (the mirror images), both planners
    take SARSOP's action."""
    model = tiger_pomdp()
    beliefs = [np.array([p, 1 - p]) for p in (0.5, 0.85, 0.15, 0.97, 0.03, 0.995)]
    expected = tiger_sarsop_actions(beliefs)
    despot = DESPOTPlanner(model, DESPOTSettings(trials=1000))  # 300 still listen at 0.03
    pomcpow = POMCPOWPlanner(model, POMCPOWSettings(simulations=5000))
    for b, a in zip(beliefs, expected, strict=True):
        assert despot.search(b, seed=1).action == a, b
        assert pomcpow.search(b, seed=1).action == a, b


@pytest.mark.slow
@pytest.mark.parametrize("which", [0, 1])
def test_tiger_monte_carlo_return_reaches_sarsop_lower_bound(which):
    """The agents' discounted return over 150 Tiger episodes is not below SARSOP's lower bound
    beyond 3 standard errors, nor above its upper bound beyond them (no policy can be)."""
    model = tiger_pomdp()
    planner = planners(model, trials=100, scenarios=300, simulations=3000)[which]
    agent = ExactBeliefAgent(planner)
    rng = np.random.default_rng(4)
    g = np.array([play_episode(agent, model, rng, tolerance=1e-2).discounted_return
                  for _ in range(150)])
    mean, se = g.mean(), g.std(ddof=1) / math.sqrt(len(g))
    tail = 0.95 ** depth_limit(0.95, 1e-2) * 200  # the truncated tail: at most 1 % of 200
    assert mean >= TIGER_LOWER - 3 * se - tail, (mean, se)
    assert mean <= TIGER_UPPER + 3 * se + tail, (mean, se)


# ---- the interface ----------------------------------------------------------------------------

def test_solvers_make_planners_that_act_as_policies():
    model = tiger_pomdp()
    for solver in (DESPOTSolver(DESPOTSettings(trials=10)),
                   POMCPOWSolver(POMCPOWSettings(simulations=50))):
        planner, info = solver.solve_info(model)
        assert info.as_dict()["time_s"] >= 0 and info.as_dict()["solver"] in ("despot", "pomcpow")
        assert planner.action(model.initial_belief) == planner.action(model.initial_belief)
    pomcp = POMCPPlanner(model, POMCPSettings(simulations=50, belief="exact"))
    agent = ExactBeliefAgent(pomcp)
    agent.reset()
    a = agent.act()
    agent.update(a, 0)
    assert agent.belief.sum() == pytest.approx(1.0) and agent.step == 1


def test_seconds_budget_runs_and_caps():
    model = tiger_pomdp()
    r = DESPOTPlanner(model, DESPOTSettings(trials=None, seconds=0.05)).search(
        model.initial_belief, seed=1)
    assert r.trials > 8
    assert DESPOTPlanner(model, DESPOTSettings(trials=20, seconds=10.0)).search(
        model.initial_belief, seed=1).trials == 20
    q = POMCPOWPlanner(model, POMCPOWSettings(simulations=None, seconds=0.05)).search(
        model.initial_belief, seed=1)
    assert q.simulations > 32
    assert POMCPOWPlanner(model, POMCPOWSettings(simulations=100, seconds=10.0)).search(
        model.initial_belief, seed=1).simulations == 100


@pytest.mark.parametrize("kw", [{"trials": 0}, {"trials": 1.5}, {"trials": None},
                                {"seconds": -1.0}, {"scenarios": 0}, {"xi": 1.0},
                                {"regularization": -0.1}, {"regularization": math.nan},
                                {"lower": "pbvi"}, {"upper": "sawtooth"},
                                {"depth_tolerance": 0.0}, {"gap_tolerance": -1.0}])
def test_bad_despot_settings_are_one_error(kw):
    with pytest.raises(UascmaError):
        DESPOTSettings(**kw)


@pytest.mark.parametrize("kw", [{"simulations": 0}, {"simulations": None},
                                {"seconds": math.inf}, {"exploration": -1.0},
                                {"k_observation": 0.0}, {"alpha_observation": 1.5},
                                {"alpha_action": -0.1}, {"leaf": "qmdp"},
                                {"depth_tolerance": 1.0}])
def test_bad_pomcpow_settings_are_one_error(kw):
    with pytest.raises(UascmaError):
        POMCPOWSettings(**kw)


def test_bad_root_belief_is_a_value_error():
    model = tiger_pomdp()
    for planner in planners(model):
        for bad in (np.zeros(2), np.array([0.5, np.nan]), np.ones(3) / 3, np.array([1.5, -0.5])):
            with pytest.raises(ValueError, match="root belief"):
                planner.search(bad, seed=0)


def test_model_arrays_mark_terminal_states_and_keep_the_rewards(paper_config):
    from uascma.model.pomdp import build_cma_pomdp

    model = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    arrays = ModelArrays.of(model)
    assert np.flatnonzero(arrays.terminal).tolist() == list(model.terminal)
    np.testing.assert_array_equal(arrays.rewards, model.rewards)
    assert arrays.t_rows.ptr.shape == (model.n_actions * model.n_states + 1,)


# ---- despot and pomcpow as CMA policies ---------------------------------------------------------

@pytest.mark.parametrize("name", ["despot", "pomcpow"])
def test_tmat_online_policy_is_reproducible_and_batch_independent(paper_config, name):
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy
    from uascma.tmat.simulator import TransitionMatrixSimulator

    pomdp = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    sim = TransitionMatrixSimulator(pomdp)
    settings = PolicySettings(despot_trials=10, pomcpow_simulations=200)

    def run(batch):
        policy = make_policy(name, p_obs=0.8, battery="P", config=paper_config,
                             settings=settings)
        assert policy.name == name
        return sim.simulate(policy, runs=6, steps=25, seed=11, batch_size=batch)

    a, b = run(None), run(2)
    np.testing.assert_array_equal(a.reward, b.reward)
    np.testing.assert_array_equal(a.final_state, b.final_state)


def test_online_policy_takes_sarsop_s_action_where_it_is_clear(paper_config):
    """At the CMA model's b0 (P_o 0.8, battery P: nothing is wrong yet) every planner carries
    on, as SARSOP's policy does."""
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy

    pomdp = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    noop = pomdp.actions.index("NoOp")
    for name in ("despot", "pomcpow"):
        policy = make_policy(name, p_obs=0.8, battery="P", config=paper_config,
                             settings=PolicySettings())
        assert policy.action(pomdp.initial_belief) == noop, name


@pytest.mark.parametrize("name", ["despot", "pomcpow", "pomcp"])
def test_one_belief_is_searched_as_a_batch_of_one(paper_config, name):
    """``action(b)`` seeds its search as ``actions`` seeds a batch's first run: two fresh
    policies, one asked for a single belief and one for a batch of one, search with the same
    seed and find the same action and root value."""
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy

    pomdp = build_cma_pomdp(paper_config, p_obs=0.6, battery="M")
    belief = np.random.default_rng(5).dirichlet(np.ones(pomdp.n_states))
    settings = PolicySettings(despot_trials=20, pomcpow_simulations=300, pomcp_simulations=300)
    found = []

    def recorded():
        policy = make_policy(name, p_obs=0.6, battery="M", config=paper_config,
                             settings=settings)
        search = policy.planner.search

        def record(root, seed):
            result = search(root, seed)
            found.append((seed, result.action, result.value))
            return result

        policy.planner.search = record
        return policy

    recorded().action(belief)
    recorded().actions(None, belief[None, :], None)
    assert len(found) == 2 and found[0] == found[1]


@pytest.mark.parametrize("kw", [{"despot_trials": 0}, {"pomcpow_simulations": -1},

                                {"despot_trials": 2.5}])
def test_bad_online_policy_budget_is_an_error(kw):
    from uascma.policies import PolicySettings

    with pytest.raises(UascmaError):
        PolicySettings(**kw)


@pytest.mark.parametrize("argv,flag", [
    (["--policy", "despot", "--despot-trials", "0"], "--despot-trials"),
    (["--policy", "pomcpow", "--pomcpow-sims", "nan"], "--pomcpow-sims"),
    (["--policy", "pomcp", "--despot-trials", "20"], "--despot-trials"),
    (["--policy", "despot", "--pomcpow-sims", "200"], "--pomcpow-sims")])
def test_cli_bad_or_misplaced_planner_budget_exits_2_with_one_line(cli_error, argv, flag):
    cli_error(["tmat", "run", "--p-obs", "0.8", "--battery", "P", "--runs", "2", "--steps", "2",
               *argv], flag)


def test_cli_tmat_run_with_despot(capsys):
    import json

    from uascma.cli import main

    assert main(["tmat", "run", "--policy", "despot", "--p-obs", "0.8", "--battery", "P",
                 "--runs", "3", "--steps", "20", "--despot-trials", "5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["policy"] == "despot" and doc["runs"] == 3
