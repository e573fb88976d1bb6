"""POMCP (uascma.pomdp.pomcp) and the ``pomcp`` policy, checked against closed forms and SARSOP."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import sparse

from uascma.errors import ConfigError, UascmaError
from uascma.pomdp.pomcp import (
    ParticleBelief,
    POMCPAgent,
    POMCPPlanner,
    POMCPSettings,
    stream_seed,
)
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp
from uascma.pomdp.toy_models import tiger_pomdp

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu


def one_step_pomdp(rewards: np.ndarray, belief: np.ndarray, available=None) -> TabularPOMDP:
    """States 0..n-1 and an absorbing, zero-reward end state n: every action ends the episode
    after one reward, so the optimal action at ``b`` is ``argmax_a sum_s b(s) R(s, a)``."""
    n, n_a = rewards.shape
    t = np.zeros((n + 1, n + 1))
    t[:, n] = 1.0
    o = np.zeros((n + 1, 2))
    o[:, 0] = 1.0
    r = np.vstack([rewards, np.zeros((1, n_a))])
    avail = np.ones((n + 1, n_a), dtype=bool) if available is None else available
    model = TabularPOMDP(
        transitions=tuple(sparse.csr_array(t) for _ in range(n_a)),
        observations=tuple(sparse.csr_array(o) for _ in range(n_a)),
        rewards=r, initial_belief=np.append(belief, 0.0), discount=0.95,
        states=(*(f"s{i}" for i in range(n)), "end"),
        actions=tuple(f"a{i}" for i in range(n_a)), observation_names=("o0", "o1"),
        available=avail, terminal=(n,))
    check_pomdp(model).raise_if_failed()
    return model


# ---- closed forms and structure ----------------------------------------------------------------

@pytest.mark.parametrize("rollout", ["mdp", "random"])
def test_one_step_pomdp_finds_the_known_optimal_action_and_value(rollout):
    rewards = np.array([[1.0, 0.0, 0.4], [0.0, 1.0, 0.4]])
    belief = np.array([0.62, 0.38])
    expected = belief @ rewards          # [0.62, 0.38, 0.40]: a0 is optimal with value 0.62
    model = one_step_pomdp(rewards, belief)
    sims = 20_000
    planner = POMCPPlanner(model, POMCPSettings(simulations=sims, rollout=rollout,
                                                exploration=0.5))
    result = planner.search(np.append(belief, 0.0), seed=1)
    assert result.action == 0
    # Q(a0) is the mean of N(a0) Bernoulli(0.62) rewards: 5 standard errors
    n0 = result.visits[0]
    assert n0 > sims / 2
    assert abs(result.value - expected[0]) < 5 * math.sqrt(0.62 * 0.38 / n0)
    assert result.simulations == sims


def test_masks_are_never_violated_in_the_tree():
    """An unavailable action pays 1000: if a simulation ever took it the values would show."""
    rewards = np.array([[1.0, 1000.0, 0.0], [0.0, 1000.0, 1.0]])
    available = np.array([[True, False, True], [True, False, True], [True, True, True]])
    belief = np.array([0.5, 0.5])
    model = one_step_pomdp(rewards, belief, available)
    for rollout in ("mdp", "random"):
        for b in ([0.5, 0.5], [1.0, 0.0], [0.0, 1.0]):
            r = POMCPPlanner(model, POMCPSettings(simulations=2000, rollout=rollout,
                                                  prior_visits=3)).search(
                np.append(b, 0.0), seed=2)
            assert r.action != 1 and r.visits[1] == 0 and not r.allowed[1]
            assert r.value <= 1.0 + 1e-12


def test_cma_root_mask_is_the_flight_status_action_set(paper_config):
    from uascma.model.pomdp import build_cma_pomdp

    model = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    planner = POMCPPlanner(model, POMCPSettings(simulations=300, rollout="random"))
    for prefix, allowed in (("ELASAP|", {"NoOp", "Terminate"}),
                            ("ELPract|", {"NoOp", "Terminate", "LandASAP"})):
        support = [i for i, s in enumerate(model.states) if s.startswith(prefix)]
        b = np.zeros(model.n_states)
        b[support] = 1.0 / len(support)
        r = planner.search(b, seed=5)
        assert {model.actions[a] for a in np.flatnonzero(r.allowed)} == allowed
        assert model.actions[r.action] in allowed
        assert all(r.visits[a] == 0 for a in range(4) if model.actions[a] not in allowed)


def test_same_seed_same_tree_compiled_or_interpreted():
    model = tiger_pomdp()
    kw = {"simulations": 300, "exploration": 20.0}
    a = POMCPPlanner(model, POMCPSettings(**kw)).search(model.initial_belief, seed=7)
    b = POMCPPlanner(model, POMCPSettings(**kw)).search(model.initial_belief, seed=7)
    c = POMCPPlanner(model, POMCPSettings(compiled=False, **kw)).search(model.initial_belief,
                                                                         seed=7)
    for other in (b, c):
        assert other.action == a.action and other.nodes == a.nodes
        np.testing.assert_array_equal(other.visits, a.visits)
        np.testing.assert_allclose(other.q_values, a.q_values, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(other.first_steps, a.first_steps)
    d = POMCPPlanner(model, POMCPSettings(**kw)).search(model.initial_belief, seed=8)
    assert not np.array_equal(d.first_steps, a.first_steps)


def test_seconds_budget_runs_and_grows_the_tree():
    model = tiger_pomdp()
    r = POMCPPlanner(model, POMCPSettings(simulations=None, seconds=0.05)).search(
        model.initial_belief, seed=1)
    assert r.simulations > 32 and r.nodes > 1
    capped = POMCPPlanner(model, POMCPSettings(simulations=100, seconds=10.0)).search(
        model.initial_belief, seed=1)
    assert capped.simulations == 100


# ---- particle belief and reinvigoration ----------------------------------------------------------

def test_particle_update_from_the_tree_matches_bayes_on_tiger():
    """Tiger, listen, hear left: the tree's particles for (listen, obs-left) follow the exact
    posterior 0.85 / 0.15 (binomial tolerance)."""
    model = tiger_pomdp()
    planner = POMCPPlanner(model, POMCPSettings(simulations=20_000, particles=2000,
                                                exploration=20.0))
    belief = planner.initial_particles(seed=3)
    result = planner.search(belief, seed=4)
    new, info = belief.update(planner, result, 0, 0, seed=5)
    assert info.from_tree == 2000 and not info.reinvigorated
    p_left = float(np.mean(new.particles == 0))
    assert abs(p_left - 0.85) < 5 * math.sqrt(0.85 * 0.15 / 2000)


def test_reinvigoration_by_rejection_when_the_tree_has_no_particles():
    model = tiger_pomdp()
    planner = POMCPPlanner(model, POMCPSettings(simulations=10, particles=1000))
    belief = ParticleBelief(np.zeros(1000, dtype=np.int64))  # sure: tiger left
    new, info = belief.update(planner, None, 0, 1, seed=6)   # listen, hear right (p 0.15)
    assert info.from_tree == 0 and info.rejection == 1000 and info.reinvigorated
    assert np.all(new.particles == 0)  # listening does not move the tiger
    assert len(new.particles) == 1000


def test_reinvigoration_of_a_rare_and_of_an_impossible_observation(paper_config):
    """CMA: particles in nominal flight with a healthy motor. A jam (JF, observed exactly) a
    step later is rare: rejection finds few or none, the exact step from the particles does;
    an ELASAP flight status after NoOp in nominal flight is impossible: the observation is
    ignored. Neither raises; both return a full particle set."""
    from uascma.model.pomdp import OBSERVATION_INDEX, build_cma_pomdp
    from uascma.model.states import STATE_INDEX

    model = build_cma_pomdp(paper_config, p_obs=0.8, battery="P")
    planner = POMCPPlanner(model, POMCPSettings(simulations=10, particles=500,
                                                reinvigoration_draws=1))
    s0 = STATE_INDEX["N|SF|MM0|P|RM1"]
    belief = ParticleBelief(np.full(500, s0, dtype=np.int64))
    noop = model.actions.index("NoOp")
    jam = OBSERVATION_INDEX["N|JF|RM1"]
    flying = np.array(["|" in name for name in model.states])  # C, T, FL, E emit anything
    new, info = belief.update(planner, None, noop, jam, seed=7, keep=flying)
    assert len(new.particles) == 500
    assert all(model.states[s].split("|")[1] == "JF" for s in np.unique(new.particles))
    assert info.reinvigorated
    impossible = OBSERVATION_INDEX["ELASAP|MM1|RM1"]
    new, info = belief.update(planner, None, noop, impossible, seed=8, keep=flying)
    assert info.ignored_observation and len(new.particles) == 500


def test_agent_runs_tiger_episodes_with_both_beliefs():
    model = tiger_pomdp()
    for belief in ("particle", "exact"):
        agent = POMCPAgent(POMCPPlanner(model, POMCPSettings(simulations=500, belief=belief,
                                                             exploration=20.0, seed=2)))
        rng = np.random.default_rng(0)
        state = 0
        for _ in range(10):
            a = agent.act()
            o = int(rng.random() < (0.15 if state == 0 else 0.85)) if a == 0 else \
                int(rng.integers(2))
            if a != 0:
                state = int(rng.integers(2))
            agent.update(a, o)
        b = agent.belief_vector()
        assert b.shape == (2,) and abs(b.sum() - 1) < 1e-12


# ---- budgets: one clear error ------------------------------------------------------------------

@pytest.mark.parametrize("bad", [0, -1, float("nan"), float("inf"), 2.5])
def test_bad_budget_is_an_error(bad):
    with pytest.raises(UascmaError, match="simulations"):
        POMCPSettings(simulations=bad)
    if bad != 2.5:
        with pytest.raises(UascmaError, match="seconds"):
            POMCPSettings(simulations=None, seconds=bad)
    from uascma.policies import PolicySettings

    with pytest.raises(UascmaError):
        PolicySettings(pomcp_simulations=bad)


@pytest.mark.parametrize("flag,value", [("--pomcp-sims", "0"), ("--pomcp-sims", "-5"),
                                        ("--pomcp-sims", "nan"), ("--pomcp-seconds", "0"),
                                        ("--pomcp-seconds", "inf"),
                                        ("--pomcp-exploration", "nan"),
                                        ("--pomcp-prior-visits", "-1")])
def test_cli_bad_budget_exits_2_with_one_line(cli_error, flag, value):
    cli_error(["tmat", "run", "--policy", "pomcp", "--p-obs", "0.8", "--battery", "P",
               "--runs", "2", "--steps", "2", flag, value], flag)


def test_fly_bad_budget_exits_2_with_one_line(cli_error):
    cli_error(["fly", "--policy", "pomcp", "--p-obs", "0.8", "--pomcp-seconds", "-1"],
              "--pomcp-seconds")


@pytest.mark.parametrize("table,key", [({"simulations": 0}, "pomcp.simulations"),
                                       ({"seconds": float("nan")}, "pomcp.seconds"),
                                       ({"seconds": -1.0}, "pomcp.seconds"),
                                       ({"exploration": float("inf")}, "pomcp.exploration"),
                                       ({"budget": 3}, "pomcp.budget")])
def test_campaign_spec_bad_pomcp_table(table, key):
    from uascma.campaign.spec import parse_spec

    spec = {"simulator": "tmat", "policies": ["pomcp"], "p_obs": [0.8], "batteries": ["P"],
            "runs_per_cell": 2, "master_seed": 0, "pomcp": table}
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_spec(spec)


def test_campaign_spec_pomcp_table_round_trips_and_sets_the_budget():
    from uascma.campaign.runner import _policy_settings
    from uascma.campaign.spec import parse_spec

    data = {"simulator": "tmat", "policies": ["pomcp"], "p_obs": [0.8], "batteries": ["P"],
            "runs_per_cell": 2, "master_seed": 0, "tmat": {"steps": 100, "runs_per_task": 100},
            "pomcp": {"seconds": 0.05}}
    spec = parse_spec(data)
    assert parse_spec(spec.to_mapping()) == spec
    settings = _policy_settings(spec, None)
    assert settings.pomcp_seconds == 0.05 and settings.pomcp_simulations is None
    plain = parse_spec({k: v for k, v in data.items() if k != "pomcp"})
    assert "pomcp" not in plain.as_dict()  # old specs keep their digest


# ---- the policy in the simulators --------------------------------------------------------------

def test_tmat_pomcp_is_reproducible_and_batch_independent(paper_config):
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy
    from uascma.tmat.simulator import TransitionMatrixSimulator

    sim = TransitionMatrixSimulator(build_cma_pomdp(paper_config, p_obs=0.8, battery="P"))
    settings = PolicySettings(pomcp_simulations=200)

    def run(batch):
        policy = make_policy("pomcp", p_obs=0.8, battery="P", config=paper_config,
                             settings=settings)
        return sim.simulate(policy, runs=6, steps=25, seed=11, batch_size=batch)

    a, b = run(None), run(2)
    np.testing.assert_array_equal(a.reward, b.reward)
    np.testing.assert_array_equal(a.final_state, b.final_state)


def test_unknown_battery_prior_is_the_root_belief(paper_config):
    """``--battery unknown``: the root draws the battery health from the config's prior."""
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.model.states import STATE_NAMES

    model = build_cma_pomdp(paper_config, p_obs=0.8, battery="unknown")
    planner = POMCPPlanner(model, POMCPSettings(simulations=3000, particles=3000))
    particles = planner.initial_particles(seed=1).particles
    prior = paper_config.initial.battery_health_prior
    for bh, p in prior.items():
        share = np.mean([STATE_NAMES[s].split("|")[3] == bh for s in particles])
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / 3000) + 1e-12
    r = planner.search(planner.initial_particles(seed=1), seed=2)
    assert r.action == model.actions.index("NoOp")


