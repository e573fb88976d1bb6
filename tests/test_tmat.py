"""The transition-matrix simulator against exact propagation, seeds, batching, policies."""

import numpy as np
import pytest

from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import OBSERVATION_NAMES, build_cma_pomdp
from uascma.model.states import STATE_INDEX, STATE_NAMES
from uascma.policies import make_policy
from uascma.policies.policies import observation_to_state_table
from uascma.tmat import TransitionMatrixSimulator
from uascma.tmat.exact import exact_outcomes

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

RUNS = 20_000


@pytest.mark.parametrize("name", ["true-mdp", "noop"])
@pytest.mark.parametrize("battery", ["G", "P"])
def test_monte_carlo_within_3_sigma_of_exact(name, battery, paper_policy):
    pomdp = build_cma_pomdp(p_obs=0.8, battery=battery)
    policy = make_policy(name, p_obs=0.8, battery=battery)
    records = TransitionMatrixSimulator(pomdp).simulate(policy, runs=RUNS, steps=100, seed=11)
    actions = paper_policy.actions if name == "true-mdp" else np.zeros(112, dtype=int)
    exact = exact_outcomes(build_cma_mdp(), actions, pomdp.initial_belief, 100)
    for field in ("completed_original", "landed_emergency", "terminated", "failed"):
        p = getattr(exact, field)
        sigma = np.sqrt(max(p * (1 - p), 1e-12) / RUNS)
        assert abs(getattr(records, field).mean() - p) <= 3 * sigma + 1e-12, field
    sem = np.sqrt(exact.reward_variance / RUNS)
    assert abs(records.reward.mean() - exact.expected_reward) <= 3 * sem
    assert records.reward.var() == pytest.approx(exact.reward_variance, rel=0.1)


def test_exact_propagation_closed_form():
    """NoOp with P(fail) = 0 except energy: P(complete within K) of a geometric clock."""
    pomdp = build_cma_pomdp(p_obs=1.0, battery="G")
    mdp = build_cma_mdp()
    ex = exact_outcomes(mdp, np.zeros(112, dtype=int), pomdp.initial_belief, 1)
    s0 = STATE_INDEX["N|NF|MM1|G|RM1"]
    assert ex.completed_original == pytest.approx(mdp.transitions[0, s0, STATE_INDEX["C"]])
    assert ex.expected_reward == pytest.approx(
        mdp.rewards[s0, 0] + mdp.transitions[0, s0] @ np.where(
            np.isin(np.arange(112), [108, 109, 110]), mdp.rewards[:, 0], 0.0))


def test_batching_and_run_offsets_do_not_change_runs():
    pomdp = build_cma_pomdp(p_obs=0.7, battery="M")
    sim = TransitionMatrixSimulator(pomdp)
    policy = make_policy("map-mdp", p_obs=0.7, battery="M")
    whole = sim.simulate(policy, runs=600, steps=60, seed=5)
    batched = sim.simulate(policy, runs=600, steps=60, seed=5, batch_size=77)
    tail = sim.simulate(policy, runs=300, steps=60, seed=5, first_run=300)
    for field, col in whole.columns().items():
        assert np.array_equal(col, batched.columns()[field]), field
        assert np.array_equal(col[300:], tail.columns()[field]), field
    other = sim.simulate(policy, runs=600, steps=60, seed=6)
    assert not np.array_equal(whole.final_state, other.final_state)


def test_pure_python_filter_path_gives_the_same_runs():
    pomdp = build_cma_pomdp(p_obs=0.8, battery="P")
    policy = make_policy("map-mdp", p_obs=0.8, battery="P")
    fast = TransitionMatrixSimulator(pomdp).simulate(policy, runs=40, steps=40, seed=2)
    slow = TransitionMatrixSimulator(pomdp, compiled=False).simulate(policy, runs=40, steps=40,
                                                                      seed=2)
    assert np.array_equal(fast.final_state, slow.final_state)
    assert np.allclose(fast.p_minmax, slow.p_minmax, atol=1e-12)


def test_record_definitions_are_consistent():
    pomdp = build_cma_pomdp(p_obs=0.6, battery="P")
    policy = make_policy("obs-mdp", p_obs=0.6, battery="P")
    r = TransitionMatrixSimulator(pomdp).simulate(policy, runs=3000, steps=100, seed=3)
    ended = r.completed_original | r.landed_emergency | r.terminated | r.failed
    # at most one outcome per run; runs without one are still flying at the step limit
    assert not np.any(r.completed_original & r.landed_emergency)
    assert np.all((r.steps == 100) | ended)
    # the two readings of a safe flight: no failure; and the paper's, no failure, no Terminate
    assert np.array_equal(r.no_failure, ~r.failed)
    assert np.array_equal(r.safe, r.no_failure & ~r.terminated)
    assert r.terminated.any() and (r.no_failure & ~r.safe).sum() == r.terminated.sum()
    assert np.all((r.p_minmax > 0) & (r.p_minmax <= 1))
    # the paper's finding: Obs MDP at low observability lands early and completes almost nothing
    assert r.completed_original.mean() < 0.05


def test_obs_mdp_reconstruction_follows_the_paper():
    table = observation_to_state_table("M")
    cases = {"N|MM1|RM1": "N|NF|MM1|M|RM1", "N|MM0|RM0": "N|SF|MM0|M|RM0",
             "ELPract|JF|RM1": "ELPract|JF|MM0|M|RM1"}
    for obs, state in cases.items():
        assert STATE_NAMES[table[OBSERVATION_NAMES.index(obs)]] == state


