"""Exact verification: closed-form toy chains, the exact tmat propagation, Monte Carlo."""

import numpy as np
import pytest
from scipy import sparse

from uascma.analysis.verify import (
    NotVerifiableError,
    failure_bounds,
    verify_policy,
)
from uascma.errors import UascmaError
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import build_cma_pomdp, initial_belief
from uascma.policies import make_policy
from uascma.pomdp import markov
from uascma.tmat import TransitionMatrixSimulator
from uascma.tmat.exact import exact_outcomes

# --- the generic kernels on a chain with a closed form ------------------------------------------


def gamblers_ruin(n: int, p: float):
    """States 0..n, absorbing at 0 and n, up with p, down with 1 - p."""
    P = np.zeros((n + 1, n + 1))
    P[0, 0] = P[n, n] = 1.0
    for i in range(1, n):
        P[i, i + 1], P[i, i - 1] = p, 1 - p
    return P


@pytest.mark.parametrize("p", [0.3, 0.5, 0.6])
def test_reach_probability_matches_gamblers_ruin(p):
    n = 10
    P = gamblers_ruin(n, p)
    target = np.zeros(n + 1, dtype=bool)
    target[n] = True
    x = markov.reach_probability(P, target)
    i = np.arange(n + 1)
    if p == 0.5:
        expected = i / n
    else:
        r = (1 - p) / p
        expected = (1 - r**i) / (1 - r**n)
    assert np.allclose(x, expected, atol=1e-12)


def test_expected_visits_and_reward_match_the_fundamental_matrix():
    # two transient states, one absorbing: N = (I - Q)^-1 in closed form
    P = np.array([[0.2, 0.5, 0.3], [0.4, 0.1, 0.5], [0.0, 0.0, 1.0]])
    q = P[:2, :2]
    fundamental = np.linalg.inv(np.eye(2) - q)
    start = np.array([1.0, 0.0, 0.0])
    v = markov.expected_visits(P, start)
    assert np.allclose(v[:2], fundamental[0], atol=1e-14) and v[2] == 0.0
    r = np.array([2.0, -1.0, 5.0])  # the absorbing state's reward is never collected
    assert markov.total_reward(P, r, start) == pytest.approx(fundamental[0] @ r[:2], abs=1e-13)


def test_bounded_reachability_of_a_geometric_clock():
    # leave state 0 for the target with probability q per step: P(F<=K) = 1 - (1 - q)^K
    q = 0.07
    P = np.array([[1 - q, q], [0.0, 1.0]])
    target = np.array([False, True])
    for k in (0, 1, 5, 40):
        assert markov.bounded_reach_probability(P, target, np.array([1.0, 0.0]), k) == \
            pytest.approx(1 - (1 - q) ** k, abs=1e-14)
    assert markov.bounded_total_reward(P, np.array([1.0, 0.0]), np.array([1.0, 0.0]), 3) == \
        pytest.approx(1 + (1 - q) + (1 - q) ** 2)


def test_uncertain_absorption_is_refused():
    P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 0 <-> 1 forever
    with pytest.raises(markov.ChainError, match="absorption is not certain"):
        markov.expected_visits(P, np.array([1.0, 0.0, 0.0]))
    with pytest.raises(markov.ChainError, match="sums to"):
        markov.as_csr(np.array([[0.5, 0.4], [0.0, 1.0]]))


def test_optimal_reachability_of_a_two_action_toy():
    # state 0: action 0 -> goal w.p. 0.5 else bad; action 1 -> goal w.p. 0.2 else stay
    t = np.zeros((2, 3, 3))
    t[0, 0, 1], t[0, 0, 2] = 0.5, 0.5
    t[1, 0, 1], t[1, 0, 0] = 0.2, 0.8
    t[:, 1, 1] = t[:, 2, 2] = 1.0
    goal = np.array([False, True, False])
    b = markov.optimal_reach_probability(t, np.ones((3, 2), dtype=bool), goal)
    assert b.maximum[0] == pytest.approx(1.0, abs=1e-9) and b.minimum[0] == pytest.approx(0.5)


# --- the CMA chains ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["true-mdp", "noop"])
@pytest.mark.parametrize("battery", ["G", "P"])
def test_finite_horizon_matches_the_exact_tmat_propagation(name, battery, paper_config,
                                                           paper_mdp, paper_policy):
    v = verify_policy(name, battery=battery, steps=100, config=paper_config)
    actions = paper_policy.actions if name == "true-mdp" else np.zeros(112, dtype=int)
    ex = exact_outcomes(paper_mdp, actions, initial_belief(paper_config, battery), 100)
    assert v.p_complete == pytest.approx(ex.completed_original, abs=1e-12)
    assert v.p_safe_landing == pytest.approx(ex.landed_emergency, abs=1e-12)
    assert v.p_terminate == pytest.approx(ex.terminated, abs=1e-12)
    assert v.p_failure == pytest.approx(ex.failed, abs=1e-12)
    assert v.expected_reward == pytest.approx(ex.expected_reward, abs=1e-10)


def test_whole_flight_probabilities_sum_to_one_and_bound_the_finite_horizon(paper_config):
    for name in ("true-mdp", "noop", "constrained-mdp"):
        whole = verify_policy(name, battery="M", config=paper_config)
        part = verify_policy(name, battery="M", steps=100, config=paper_config)
        total = whole.p_failure + whole.p_terminate + whole.p_complete + whole.p_safe_landing
        assert total == pytest.approx(1.0, abs=1e-10)
        assert part.p_flying + part.p_failure + part.p_terminate + part.p_complete + \
            part.p_safe_landing == pytest.approx(1.0, abs=1e-10)
        for key in ("p_failure", "p_terminate", "p_complete", "p_safe_landing"):
            assert getattr(part, key) <= getattr(whole, key) + 1e-12