def test_stream_seed_differs_by_word():
    assert stream_seed(1, 2) != stream_seed(2, 1)
    assert stream_seed(0, 5) == stream_seed(0, 5)


def test_pomcp_agent_flies_the_gymnasium_env(paper_config):
    """The generic agent drives ``CMATransitionMatrixEnv`` with its own particle belief, never
    choosing an action the env's mask forbids."""
    from uascma.envs import CMATransitionMatrixEnv

    env = CMATransitionMatrixEnv(p_obs=0.8, battery="P", max_steps=40, config=paper_config)
    flying = np.array(["|" in name for name in env.pomdp.states])
    agent = POMCPAgent(POMCPPlanner(env.pomdp, POMCPSettings(simulations=200, prior_visits=5)),
                       keep=flying)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        agent.reset()
        done = False
        while not done:
            a = agent.act()
            assert info["action_mask"][a], (env.pomdp.actions[a], info)
            obs, _, terminated, truncated, info = env.step(a)
            agent.update(a, obs)
            done = terminated or truncated
        assert agent.belief_vector()[~flying].sum() == 0  # conditioned on still flying


# ---- against SARSOP ----------------------------------------------------------------------------

def paired_rewards(config, p_obs: float, battery: str, runs: int, steps: int, tmp_path,
                   precision: float = 1e-3):
    """Per-run rewards of ``pomcp`` (default budget) and ``pomdp`` (SARSOP) on the same seeds
    of the transition-matrix simulator (common random numbers: the same master seed)."""
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy
    from uascma.tmat.simulator import TransitionMatrixSimulator

    sim = TransitionMatrixSimulator(build_cma_pomdp(config, p_obs=p_obs, battery=battery))
    settings = PolicySettings(cache_dir=tmp_path, sarsop_precision=precision)
    out = {}
    for name in ("pomcp", "pomdp"):
        policy = make_policy(name, p_obs=p_obs, battery=battery, config=config,
                             settings=settings)
        out[name] = sim.simulate(policy, runs=runs, steps=steps, seed=2023).reward
    return out["pomcp"], out["pomdp"]