def test_policies_read_only_what_they_may(paper_policy):
    rng = np.random.default_rng(0)
    states = rng.integers(0, 108, 50)
    b1 = rng.dirichlet(np.ones(112), 50)
    b2 = rng.dirichlet(np.ones(112), 50)
    obs = rng.integers(0, 18, 50)
    true_mdp = make_policy("true-mdp", p_obs=0.9, battery="G")
    assert np.array_equal(true_mdp.actions(states, b1, obs), true_mdp.actions(states, b2, obs))
    assert np.array_equal(true_mdp.actions(states, b1, obs), paper_policy.actions[states])
    obs_mdp = make_policy("obs-mdp", p_obs=0.9, battery="G")
    assert np.array_equal(obs_mdp.actions(states, b1, obs),
                          obs_mdp.actions(rng.integers(0, 108, 50), b2, obs))
    map_mdp = make_policy("map-mdp", p_obs=0.9, battery="G")
    assert np.array_equal(map_mdp.actions(states, b1, obs),
                          paper_policy.actions[np.argmax(b1, axis=1)])
    assert np.all(make_policy("noop", p_obs=0.9, battery="G").actions(states, b1, obs) == 0)


def test_runs_may_start_anywhere_the_initial_distribution_says():
    pomdp = build_cma_pomdp(p_obs=0.9, battery="G")
    start = np.zeros(112)
    start[STATE_INDEX["N|JF|MM0|G|RM0"]] = 0.5
    start[STATE_INDEX["C"]] = 0.5
    sim = TransitionMatrixSimulator(pomdp, initial_distribution=start)
    r = sim.simulate(make_policy("true-mdp", p_obs=0.9, battery="G"), runs=400, steps=50, seed=1)
    began_done = r.steps == 0
    assert 150 < began_done.sum() < 250
    assert np.all(r.final_state[began_done] == STATE_INDEX["C"])


#: Outcomes of 2000 seeded runs (seed 11, 100 steps) by the simulator's array path
#: (``_simulate_arrays``), recorded when the draws became named streams (uascma.streams; each
#: rate within the Wilson interval of the one recorded before, on commit e78fb7a, but true-mdp's
#: terminations, 134 against 110: a two-proportion z of 1.6, a difference of draws): completed,
#: emergency landings, terminated, failed, total steps, sum of rewards, sum of P_MinMax, belief
#: fallbacks. The compiled run loop must give them exactly (same draws, same arithmetic).
REFERENCE_RUNS = [
    ("map-mdp", 0.8, "G", 1019, 17, 2, 3, 141814, 52241.94999999996, 1929.9364646262609, 730),
    ("map-mdp", 0.6, "P", 912, 243, 21, 107, 131911, 34934.080500000025, 1514.22584753654, 878),
    ("obs-mdp", 0.7, "M", 26, 574, 1400, 0, 25307, 7936.684, 1982.1598558290634, 1799),
    ("true-mdp", 0.9, "P", 879, 263, 134, 2, 128267, 36620.72950000003, 1688.6098396217787, 928),
    ("noop", 1.0, "G", 1026, 0, 0, 10, 141964, 52024.08399999996, 1994.7299966296227, 724),
]


@pytest.mark.parametrize("row", REFERENCE_RUNS, ids=lambda r: f"{r[0]}-{r[1]}-{r[2]}")
def test_seeded_runs_equal_the_previous_implementation(row):
    name, p, bh, *expected = row
    r = TransitionMatrixSimulator(build_cma_pomdp(p_obs=p, battery=bh)).simulate(
        make_policy(name, p_obs=p, battery=bh), runs=2000, steps=100, seed=11)
    got = [int(r.completed_original.sum()), int(r.landed_emergency.sum()),
           int(r.terminated.sum()), int(r.failed.sum()), int(r.steps.sum()),
           float(r.reward.sum()), float(r.p_minmax.sum()), r.belief_fallbacks]
    assert got == expected


def _loop_equals_arrays(name: str, p: float, bh: str, parallel: bool) -> None:
    import uascma.tmat.simulator as simulator

    simulator.PARALLEL_RUNS = 1 if parallel else 10**9
    start = build_cma_pomdp(p_obs=p, battery=bh).initial_belief * 0.9
    start[STATE_INDEX["C"]] = 0.1  # some runs begin at an end state
    sim = TransitionMatrixSimulator(build_cma_pomdp(p_obs=p, battery=bh),
                                    initial_distribution=start)
    policy = make_policy(name, p_obs=p, battery=bh)
    runs = np.arange(900) + 1234
    key = simulator.run_keys(8)
    loop = sim._simulate_batch(policy, runs, 70, key)
    arrays = sim._simulate_arrays(policy, runs, 70, key)
    assert simulator._policy_table(policy, 112) is not None
    for field, col in arrays.columns().items():
        assert np.array_equal(loop.columns()[field], col), field
    assert loop.belief_fallbacks == arrays.belief_fallbacks
    assert (loop.steps == 0).sum() > 50


@pytest.mark.parametrize("name, p, bh", [("map-mdp", 0.7, "P"), ("obs-mdp", 0.9, "G"),
                                         ("true-mdp", 0.6, "M"), ("noop", 0.8, "P")])
def test_run_loop_equals_the_array_path(name, p, bh):
    _loop_equals_arrays(name, p, bh, parallel=False)


def test_parallel_run_loop_equals_the_array_path():
    """In a subprocess: numba's OpenMP threads would make a later fork() of the test process
    (the campaign tests' workers) abort."""
    import subprocess
    import sys

    code = ("import sys; sys.path.insert(0, sys.argv[1]); import test_tmat as t\n"
            "for args in [('map-mdp', 0.7, 'P'), ('obs-mdp', 0.9, 'G'), ('noop', 0.8, 'P')]:\n"
            "    t._loop_equals_arrays(*args, parallel=True)\nprint('ok')")
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)],
                         capture_output=True, text=True, check=True).stdout
    assert out.split() == ["ok"]