def test_noop_whole_flight_has_a_closed_form_in_the_nominal_healthy_chain():
    """NoOp on a model where nothing degrades: complete w.p. c per step, fail w.p. f."""
    from uascma.configio import read_toml
    from uascma.model.config import default_config_path, parse_model_config

    data = read_toml(default_config_path())
    data["factors"]["motor_health"]["rows"]["NF"] = {"NF": 1.0, "SF": 0.0, "JF": 0.0}
    data["factors"]["reachability_margin"]["rows"]["NoOp|*|G|RM1"] = {"RM0": 0.0, "RM1": 1.0}
    config = parse_model_config(data)
    f = config.factors["control_failure"].lookup(FS="N", MH="NF")
    c = config.factors["completion"].lookup(FS_next="N")
    v = verify_policy("noop", battery="G", config=config)
    p_step_complete = (1 - f) * c
    assert v.p_failure == pytest.approx(f / (f + p_step_complete), rel=1e-10)
    assert v.p_complete == pytest.approx(p_step_complete / (f + p_step_complete), rel=1e-10)
    mdp = build_cma_mdp(config)
    s0 = mdp.state_index("N|NF|MM1|G|RM1")
    steps = 1 / (f + p_step_complete)
    expected = steps * mdp.rewards[s0, 0] + v.p_failure * mdp.rewards[mdp.state_index("FL"), 0] \
        + v.p_complete * mdp.rewards[mdp.state_index("C"), 0]
    assert v.expected_reward == pytest.approx(expected, rel=1e-10)


RUNS = 20_000


@pytest.mark.parametrize("name,battery,p_obs", [
    ("true-mdp", "P", None), ("noop", "M", None), ("obs-mdp", "G", 0.8),
    ("obs-mdp", "P", 0.6), ("constrained-mdp", "P", None)])
def test_verified_probabilities_agree_with_tmat_monte_carlo(name, battery, p_obs, paper_config):
    steps = 100
    v = verify_policy(name, battery=battery, p_obs=p_obs, steps=steps, config=paper_config)
    p = 0.8 if p_obs is None else p_obs
    policy = make_policy(name, p_obs=p, battery=battery, config=paper_config)
    r = TransitionMatrixSimulator(build_cma_pomdp(paper_config, p_obs=p, battery=battery)
                                  ).simulate(policy, runs=RUNS, steps=steps, seed=2024)
    for key, flag in (("p_failure", "failed"), ("p_terminate", "terminated"),
                      ("p_complete", "completed_original"), ("p_safe_landing", "landed_emergency")):
        q = getattr(v, key)
        sigma = np.sqrt(max(q * (1 - q), 1e-12) / RUNS)
        assert abs(getattr(r, flag).mean() - q) <= 3 * sigma + 1e-12, key
    sem = r.reward.std(ddof=1) / np.sqrt(RUNS)
    assert abs(r.reward.mean() - v.expected_reward) <= 3 * sem


def test_obs_mdp_at_full_observability_equals_true_mdp_here(paper_config):
    a = verify_policy("obs-mdp", battery="P", p_obs=1.0, config=paper_config)
    b = verify_policy("true-mdp", battery="P", config=paper_config)
    for key in a.as_json():
        assert getattr(a, key) == pytest.approx(getattr(b, key), abs=1e-10)


def test_belief_policies_and_bad_arguments_are_refused_clearly(paper_config):
    for name in ("map-mdp", "pomdp", "qmdp"):
        with pytest.raises(NotVerifiableError, match="Bayes belief"):
            verify_policy(name, config=paper_config)
    with pytest.raises(UascmaError, match="P_o"):
        verify_policy("obs-mdp", config=paper_config)
    with pytest.raises(UascmaError, match="unknown policy"):
        verify_policy("optimal", config=paper_config)


def test_failure_bounds_bracket_every_policy(paper_config):
    for battery in ("G", "P"):
        b = failure_bounds(battery=battery, config=paper_config)
        assert b.p_failure_min == 0.0  # Terminate at once never fails
        for name in ("true-mdp", "noop", "constrained-mdp"):
            v = verify_policy(name, battery=battery, config=paper_config)
            assert v.p_failure <= b.p_failure_max + 1e-9
        assert b.p_failure_max > 0.01


def test_chain_is_sparse_and_small(paper_config):
    from uascma.analysis.verify import controller_for, induced_chain

    mdp = build_cma_mdp(paper_config)
    pomdp = build_cma_pomdp(paper_config, p_obs=0.7, battery="G")
    policy = make_policy("obs-mdp", p_obs=0.7, battery="G", config=paper_config)
    controller, _ = controller_for(policy)
    chain = induced_chain(mdp, controller, pomdp.initial_belief, pomdp.dense_observations())
    assert sparse.issparse(chain.transitions) and chain.n_states <= 108 * 19 + 5
    assert np.allclose(np.asarray(chain.transitions.sum(axis=1)).ravel(), 1.0)


def test_cli_verify_json_keys_and_errors(capsys, cli_error):
    import json

    from uascma.cli import main

    assert main(["verify", "--policy", "true-mdp", "--battery", "P", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"p_failure", "p_terminate", "p_complete", "p_safe_landing",
                        "expected_reward"}
    assert main(["verify", "--policy", "noop", "--steps", "100"]) == 0
    out = capsys.readouterr().out
    assert "whole flight" in out and "within 100 steps" in out
    cli_error(["verify", "--policy", "map-mdp"], "Bayes belief")
    cli_error(["verify", "--policy", "obs-mdp", "--p-obs", "1.5"], "--p-obs")