def no_worse_beyond_noise(pomcp: np.ndarray, pomdp: np.ndarray, z: float = 3.0) -> tuple:
    """One-sided paired test: mean(pomcp - pomdp) >= -z * its standard error."""
    d = pomcp - pomdp
    se = float(np.std(d, ddof=1) / math.sqrt(len(d)))
    return float(d.mean()) >= -z * se - 1e-12, float(d.mean()), se


def test_tmat_mean_reward_no_worse_than_sarsop_at_one_cell(paper_config, tmp_path):
    pomcp, pomdp = paired_rewards(paper_config, 0.8, "P", runs=40, steps=60, tmp_path=tmp_path,
                                  precision=1e-2)
    ok, mean, se = no_worse_beyond_noise(pomcp, pomdp)
    assert ok, f"pomcp - pomdp = {mean:.4f} +- {se:.4f} per run"


#: the paper's cells (P_o x battery health)
GRID = [(p, b) for p in (1.0, 0.9, 0.8, 0.6) for b in ("G", "M", "P")]


@pytest.mark.slow
@pytest.mark.parametrize("p_obs, battery", GRID)
def test_tmat_mean_reward_no_worse_than_sarsop_on_the_paper_grid(paper_config, tmp_path, p_obs,
                                                                 battery):
    """200 runs of 100 steps per cell, paired on the same seeds: the mean per-run difference
    may not fall below -3 of its standard errors (one-sided)."""
    pomcp, pomdp = paired_rewards(paper_config, p_obs, battery, runs=200, steps=100,
                                  tmp_path=tmp_path)
    ok, mean, se = no_worse_beyond_noise(pomcp, pomdp)
    print(f"\ngrid P_o {p_obs} {battery}: pomcp {pomcp.mean():.4f} pomdp {pomdp.mean():.4f} "
          f"diff {mean:.4f} sem {se:.4f}")
    assert ok, f"P_o {p_obs} {battery}: pomcp - pomdp = {mean:.4f} +- {se:.4f} per run"


