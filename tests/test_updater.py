"""The Bayes filter: single, batched NumPy and compiled paths agree; impossible observations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uascma.model.pomdp import build_cma_pomdp
from uascma.pomdp.updater import CompiledUpdater, DiscreteUpdater


def random_model(rng, n_s, n_a, n_o):
    t = rng.random((n_a, n_s, n_s)) * (rng.random((n_a, n_s, n_s)) < 0.4)
    t[:, np.arange(n_s), np.arange(n_s)] += 0.05
    t /= t.sum(axis=2, keepdims=True)
    o = rng.random((n_a, n_s, n_o)) * (rng.random((n_a, n_s, n_o)) < 0.5)
    o[:, :, 0] += 0.01
    o /= o.sum(axis=2, keepdims=True)
    return t, o


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 12), st.integers(1, 4), st.integers(1, 6),
       st.integers(1, 40))
def test_batched_equals_one_at_a_time(seed, n_s, n_a, n_o, n):
    rng = np.random.default_rng(seed)
    t, o = random_model(rng, n_s, n_a, n_o)
    beliefs = rng.random((n, n_s)) * (rng.random((n, n_s)) < 0.6)
    beliefs[:, 0] += 1e-3
    beliefs /= beliefs.sum(axis=1, keepdims=True)
    actions = rng.integers(0, n_a, n)
    obs = rng.integers(0, n_o, n)
    single = DiscreteUpdater(t, o)
    expected = np.stack([single.update(b, a, z) for b, a, z in zip(beliefs, actions, obs)])
    batched = DiscreteUpdater(t, o)
    assert np.allclose(batched.update_batch(beliefs, actions, obs), expected, atol=1e-12, rtol=0)
    assert batched.fallbacks == single.fallbacks
    for compiled in (True, False):
        updater = CompiledUpdater(t, o, compiled=compiled)
        work = beliefs.copy()
        rows = np.arange(n)
        p_max, map_state = updater.update_rows(work, rows, actions, obs)
        assert np.allclose(work, expected, atol=1e-12, rtol=0)
        assert np.allclose(p_max, expected.max(axis=1), atol=1e-12)
        assert np.array_equal(map_state, np.argmax(work, axis=1))
        assert updater.fallbacks == single.fallbacks
    assert np.all(np.isfinite(expected)) and np.allclose(expected.sum(axis=1), 1.0)


def test_impossible_observation_falls_back_to_the_prediction():
    # end states emitting one fixed observation make the others impossible from b0
    pomdp = build_cma_pomdp(p_obs=1.0, battery="G", terminal_observation="N|MM1|RM1")
    up = DiscreteUpdater.for_pomdp(pomdp)
    b = pomdp.initial_belief
    # with P_o = 1 a nominal healthy flight cannot show a jam in ELASAP
    from uascma.model.pomdp import OBSERVATION_NAMES

    o = OBSERVATION_NAMES.index("ELASAP|JF|RM0")
    posterior = up.update(b, 0, o)
    assert up.fallbacks == 1 and np.all(np.isfinite(posterior))
    assert np.allclose(posterior, up.predict(b, 0) / up.predict(b, 0).sum())
    nominal = OBSERVATION_NAMES.index("N|MM1|RM1")
    batch = up.update_batch(np.stack([b, b]), np.array([0, 0]), np.array([o, nominal]))
    assert up.fallbacks == 2 and np.all(np.isfinite(batch))
    compiled = CompiledUpdater(up.transitions, up.observations)
    work = np.stack([b, b])
    compiled.update_rows(work, np.array([0, 1]), np.array([0, 0]), np.array([o, nominal]))
    assert compiled.fallbacks == 1 and np.allclose(work, batch, atol=1e-12)


def test_rows_not_listed_are_untouched():
    pomdp = build_cma_pomdp(p_obs=0.8, battery="M")
    up = CompiledUpdater(pomdp.dense_transitions(), pomdp.dense_observations())
    beliefs = np.tile(pomdp.initial_belief, (3, 1))
    before = beliefs.copy()
    up.update_rows(beliefs, np.array([1]), np.array([0]), np.array([3]))
    assert np.array_equal(beliefs[[0, 2]], before[[0, 2]])
    assert not np.array_equal(beliefs[1], before[1])


def test_updater_matches_solver_update():
    """The solvers' belief helper and the simulator's filter are the same Bayes rule."""
    from uascma.pomdp.beliefs import update_belief

    pomdp = build_cma_pomdp(p_obs=0.7, battery="P")
    up = DiscreteUpdater.for_pomdp(pomdp)
    b = pomdp.initial_belief
    for a, o in [(0, 3), (0, 2), (3, 1), (0, 15), (2, 9)]:
        try:
            expected = update_belief(pomdp, b, a, o)
        except ValueError:
            continue
        got = up.update(b, a, o)
        assert got == pytest.approx(expected, abs=1e-12)
        b = got


def test_conditioning_on_flight_commutes_with_the_model_filter():
    """Conditioning each step on 'still flying' = the model's posterior restricted, renormalised;
    and an alpha-vector policy picks the same action on both."""
    from uascma.model.states import END_STATES, STATE_NAMES
    from uascma.pomdp.qmdp import QMDPSolver

    pomdp = build_cma_pomdp(p_obs=0.7, battery="P")
    flying = np.array([s not in END_STATES for s in STATE_NAMES])
    plain = DiscreteUpdater.for_pomdp(pomdp)
    conditioned = DiscreteUpdater.for_pomdp(pomdp, flying)
    compiled = CompiledUpdater(plain.transitions, plain.observations, flying)
    qmdp = QMDPSolver().solve(pomdp)
    rng = np.random.default_rng(4)
    t, obs = plain.transitions, plain.observations
    for _run in range(20):
        state = int(np.argmax(pomdp.initial_belief))
        b_plain = b_cond = pomdp.initial_belief
        work = pomdp.initial_belief[None, :].copy()
        for _ in range(80):
            a = qmdp.action(b_cond)
            state = int(rng.choice(112, p=t[a, state]))
            if not flying[state]:
                break
            o = int(rng.choice(18, p=obs[a, state]))
            b_plain = plain.update(b_plain, a, o)
            b_cond = conditioned.update(b_cond, a, o)
            compiled.update_rows(work, np.array([0]), np.array([a]), np.array([o]))
            restricted = b_plain * flying
            assert np.allclose(b_cond, restricted / restricted.sum(), atol=1e-10)
            assert np.allclose(work[0], b_cond, atol=1e-12)
            assert b_cond[~flying].sum() == 0.0
            assert qmdp.action(b_plain) == qmdp.action(b_cond)
    assert plain.fallbacks == conditioned.fallbacks == 0
