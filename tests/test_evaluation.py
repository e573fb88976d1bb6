"""The policy simulators of uascma.pomdp.evaluation: the sparse compiled one against the exact
expected return of short horizons (every observation history enumerated), against the dense
simulator, and against its own interpreted loop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from uascma.pomdp.evaluation import simulate_policy, simulate_sparse
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp


def exact_return(pomdp: TabularPOMDP, policy: AlphaVectorPolicy, horizon: int) -> float:
    """The expected discounted return of ``horizon`` steps from ``b0``, by enumerating every
    observation history: ``f_h(s) = P(s_t = s, o_1..o_t)`` is carried forward, the action at
    ``h`` is the policy's at the normalised ``f_h``."""
    t = pomdp.dense_transitions()
    o = pomdp.dense_observations()
    r = np.asarray(pomdp.rewards)
    frontier = [np.asarray(pomdp.initial_belief, dtype=float)]
    total = 0.0
    weight = 1.0
    for _ in range(horizon):
        nxt = []
        for f in frontier:
            mass = f.sum()
            if mass <= 0.0:
                continue
            a = int(policy.action(f / mass))
            total += weight * float(f @ r[:, a])
            predicted = f @ t[a]
            for obs in range(pomdp.n_observations):
                nxt.append(predicted * o[a, :, obs])
        frontier = nxt
        weight *= pomdp.discount
    return total


@pytest.fixture(scope="module")
def tiger_policy():
    tiger = tiger_pomdp()
    policy = SARSOPSolver(precision=1e-2, compiled=False).solve(tiger)
    return tiger, policy


def test_sparse_simulator_matches_the_exact_return_of_a_short_horizon(tiger_policy):
    tiger, policy = tiger_policy
    exact = exact_return(tiger, policy, horizon=6)
    estimate = simulate_sparse(tiger, policy, 20000, horizon=6, seed=11)
    assert abs(estimate.mean - exact) <= 4 * estimate.standard_error
    assert estimate.n_episodes == 20000 and estimate.horizon == 6


@pytest.mark.parametrize("seed", range(3))
def test_sparse_simulator_matches_exact_returns_on_random_models(seed):
    rng = np.random.default_rng(40 + seed)
    pomdp = random_pomdp(rng, n_states=4, n_actions=3, n_observations=3, discount=0.9)
    policy = SARSOPSolver(precision=1e-2, compiled=False).solve(pomdp)
    exact = exact_return(pomdp, policy, horizon=5)
    estimate = simulate_sparse(pomdp, policy, 20000, horizon=5, seed=seed)
    assert abs(estimate.mean - exact) <= 4 * estimate.standard_error


def test_sparse_and_dense_simulators_agree_within_their_errors(tiger_policy):
    tiger, policy = tiger_policy
    dense = simulate_policy(tiger, policy, 4000, horizon=60, seed=2)
    sparse_ = simulate_sparse(tiger, policy, 4000, horizon=60, seed=2)
    joint = np.hypot(dense.standard_error, sparse_.standard_error)
    assert abs(dense.mean - sparse_.mean) <= 4 * joint


def _sparse_start_model() -> TabularPOMDP:
    """A 5-state chain whose start belief has zeros and whose rows are sparse."""
    rng = np.random.default_rng(7)
    base = random_pomdp(rng, n_states=5, n_actions=2, n_observations=2, discount=0.9)
    transitions = []
    for a in range(2):
        t = np.zeros((5, 5))
        for s in range(5):
            t[s, s] = 0.7
            t[s, (s + 1 + a) % 5] = 0.3
        transitions.append(sparse.csr_array(t))
    b0 = np.array([0.0, 0.5, 0.0, 0.5, 0.0])
    return TabularPOMDP(tuple(transitions), base.observations, base.rewards, b0, base.discount,
                        base.states, base.actions, base.observation_names)