def tiger_returns(simulations: int, episodes: int, seed: int) -> np.ndarray:
    """Discounted returns of POMCP agent episodes on Tiger (until discount**t < 1e-3)."""
    model = tiger_pomdp()
    agent = POMCPAgent(POMCPPlanner(model, POMCPSettings(simulations=simulations,
                                                         exploration=20.0, seed=seed)))
    rng = np.random.default_rng(seed)
    horizon = math.ceil(math.log(1e-3) / math.log(model.discount))
    out = []
    for _ in range(episodes):
        agent.reset()
        s, g, w = int(rng.integers(2)), 0.0, 1.0
        for _ in range(horizon):
            a = agent.act()
            g += w * model.rewards[s, a]
            w *= model.discount
            if a == 0:
                o = s if rng.random() < 0.85 else 1 - s
            else:
                s, o = int(rng.integers(2)), int(rng.integers(2))
            agent.update(a, o)
        out.append(g)
    return np.array(out)


@pytest.mark.slow
def test_tiger_monte_carlo_return_reaches_sarsop_bounds():
    """SARSOP's bounds at b0 for Tiger: [19.3713, 19.3721] (BENCHMARKS.md, SARSOP section).
    With 3000 simulations per decision POMCP's Monte Carlo return is not below the lower bound
    beyond 3 standard errors, and not above the upper bound beyond them either (it cannot be:
    the upper bound holds for every policy)."""
    lower, upper = 19.3713, 19.3721
    returns = tiger_returns(3000, 120, seed=5)
    mean, se = returns.mean(), returns.std(ddof=1) / math.sqrt(len(returns))
    assert mean >= lower - 3 * se, (mean, se)
    assert mean <= upper + 3 * se, (mean, se)


