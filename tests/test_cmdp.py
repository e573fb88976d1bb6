"""The safety-constrained policy: the LP, its bound on the model and in simulation, the CLI."""

import json

import numpy as np
import pytest

from uascma.analysis.verify import failure_bounds, verify_policy
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import PolicySettings, make_policy
from uascma.policies.constrained import ConstrainedMDPPolicy, solve_constrained
from uascma.pomdp.cmdp import CMDPInfeasibleError, OccupationMeasureLP
from uascma.tmat import TransitionMatrixSimulator


def toy():
    """One decision state: 'go' reaches the goal w.p. 0.9 and fails w.p. 0.1; 'stop' ends safely.

    Max P(goal) s.t. P(fail) <= d: go with probability d / 0.1 (a randomised optimum).
    States: 0 decide, 1 goal, 2 fail, 3 stopped.
    """
    t = np.zeros((2, 4, 4))
    t[0, 0, 1], t[0, 0, 2] = 0.9, 0.1
    t[1, 0, 3] = 1.0
    for s in (1, 2, 3):
        t[:, s, s] = 1.0
    reward = np.zeros((4, 2))
    reward[0, 0] = 0.9
    cost = np.zeros((1, 4, 2))
    cost[0, 0, 0] = 0.1
    transient = np.array([True, False, False, False])
    return t, np.ones((4, 2), dtype=bool), np.array([1.0, 0, 0, 0]), transient, reward, cost


@pytest.mark.parametrize("d", [0.0, 0.02, 0.05, 0.1, 0.5])
def test_toy_cmdp_has_the_closed_form_randomised_optimum(d):
    t, avail, init, transient, reward, cost = toy()
    sol = OccupationMeasureLP().solve(t, avail, init, transient, reward, cost, np.array([d]))
    go = min(d / 0.1, 1.0)
    assert sol.policy[0, 0] == pytest.approx(go, abs=1e-9)
    assert sol.objective == pytest.approx(0.9 * go, abs=1e-9)
    assert sol.costs[0] == pytest.approx(0.1 * go, abs=1e-9)
    assert sol.randomised_states == (() if go in (0.0, 1.0) else (0,))


def test_toy_infeasible_bound_reports_the_minimum():
    t, avail, init, transient, reward, cost = toy()
    avail[0, 1] = False  # no way to stop: the least failure probability is 0.1
    with pytest.raises(CMDPInfeasibleError) as exc:
        OccupationMeasureLP().solve(t, avail, init, transient, reward, cost, np.array([0.05]))
    assert exc.value.minimum[0] == pytest.approx(0.1)
    assert "0.1" in str(exc.value)


@pytest.mark.parametrize("battery", ["G", "P"])
@pytest.mark.parametrize("delta", [1e-5, 2e-4, 1e-3])
def test_constrained_policy_meets_its_bound_exactly_on_the_model(battery, delta, paper_config):
    probs, _, info = solve_constrained(paper_config, battery=battery, max_failure=delta)
    verified = verify_policy("constrained-mdp", battery=battery, config=paper_config,
                             policy=ConstrainedMDPPolicy(probs, info))
    # verified on the induced chain, independently of the LP's own numbers
    assert verified.p_failure <= delta + 1e-12
    # small bounds are active: the policy spends its whole failure budget
    assert verified.p_failure == pytest.approx(delta, rel=1e-7)
    assert verified.p_complete == pytest.approx(info.p_complete, abs=1e-9)
    # and it beats every deterministic paper policy that fails no more often
    for name in ("true-mdp", "noop"):
        v = verify_policy(name, battery=battery, config=paper_config)
        if v.p_failure <= delta:
            assert verified.p_complete >= v.p_complete - 1e-9


@pytest.mark.parametrize("battery", ["G", "P"])
def test_large_bound_gives_the_unconstrained_max_completion_policy(battery, paper_config):
    from uascma.model.mdp import build_cma_mdp
    from uascma.pomdp.markov import optimal_reach_probability

    _, solution, info = solve_constrained(paper_config, battery=battery, max_failure=1.0)
    # completing the original plan means flying it under NoOp: the max-completion policy is NoOp
    noop = verify_policy("noop", battery=battery, config=paper_config)
    assert info.p_complete == pytest.approx(noop.p_complete, abs=1e-9)
    assert info.p_failure == pytest.approx(noop.p_failure, abs=1e-9)
    assert not solution.randomised_states
    # the same optimum as value iteration for max P(F complete-original), on the model
    mdp = build_cma_mdp(paper_config)
    mask = mdp.available.copy()
    nominal = np.array([s.startswith("N|") for s in mdp.states])
    mask[nominal, 2:] = False  # leaving the nominal plan forfeits the original completion
    target = np.zeros(mdp.n_states, dtype=bool)
    target[mdp.state_index("C")] = True
    t = mdp.transitions.copy()
    b = optimal_reach_probability(t, mask, target)
    s0 = mdp.state_index(f"N|NF|MM1|{battery}|RM1")
    assert info.p_complete == pytest.approx(b.maximum[s0], abs=1e-8)