def test_sparse_simulator_starts_on_the_support_of_b0():
    pomdp = _sparse_start_model()
    policy = SARSOPSolver(precision=1e-2, compiled=False).solve(pomdp)
    exact = exact_return(pomdp, policy, horizon=4)
    estimate = simulate_sparse(pomdp, policy, 20000, horizon=4, seed=5)
    assert abs(estimate.mean - exact) <= 4 * estimate.standard_error


def test_compiled_and_interpreted_loops_give_the_same_returns(tiger_policy):
    tiger, policy = tiger_policy
    compiled = simulate_sparse(tiger, policy, 30, horizon=40, seed=4, compiled=True, threads=1)
    interpreted = simulate_sparse(tiger, policy, 30, horizon=40, seed=4, compiled=False)
    assert compiled == interpreted


def test_the_returns_do_not_depend_on_threads_or_the_memo(tiger_policy):
    tiger, policy = tiger_policy
    one = simulate_sparse(tiger, policy, 500, horizon=80, seed=9, threads=1)
    three = simulate_sparse(tiger, policy, 500, horizon=80, seed=9, threads=3)
    no_memo = simulate_sparse(tiger, policy, 500, horizon=80, seed=9, threads=2, memo_size=1)
    assert one == three == no_memo
    assert simulate_sparse(tiger, policy, 500, horizon=80, seed=10) != one


def test_ties_go_to_the_first_best_vector_as_the_policy_s():
    # two vectors equal at every belief: the policy acts with the first's action. Listening
    # (-1) and opening a door (-45 from b0) earn different first steps, so the return shows
    # which action was taken.
    tiger = tiger_pomdp()
    listen, open_left = tiger.actions.index("listen"), tiger.actions.index("open-left")
    alphas = np.array([[1.0, 1.0], [1.0, 1.0]])
    for actions, first_reward in (((listen, open_left), -1.0), ((open_left, listen), -45.0)):
        policy = AlphaVectorPolicy(alphas, np.array(actions), tiger.actions, tiger.states)
        assert policy.action(np.array([0.5, 0.5])) == actions[0]
        assert exact_return(tiger, policy, horizon=1) == pytest.approx(first_reward)
        estimate = simulate_sparse(tiger, policy, 4000, horizon=1, seed=1)
        # listening earns -1 in either state (no spread); a door -45 on average
        assert abs(estimate.mean - first_reward) <= 4 * estimate.standard_error + 1e-9


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"n_episodes": 1}, "n_episodes"),
    ({"horizon": 0}, "horizon"),
    ({"memo_size": 0}, "memo_size"),
])
def test_bad_arguments_are_refused(tiger_policy, kwargs, message):
    tiger, policy = tiger_policy
    arguments = {"n_episodes": 10, "horizon": 5, **kwargs}
    with pytest.raises(ValueError, match=message):
        simulate_sparse(tiger, policy, **arguments)


def test_a_policy_of_another_model_is_refused(tiger_policy):
    tiger, _ = tiger_policy
    other = AlphaVectorPolicy(np.zeros((1, 3)), np.array([0]), tiger.actions,
                              tuple(f"s{i}" for i in range(3)))
    with pytest.raises(ValueError, match="states"):
        simulate_sparse(tiger, other, 10, 5)


def test_exact_return_oracle_on_a_closed_form_case():
    # always listening in the tiger problem earns -1 per step: -(1 - g^H) / (1 - g)
    tiger = tiger_pomdp()
    listen = tiger.actions.index("listen")
    policy = AlphaVectorPolicy(np.zeros((1, 2)), np.array([listen]), tiger.actions, tiger.states)
    g = tiger.discount
    for h in (1, 3, 5):
        assert exact_return(tiger, policy, h) == pytest.approx(-(1 - g ** h) / (1 - g))
    estimate = simulate_sparse(tiger, policy, 50, horizon=5, seed=0)
    assert estimate.mean == pytest.approx(-(1 - g ** 5) / (1 - g))
    assert estimate.standard_error == pytest.approx(0.0, abs=1e-12)

