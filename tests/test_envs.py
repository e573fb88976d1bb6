"""The transition-matrix Gymnasium environment: env checker, determinism, mask, dynamics."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uascma.envs  # noqa: F401
from uascma.model.states import ACTIONS, STATE_INDEX


@pytest.mark.parametrize("kwargs", [{}, {"observe_state": True}, {"dict_observation": True},
                                    {"battery": "unknown", "p_obs": 0.6}])
def test_check_env(kwargs):
    env = gym.make("uascma/CMA-TransitionMatrix-v0", **kwargs)
    check_env(env.unwrapped, skip_render_check=True)


def rollout(env, seed, steps=150):
    obs, info = env.reset(seed=seed)
    history = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        mask = info["action_mask"]
        action = int(rng.choice(np.flatnonzero(mask)))
        obs, reward, terminated, truncated, info = env.step(action)
        history.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            obs, info = env.reset()
            history.append(obs)
    return history


def test_same_seed_same_rollout():
    env = gym.make("uascma/CMA-TransitionMatrix-v0", p_obs=0.7, battery="P")
    assert rollout(env, 3) == rollout(env, 3)
    assert rollout(env, 3) != rollout(env, 4)


def test_mask_and_refused_actions():
    env = gym.make("uascma/CMA-TransitionMatrix-v0", observe_state=True).unwrapped
    env.reset(seed=0)
    assert list(env.action_mask()) == [1, 1, 1, 1]
    _, _, terminated, _, info = env.step(ACTIONS.index("LandASAP"))
    if not terminated:
        assert list(info["action_mask"]) == [1, 1, 0, 0]
        with pytest.raises(ValueError, match="LandPract is not available"):
            env.step(ACTIONS.index("LandPract"))
    with pytest.raises(ValueError, match="not one of"):
        env.step(7)


def test_terminate_ends_the_episode_with_the_model_reward():
    env = gym.make("uascma/CMA-TransitionMatrix-v0", observe_state=True, battery="M").unwrapped
    obs, _ = env.reset(seed=1)
    assert obs == STATE_INDEX["N|NF|MM1|M|RM1"]
    obs, reward, terminated, truncated, info = env.step(ACTIONS.index("Terminate"))
    assert terminated and not truncated and obs == STATE_INDEX["T"] and info["outcome"] == "T"
    # R(s, Terminate) = w_S . f_S(N|NF|MM1|M|RM1) + 0, then R(T) = 0
    assert reward == pytest.approx(0.082 + 0.0 + 0.163)


def test_truncation_at_the_step_limit():
    env = gym.make("uascma/CMA-TransitionMatrix-v0", max_steps=3, battery="G",
                   p_obs=1.0).unwrapped
    env.reset(seed=5)
    flags = [env.step(0)[2:4] for _ in range(3)]
    assert flags[-1] in ((False, True), (True, False))


def test_empirical_transitions_are_the_model():
    """The env's state process under NoOp has the model's transition probabilities."""
    env = gym.make("uascma/CMA-TransitionMatrix-v0", observe_state=True, battery="P").unwrapped
    start = STATE_INDEX["N|NF|MM1|P|RM1"]
    counts = np.zeros(112)
    env.reset(seed=0)
    for _ in range(20000):
        env._state = start
        obs, *_ = env.step(0)
        counts[obs] += 1
    p = env.pomdp.dense_transitions()[0, start]
    expected = 20000 * p
    keep = expected > 5
    chi2 = (((counts - expected) ** 2)[keep] / expected[keep]).sum()
    assert chi2 < 30  # a handful of cells: chi-square far below this without a model mismatch
