"""The high-fidelity Gymnasium environment: env checker, determinism, mask, rewards, and that it
flies exactly the flight the CMA executive flies for a policy."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uascma.envs  # noqa: F401
from uascma.model.states import ACTION_INDEX, ACTIONS, STATE_INDEX, STATE_NAMES

NOOP, TERMINATE = ACTION_INDEX["NoOp"], ACTION_INDEX["Terminate"]
LANDASAP, LANDPRACT = ACTION_INDEX["LandASAP"], ACTION_INDEX["LandPract"]


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    """The LandPract database folder the CMA tests share (built once per session, ~16 s)."""
    return tmp_path_factory.getbasetemp() / "cma_cache"


@pytest.fixture
def make(cma_cache):
    def build(**kwargs):
        kwargs.setdefault("cache_dir", cma_cache)
        return gym.make("uascma/CMA-HighFidelity-v0", **kwargs)

    return build


@pytest.mark.parametrize("kwargs", [{}, {"dict_observation": True},
                                    {"observe_state": True, "battery": "P", "p_obs": 0.6}])
def test_check_env(make, kwargs):
    env = make(**kwargs)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _plain(obs):
    if isinstance(obs, dict):
        return {k: np.asarray(v).tolist() for k, v in obs.items()}
    return obs


def rollout(env, seed, steps=40):
    """Random available actions, NoOp nine times in ten (so that flights last a while)."""
    obs, info = env.reset(seed=seed)
    history = [_plain(obs), info["flight_seed"]]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        allowed = np.flatnonzero(info["action_mask"])
        action = NOOP if rng.random() < 0.9 else int(rng.choice(allowed))
        obs, reward, terminated, truncated, info = env.step(action)
        history.append((_plain(obs), reward, terminated, truncated, info["executed_action"]))
        if terminated or truncated:
            obs, info = env.reset()
            history.append((_plain(obs), info["flight_seed"]))
    return history


def test_same_seed_same_rollout(make):
    env = make(p_obs=0.7, battery="M", dict_observation=True, max_steps=25)
    first = rollout(env, 3)
    assert first == rollout(env, 3)
    assert first != rollout(env, 4)


def test_dict_observation_has_the_telemetry(make):
    env = make(dict_observation=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["t_s"] == 1.0 and obs["step"] == 0 and obs["flight_status"] == 0
    for _ in range(30):
        obs, *_, info = env.step(NOOP)
    sim = env.unwrapped.flight.sim
    np.testing.assert_allclose(obs["position_m"], sim.position_m, rtol=1e-6)
    assert obs["position_m"][2] > 20.0  # climbed out
    assert 0.0 < obs["soc"][0] < 1.0 and obs["t_eod_s"][0] > obs["t_flight_remaining_s"][0]
    assert obs["reachability_margin"][0] == pytest.approx(
        1.0 - obs["t_flight_remaining_s"][0] / obs["t_eod_s"][0], rel=1e-5)
    assert info["t_s"] == 31.0 and obs["step"] == 30


def test_landasap_changes_the_action_set_and_lands(make):
    env = make(observe_state=True, battery="G", random_faults=False).unwrapped
    env.reset(seed=0, options={"flight_seed": 0})
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(NOOP)
    assert STATE_NAMES[obs].startswith("N|") and list(info["action_mask"]) == [1, 1, 1, 1]
    obs, _, terminated, truncated, info = env.step(LANDASAP)
    assert info["executed_action"] == "LandASAP", info["note"]
    assert STATE_NAMES[obs].startswith("ELASAP|")
    assert list(info["action_mask"]) == [1, 1, 0, 0]
    with pytest.raises(ValueError, match="LandPract is not available"):
        env.step(LANDPRACT)
    with pytest.raises(ValueError, match="not one of"):
        env.step(7)
    while not terminated:
        obs, _, terminated, truncated, info = env.step(NOOP)
    assert not truncated and info["outcome"] == "C" and info["exit_status"] == "landed"
    assert obs == STATE_INDEX["C"] and env.record.extra["safe"] is True
    with pytest.raises(RuntimeError, match="reset"):
        env.step(NOOP)


def test_terminate_ends_the_flight_with_the_model_reward(make):
    env = make(observe_state=True, battery="M", random_faults=False).unwrapped
    obs, _ = env.reset(seed=1)
    assert obs == STATE_INDEX["N|NF|MM1|M|RM1"]
    obs, reward, terminated, truncated, info = env.step(TERMINATE)
    assert terminated and not truncated and obs == STATE_INDEX["T"] and info["outcome"] == "T"
    assert info["exit_status"] == "terminated"
    r = env.pomdp.rewards
    assert reward == pytest.approx(r[STATE_INDEX["N|NF|MM1|M|RM1"], TERMINATE]
                                   + r[STATE_INDEX["T"], NOOP])


def test_truncation_at_the_step_limit(make):
    env = make(max_steps=3).unwrapped
    env.reset(seed=5)
    flags = [env.step(NOOP)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(NOOP)


def test_rewards_and_observations_are_the_flights(make):
    """Each step's reward is R(s, a) of the abstract state the fault layer logged that second,
    and the observation is the one it drew."""
    env = make(p_obs=0.6, battery="P").unwrapped
    obs, _ = env.reset(seed=2)
    rewards, observations = [], [obs]
    for _ in range(20):
        obs, reward, *_ = env.step(NOOP)
        rewards.append(reward)
        observations.append(obs)
    rows = env.flight.abstraction.log.rows
    states = [STATE_INDEX[r[1]] for r in rows[:20]]
    np.testing.assert_allclose(rewards, env.pomdp.rewards[states, NOOP])
    names = [env.observation_names[o] for o in observations]
    assert names == [r[2] for r in rows[:21]]


def test_the_env_flies_the_executives_flight(make, cma_cache):
    """The MDP policy chosen from outside, on the env's true state, is the flight
    ``fly_with_cma`` flies with that policy: same decisions, same end, same time."""
    from uascma.cma.executive import fly_with_cma
    from uascma.policies import make_policy

    env = make(p_obs=1.0, battery="G", observe_state=True).unwrapped
    policy = make_policy("true-mdp", p_obs=1.0, battery="G")
    obs, info = env.reset(seed=0, options={"flight_seed": 5})  # a spall at 63 s on rotor 5
    actions = []
    terminated = truncated = False
    while not (terminated or truncated):
        a = int(policy.actions(np.array([obs]), None, None)[0])
        obs, _, terminated, truncated, info = env.step(a)
        actions.append(info["executed_action"])
    assert terminated and "LandPract" in actions
    rec, _, ex, _ = fly_with_cma(policy, env.pomdp, cache_dir=cma_cache, battery="G", seed=5,
                                 random_faults=True, p_obs=1.0)
    assert actions == [d.executed for d in ex.decisions]
    assert [d.state for d in env.flight.executive.decisions] == [d.state for d in ex.decisions]
    assert env.record.exit_status == rec.exit_status
    assert env.record.flight_time_s == rec.flight_time_s
    np.testing.assert_array_equal(env.record.log[:, 1:4], rec.log[:, 1:4])


def test_bad_arguments_are_refused(make):
    with pytest.raises(ValueError, match="p_obs"):
        make(p_obs=0.4)
    with pytest.raises(ValueError, match="max_steps"):
        make(max_steps=0)
    with pytest.raises(Exception, match="battery health"):
        make(battery="X")
    env = make().unwrapped
    with pytest.raises(ValueError, match="flight_seed"):
        env.reset(seed=0, options={"seed": 1})
    assert set(ACTIONS) == {"NoOp", "Terminate", "LandASAP", "LandPract"}
