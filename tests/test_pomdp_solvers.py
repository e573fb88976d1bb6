"""Bound solvers (QMDP, FIB, blind), exact value iteration and the alpha-vector policy."""

from __future__ import annotations

import numpy as np
import pytest

from benchfiles import read_benchmark
from exact_pomdp import ExactSolverLimitError, ExactValueIteration, prune
from uascma.errors import ModelFileError
from uascma.pomdp.beliefs import compile_pomdp, update_belief
from uascma.pomdp.blind import BlindLowerBound
from uascma.pomdp.fib import FIBSolver
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.qmdp import QMDPSolver
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp

#: Tiger's optimal value at the uniform belief, bracketed by our exact value iteration
#: (``ExactValueIteration(precision=1e-4)``: [19.371353, 19.371451]); the value usually
#: reported for Tiger is 19.37.
TIGER_VALUE = 19.3714


def b0_value(policy: AlphaVectorPolicy, pomdp) -> float:
    return policy.value(np.asarray(pomdp.initial_belief))


# ----------------------------------------------------------------------------- bound solvers


def test_tiger_bounds_are_ordered_and_bracket_the_optimum():
    tiger = tiger_pomdp()
    qmdp = b0_value(QMDPSolver().solve(tiger), tiger)
    fib = b0_value(FIBSolver().solve(tiger), tiger)
    blind = b0_value(BlindLowerBound().solve(tiger), tiger)
    assert qmdp >= fib >= TIGER_VALUE >= blind
    # the closed forms: QMDP opens the right door at once forever, blind listens forever
    assert qmdp == pytest.approx(10.0 / (1 - 0.95) - 11.0, abs=1e-4)
    assert blind == pytest.approx(-1.0 / (1 - 0.95), abs=1e-9)


def test_bounds_hold_pointwise_for_capped_sweeps():
    # a single sweep is far from converged; the documented margin must still make it an
    # upper bound of the converged vectors everywhere
    tiger = tiger_pomdp()
    model = compile_pomdp(tiger)
    converged = FIBSolver().vectors(model)
    for sweeps in (1, 3, 10):
        assert np.all(FIBSolver(max_sweeps=sweeps).vectors(model) >= converged - 1e-9)
        assert np.all(QMDPSolver(max_sweeps=sweeps).vectors(model)
                      >= QMDPSolver().vectors(model) - 1e-9)


def test_solve_info_keys():
    tiger = tiger_pomdp()
    for solver in (QMDPSolver(), FIBSolver(), BlindLowerBound()):
        policy, info = solver.solve_info(tiger)
        d = info.as_dict()
        assert {"lower", "upper", "gap", "time_s", "alpha_vectors", "beliefs",
                "stopped_by"} <= set(d)
        assert d["stopped_by"] == "converged"
        assert d["gap"] == pytest.approx(d["upper"] - d["lower"])
        assert info.lower <= TIGER_VALUE <= info.upper
        assert policy.n_vectors == 3


# (states, seed) pairs whose exact value functions stay small enough to be quick
RANDOM_CASES = [(2, seed) for seed in range(6)] + [(3, seed) for seed in (0, 1, 3, 4)]


@pytest.mark.parametrize("n_states, seed", RANDOM_CASES)
def test_random_models_bounds_against_exact(n_states, seed):
    rng = np.random.default_rng(seed)
    pomdp = random_pomdp(rng, n_states=n_states, n_actions=2, n_observations=2, discount=0.5)
    _, exact = ExactValueIteration(precision=1e-5).solve_info(pomdp)
    assert exact.stopped_by == "precision"
    b0 = pomdp.initial_belief
    qmdp = b0_value(QMDPSolver().solve(pomdp), pomdp)
    fib = b0_value(FIBSolver().solve(pomdp), pomdp)
    blind = b0_value(BlindLowerBound().solve(pomdp), pomdp)
    tol = 1e-7
    assert qmdp >= fib - tol
    assert fib >= exact.lower - tol
    assert blind <= exact.upper + tol
    # pointwise: FIB above the exact lower sequence at random beliefs
    beliefs = rng.dirichlet(np.ones(n_states), size=50)
    exact_policy = ExactValueIteration(precision=1e-5).solve(pomdp)
    assert np.all(FIBSolver().solve(pomdp).values(beliefs) >= exact_policy.values(beliefs) - tol)
    assert b0.shape == (n_states,)


# ----------------------------------------------------------------------------- exact VI


@pytest.mark.slow
def test_exact_tiger_bracket_is_tight_and_contains_known_value():
    _, info = ExactValueIteration(precision=0.5).solve_info(tiger_pomdp())
    assert info.lower <= TIGER_VALUE <= info.upper
    assert info.gap <= 0.5


def test_exact_on_1d_benchmark():
    pomdp = read_benchmark("1d.pomdp")
    _, info = ExactValueIteration(precision=1e-4).solve_info(pomdp)
    assert info.gap <= 1e-4
    qmdp = QMDPSolver().solve_info(pomdp)[1].upper
    fib = FIBSolver().solve_info(pomdp)[1].upper
    assert qmdp >= fib >= info.lower


def test_prune_keeps_exactly_the_upper_envelope():
    vectors = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                        [0.3, 0.3, 0.3],  # below the envelope everywhere (max >= 1/3)
                        [0.5, 0.5, 0.2],  # wins near (1/2, 1/2, 0)
                        [0.9, 0.0, 0.0]])  # pointwise dominated
    kept, _ = prune(vectors, np.arange(6), 1e-12)
    kept_rows = {tuple(v) for v in kept}
    assert kept_rows == {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.5, 0.5, 0.2)}