def test_completion_grows_with_the_bound(paper_config):
    last = -1.0
    for delta in (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 0.2):
        _, _, info = solve_constrained(paper_config, battery="P", max_failure=delta)
        assert info.p_complete >= last - 1e-12
        last = info.p_complete
    assert solve_constrained(paper_config, battery="P", max_failure=0.0)[2].p_complete == 0.0


def test_constrained_policy_in_tmat_simulation_within_monte_carlo_bounds(paper_config):
    delta, runs = 2e-3, 20_000
    settings = PolicySettings(max_failure=delta)
    policy = make_policy("constrained-mdp", p_obs=1.0, battery="P", config=paper_config,
                         settings=settings)
    assert not policy.deterministic
    pomdp = build_cma_pomdp(paper_config, p_obs=1.0, battery="P")
    steps = 100
    v = verify_policy("constrained-mdp", battery="P", steps=steps, config=paper_config,
                      policy=policy)
    r = TransitionMatrixSimulator(pomdp).simulate(policy, runs=runs, steps=steps, seed=7)
    for key, flag in (("p_failure", "failed"), ("p_terminate", "terminated"),
                      ("p_complete", "completed_original")):
        q = getattr(v, key)
        assert abs(getattr(r, flag).mean() - q) <= 3 * np.sqrt(q * (1 - q) / runs) + 1e-12, key
    # the failure bound of the whole flight, in simulation: the 100-step rate cannot exceed it
    rate = r.failed.mean()
    assert rate <= delta + 3 * np.sqrt(delta * (1 - delta) / runs)


def test_randomised_choices_are_reproducible_and_batch_independent(paper_config):
    policy = make_policy("constrained-mdp", p_obs=1.0, battery="P", config=paper_config,
                         settings=PolicySettings(max_failure=2e-3))
    sim = TransitionMatrixSimulator(build_cma_pomdp(paper_config, p_obs=1.0, battery="P"))
    a = sim.simulate(policy, runs=500, steps=80, seed=3)
    b = sim.simulate(policy, runs=500, steps=80, seed=3, batch_size=37)
    c = sim.simulate(policy, runs=250, steps=80, seed=3, first_run=250)
    assert np.array_equal(a.final_state, b.final_state)
    assert np.array_equal(a.final_state[250:], c.final_state)
    assert np.array_equal(a.reward, b.reward)


def test_cli_solve_cmdp(capsys, cli_error, tmp_path):
    from uascma.cli import main

    out = tmp_path / "cmdp.json"
    assert main(["solve", "cmdp", "--max-failure", "0.001", "--battery", "P", "--json",
                 "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["verified"]["p_failure"] <= 0.001 + 1e-12
    assert json.loads(out.read_text())["p_complete"] == pytest.approx(doc["p_complete"])
    assert set(doc["policy"]["N|NF|MM1|P|RM1"]) == {"NoOp"}
    cli_error(["solve", "cmdp", "--max-failure", "1.5"], "--max-failure")
    cli_error(["solve", "cmdp"], "--max-failure")


def test_cli_tradeoff_figure(tmp_path, capsys):
    from uascma.cli import main

    fig = tmp_path / "tradeoff.png"
    assert main(["solve", "cmdp", "--battery", "G", "--tradeoff-figure", str(fig)]) == 0
    assert fig.stat().st_size > 10_000


def test_failure_bounds_are_the_lp_extremes(paper_config):
    b = failure_bounds(battery="M", config=paper_config)
    from uascma.errors import UascmaError

    with pytest.raises(UascmaError, match="in \\[0, 1\\]"):
        solve_constrained(paper_config, battery="M", max_failure=-0.1)
    _, _, info = solve_constrained(paper_config, battery="M", max_failure=b.p_failure_min)
    assert info.p_failure <= b.p_failure_min + 1e-12