def test_tiger_root_value_falls_towards_sarsop_with_the_budget():
    """MDP rollouts are optimistic on Tiger (they know where the tiger is), so the root value
    estimate sits above SARSOP's upper bound and falls towards it as the budget grows (mean of
    5 seeds; differences far beyond their standard errors)."""
    model = tiger_pomdp()
    upper = 19.3721
    means = []
    for n in (100, 1000, 10_000):
        planner = POMCPPlanner(model, POMCPSettings(simulations=n, exploration=20.0))
        means.append(np.mean([planner.search(model.initial_belief, seed=k).value
                              for k in range(5)]))
    assert means[0] > means[1] > means[2] > upper


def test_cli_tmat_run_pomcp_with_the_unknown_battery_prior(capsys):
    import json

    from uascma.cli import main

    assert main(["tmat", "run", "--policy", "pomcp", "--p-obs", "0.8", "--battery", "unknown",
                 "--runs", "6", "--steps", "15", "--pomcp-sims", "200", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["battery"] == "unknown" and out["runs"] == 6
    # b0 spreads over the three battery healths: no belief is sure of the state
    assert out["p_minmax"]["mean"] < 0.9


def test_campaign_runs_pomcp_with_its_budget_and_the_same_rows_on_two_workers(tmp_path):
    from uascma.campaign.runner import run_campaign
    from uascma.campaign.spec import parse_spec
    from uascma.campaign.store import ResultStore

    spec = parse_spec({"simulator": "tmat", "policies": ["pomcp"], "p_obs": [0.8],
                       "batteries": ["P"], "runs_per_cell": 6, "master_seed": 4,
                       "tmat": {"steps": 12, "runs_per_task": 2},
                       "pomcp": {"simulations": 100}})

    def rows(folder):
        with ResultStore(folder) as store:
            return sorted((r["run"], r["reward"], r["status"]) for r in store.rows())

    run_campaign(spec, tmp_path / "one", workers=1)
    run_campaign(spec, tmp_path / "two", workers=2)
    one = rows(tmp_path / "one")
    assert len(one) == 6 and {r[2] for r in one} == {"ok"}
    assert rows(tmp_path / "two") == one