def test_two_state_envelope_agrees_with_the_lp_filter():
    import exact_pomdp as exact

    rng = np.random.default_rng(0)
    grid = np.linspace(0.0, 1.0, 2001)
    beliefs = np.stack([1 - grid, grid], axis=1)
    for trial in range(200):
        vectors = rng.normal(size=(int(rng.integers(2, 15)), 2))
        if trial % 3 == 0:  # near-twins must not both be dropped
            vectors = np.vstack([vectors, vectors[:3] + rng.normal(scale=1e-12, size=(
                min(3, vectors.shape[0]), 2))])
        vectors, actions = exact._remove_pointwise_dominated(vectors, np.arange(len(vectors)),
                                                             1e-9)
        hull, _ = exact._prune_two_states(vectors, actions, 1e-9)
        lp, _ = exact._prune_lp(vectors, actions, 1e-9, None)
        assert len(hull) == len(lp)
        full = (beliefs @ vectors.T).max(axis=1)
        assert np.max(full - (beliefs @ hull.T).max(axis=1)) <= 1e-8


def test_exact_vector_limit_raises():
    with pytest.raises(ExactSolverLimitError):
        ExactValueIteration(precision=1e-9, max_vectors=3).solve(tiger_pomdp())


# ----------------------------------------------------------------------------- policy


def _small_policy() -> AlphaVectorPolicy:
    return AlphaVectorPolicy(np.array([[1.0, -1.0], [0.0, 0.5], [-1.0, 1.0]]),
                             np.array([0, 2, 1]), ("a", "b", "c"), ("s0", "s1"))


def test_policy_action_and_value_single_and_batched():
    policy = _small_policy()
    beliefs = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    assert [policy.action(b) for b in beliefs] == [0, 2, 1]
    assert policy.actions(beliefs).tolist() == [0, 2, 1]
    assert policy.values(beliefs) == pytest.approx([1.0, 0.25, 1.0])
    assert policy.value(beliefs[1]) == pytest.approx(0.25)
    assert policy.action_name(beliefs[1]) == "c"
    with pytest.raises(ValueError):
        policy.value(np.ones(3) / 3)


def test_policy_npz_round_trip(tmp_path):
    policy = _small_policy()
    path = tmp_path / "p.npz"
    policy.save(path)
    loaded = AlphaVectorPolicy.load(path)
    assert np.array_equal(loaded.alphas, policy.alphas)
    assert np.array_equal(loaded.alpha_actions, policy.alpha_actions)
    assert loaded.action_names == policy.action_names
    assert loaded.state_names == policy.state_names
    assert [p.name for p in tmp_path.iterdir()] == ["p.npz"]  # no temporary left behind


def test_policy_appl_xml_round_trip(tmp_path):
    policy = QMDPSolver().solve(tiger_pomdp())
    path = tmp_path / "tiger.policy"
    policy.save_appl(path, model_name="Tiger.pomdp")
    text = path.read_text(encoding="latin-1")
    assert '<AlphaVector vectorLength="2" numObsValue="1" numVectors="3">' in text
    assert '<Vector action="1" obsValue="0">' in text
    loaded = AlphaVectorPolicy.load_appl(path)
    assert np.array_equal(loaded.alphas, policy.alphas)  # repr() floats round-trip exactly
    assert np.array_equal(loaded.alpha_actions, policy.alpha_actions)


def test_policy_reads_appl_sparse_vectors():
    text = ('<?xml version="1.0"?><Policy version="0.1" type="value" model="m">'
            '<AlphaVector vectorLength="3" numObsValue="1" numVectors="2">'
            '<Vector action="0" obsValue="0">1 2 3</Vector>'
            '<SparseVector action="1" obsValue="0"><Entry>2 5.5</Entry></SparseVector>'
            '</AlphaVector></Policy>')
    policy = AlphaVectorPolicy.from_appl_xml(text)
    assert policy.alphas.tolist() == [[1.0, 2.0, 3.0], [0.0, 0.0, 5.5]]
    assert policy.alpha_actions.tolist() == [0, 1]


@pytest.mark.parametrize("text, fragment", [
    ("<Policy><AlphaVector vectorLength='2'><Vector action='0'>1</Vector></AlphaVector>"
     "</Policy>", "1 entries"),
    ("<Nope/>", "expected <Policy>"),
    ("<Policy><AlphaVector vectorLength='2' numObsValue='3'/></Policy>", "numObsValue"),
    ("<Policy><AlphaVector vectorLength='2' numVectors='2'><Vector action='0'>1 2</Vector>"
     "</AlphaVector></Policy>", "numVectors=2"),
    ("<Policy", "cannot parse"),
])
def test_policy_appl_errors_are_clear(text, fragment):
    with pytest.raises(ModelFileError, match=fragment):
        AlphaVectorPolicy.from_appl_xml(text)


def test_policy_load_rejects_other_npz(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, a=np.zeros(2))
    with pytest.raises(ModelFileError, match="not a uascma"):
        AlphaVectorPolicy.load(path)


def test_belief_update_tiger():
    tiger = tiger_pomdp()
    b = update_belief(tiger, np.array([0.5, 0.5]), 0, 0)
    assert b == pytest.approx([0.85, 0.15])
    assert update_belief(compile_pomdp(tiger), b, 0, 0) == pytest.approx(
        [0.85**2 / (0.85**2 + 0.15**2), 0.15**2 / (0.85**2 + 0.15**2)])
