"""SARSOP: bounds that can be trusted, convergence to the requested precision, both kernels."""

from __future__ import annotations

import io

import numpy as np
import pytest

from benchfiles import read_benchmark
from exact_pomdp import ExactValueIteration
from uascma.errors import UascmaError
from uascma.pomdp.evaluation import simulate_policy
from uascma.pomdp.fib import FIBSolver
from uascma.pomdp.qmdp import QMDPSolver
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.sarsop.solver import SolverSettingsError
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

#: Tiger's optimal value at b0, bracketed by exact value iteration to [19.371353, 19.371451].
TIGER_VALUE = 19.3714
TIGER_EXACT = (19.371353, 19.371451)

#: The C++ APPL pomdpsol figures measured on this machine ( precision 1e-3, 60 s timeout):
#: (lower, upper) at b0. The truth lies in each interval, so ours must overlap it.
CPP_BOUNDS = {
    "Tiger.pomdp": (19.3711, 19.3721),
    "RockSample_4_4.pomdp": (17.9245, 17.9245),
    "tiger-grid.pomdp": (2.2528, 2.5318),
    "Hallway.pomdp": (0.9937, 1.2064),
    "Hallway2.pomdp": (0.3578, 0.9045),
    "RockSample_5_5.pomdp": (19.237, 20.437),
    "TagAvoid.pomdp": (-6.201, -1.942),
    "RockSample_5_7.pomdp": (24.383, 27.180),
    "RockSample_7_8.pomdp.gz": (20.352, 25.438),
}
# RockSample_4_4's C++ bounds are printed to 4 decimals; allow that rounding
CPP_ROUNDING = 5e-4

KERNELS = [pytest.param(False, id="numpy"), pytest.param(True, id="numba")]


@pytest.mark.parametrize("compiled", KERNELS)
def test_tiger_converges_to_precision_around_the_optimum(compiled):
    policy, info = SARSOPSolver(precision=1e-3, compiled=compiled).solve_info(tiger_pomdp())
    assert info.stopped_by == "precision"
    assert info.gap <= 1e-3
    assert info.lower <= TIGER_VALUE <= info.upper
    lo, hi = CPP_BOUNDS["Tiger.pomdp"]
    assert info.lower <= hi and info.upper >= lo
    assert policy.value(np.array([0.5, 0.5])) == pytest.approx(info.lower)
    assert policy.action(np.array([0.5, 0.5])) == 0  # listen first
    d = info.as_dict()
    assert {"lower", "upper", "gap", "time_s", "alpha_vectors", "beliefs",
            "stopped_by"} <= set(d)
    assert d["alpha_vectors"] == policy.n_vectors and d["beliefs"] >= 1




def _same_search(a, b):
    """The compiled and the NumPy path took the same trials to the same bounds."""
    assert a.lower == pytest.approx(b.lower, abs=1e-9)
    assert a.upper == pytest.approx(b.upper, abs=1e-9)
    assert (a.beliefs, a.iterations, a.backups, a.stopped_by) == \
        (b.beliefs, b.iterations, b.backups, b.stopped_by)
    assert a.extra["sawtooth_points"] == b.extra["sawtooth_points"]
    assert a.extra["corner_sweeps"] == b.extra["corner_sweeps"]


def test_numpy_and_numba_kernels_agree():
    pomdp = random_pomdp(np.random.default_rng(7), n_states=6, n_actions=3, n_observations=3,
                         discount=0.9)
    a = SARSOPSolver(max_trials=40, compiled=False).solve_info(pomdp)[1]
    b = SARSOPSolver(max_trials=40, compiled=True).solve_info(pomdp)[1]
    assert a.extra["engine"] == "numpy" and b.extra["engine"] == "compiled"
    _same_search(a, b)


@pytest.mark.parametrize("seed, shape, settings", [
    (11, (2, 3, 2), {"precision": 1e-4}),
    (12, (8, 4, 3), {"max_trials": 60}),
    (13, (12, 2, 5), {"max_trials": 60, "corner_stall_trials": 2}),
    (14, (5, 3, 4), {"max_trials": 60, "init_upper": QMDPSolver(), "corner_stall_trials": 3}),
    (15, (20, 3, 3), {"max_trials": 40, "prune_growth": 0.0, "epsilon": 1.0}),
    (16, (20, 3, 6), {"max_trials": 60, "prune_growth": 0.0, "keep_successor_witnesses": True}),
    (17, (8, 4, 3), {"max_trials": 60, "descent_backups": False}),
    (18, (20, 3, 6), {"max_trials": 40, "descent_backups": False, "prune_growth": 0.0}),
])
def test_compiled_search_is_the_numpy_search(seed, shape, settings):
    n_s, n_a, n_o = shape
    pomdp = random_pomdp(np.random.default_rng(seed), n_states=n_s, n_actions=n_a,
                         n_observations=n_o, discount=0.9)
    a = SARSOPSolver(compiled=False, **settings).solve_info(pomdp)
    b = SARSOPSolver(compiled=True, **settings).solve_info(pomdp)
    _same_search(a[1], b[1])
    beliefs = np.random.default_rng(seed).dirichlet(np.ones(n_s), size=20)
    for belief in beliefs:
        assert a[0].value(belief) == pytest.approx(b[0].value(belief), abs=1e-9)


@pytest.mark.parametrize("name", ["Tiger.pomdp", "4x3.95.POMDP", "cheese.95.POMDP",
                                  "RockSample_4_4.pomdp"])
@pytest.mark.parametrize("descent", [True, False])
def test_compiled_search_is_the_numpy_search_on_benchmark_files(name, descent):
    pomdp = read_benchmark(name)
    a = SARSOPSolver(max_trials=25, compiled=False, descent_backups=descent).solve_info(pomdp)[1]
    b = SARSOPSolver(max_trials=25, compiled=True, descent_backups=descent).solve_info(pomdp)[1]
    _same_search(a, b)


def test_compiled_search_grows_its_arrays(monkeypatch):
    from uascma.pomdp.sarsop import engine

    pomdp = random_pomdp(np.random.default_rng(21), n_states=10, n_actions=3, n_observations=3,
                         discount=0.95)
    roomy = SARSOPSolver(max_trials=80, compiled=True).solve_info(pomdp)[1]
    monkeypatch.setattr(engine, "INITIAL_CAPACITY", 2)
    tight = SARSOPSolver(max_trials=80, compiled=True).solve_info(pomdp)[1]
    assert tight.beliefs > 2 and tight.extra["sawtooth_points"] > 2
    _same_search(roomy, tight)


@pytest.mark.parametrize("name", ["Tiger.pomdp", "4x3.95.POMDP", "network.POMDP",
                                  "Hallway.pomdp"])
def test_compiled_fib_is_the_numpy_fib(name):
    from uascma.pomdp.beliefs import compile_pomdp
    from uascma.pomdp.sarsop import compiled
    from uascma.pomdp.sarsop.engine import stacked_transitions

    model = compile_pomdp(read_benchmark(name))
    expected = FIBSolver().vectors(model)
    got = compiled.fib_vectors(*stacked_transitions(model), model.observations, model.rewards,
                               model.discount, 1e-6, -1)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * max(1.0, np.abs(expected).max()))


def test_pruning_waits_until_it_pays():
    from uascma.pomdp.sarsop.prune import prune_due

    assert not prune_due(105, 100, 0.1, 10, 4)  # grew by less than the fraction
    assert prune_due(120, 100, 0.1, 10, 4)  # small tree: as soon as the fraction is reached
    assert not prune_due(120, 100, 0.1, 1_000_000, 4)  # large tree: a prune costs more
    assert prune_due(20_000, 100, 0.1, 1_000_000, 72)  # ... until the surplus costs more


@pytest.mark.parametrize("seed", range(5))
def test_random_models_bracket_exact_value(seed):
    pomdp = random_pomdp(np.random.default_rng(100 + seed), n_states=2, n_actions=3,
                         n_observations=2, discount=0.8)
    _, exact = ExactValueIteration(precision=1e-6).solve_info(pomdp)
    _, info = SARSOPSolver(precision=1e-4, compiled=False).solve_info(pomdp)
    assert info.stopped_by == "precision" and info.gap <= 1e-4
    assert info.lower <= exact.upper + 1e-9
    assert info.upper >= exact.lower - 1e-9


def test_tiger_at_lower_discount_matches_exact_vi():
    tiger = tiger_pomdp(discount=0.75)
    _, exact = ExactValueIteration(precision=1e-6).solve_info(tiger)
    _, info = SARSOPSolver(precision=1e-5, compiled=False).solve_info(tiger)
    assert info.lower <= exact.upper + 1e-9 and info.upper >= exact.lower - 1e-9
    assert info.gap <= 1e-5


def test_lower_bound_is_a_real_policy_value():
    tiger = tiger_pomdp()
    policy, info = SARSOPSolver(precision=1e-2, compiled=False).solve_info(tiger)
    # horizon 250 truncates by 0.95^250 * 100 / 0.05 < 0.01
    estimate = simulate_policy(tiger, policy, n_episodes=20000, horizon=250, seed=3)
    assert info.lower <= estimate.mean + 4 * estimate.standard_error


def test_gap_shrinks_with_requested_precision():
    tiger = tiger_pomdp()
    gaps = [SARSOPSolver(precision=p, compiled=False).solve_info(tiger)[1].gap
            for p in (1.0, 1e-1, 1e-3)]
    assert gaps[0] <= 1.0 and gaps[1] <= 1e-1 and gaps[2] <= 1e-3


def test_initialisers_are_swappable():
    tiger = tiger_pomdp()
    _, info = SARSOPSolver(init_upper=QMDPSolver(), compiled=False).solve_info(tiger)
    assert info.lower <= TIGER_VALUE <= info.upper and info.gap <= 1e-3


def test_max_trials_stops_with_valid_bounds_and_verbose_table():
    stream = io.StringIO()
    _, info = SARSOPSolver(max_trials=2, verbose=True, stream=stream,
                           compiled=False).solve_info(tiger_pomdp())
    assert info.stopped_by == "timeout" and info.iterations == 2
    assert info.lower <= TIGER_VALUE <= info.upper
    text = stream.getvalue().splitlines()
    assert text[0].split() == ["time_s", "trials", "backups", "lower", "upper", "gap",
                               "alphas", "beliefs"]
    assert len(text) >= 2


def test_timeout_setting_is_honoured():
    pomdp = random_pomdp(np.random.default_rng(1), n_states=30, n_actions=4, n_observations=5,
                         discount=0.99)
    _, info = SARSOPSolver(precision=1e-9, timeout=0.5, compiled=False).solve_info(pomdp)
    assert info.stopped_by == "timeout"
    assert info.lower <= info.upper


@pytest.mark.parametrize("compiled", [False, True])
def test_compiling_does_not_count_against_the_timeout(monkeypatch, compiled):
    """A first solve of an install compiles its kernels for half a minute; the timeout is on the
    search. Here the compile clock says that a very long compilation happened as soon as the
    solve started (it reads 0 s when the deadline is set, 10^9 s ever after), so a timeout of a
    microsecond never passes and the solve ends at its precision; on the wall clock it would
    have stopped at once."""
    import itertools

    from uascma import jitcache

    reads = itertools.count()
    monkeypatch.setattr(jitcache, "compile_seconds",
                        lambda: 0.0 if next(reads) == 0 else 1e9)
    _, info = SARSOPSolver(precision=1e-3, timeout=1e-6, compiled=compiled).solve_info(
        tiger_pomdp())
    assert info.stopped_by == "precision" and info.gap <= 1e-3
    assert info.extra["compile_s"] == 1e9


@pytest.mark.parametrize("kwargs", [{"precision": 0}, {"timeout": -1}, {"epsilon": 2},
                                    {"kappa": 0}, {"corner_period": 0},
                                    {"point_prune_growth": -0.1}])
def test_bad_settings_are_user_errors(kwargs):
    with pytest.raises(UascmaError):
        SARSOPSolver(**kwargs)


# ------------------------------------------------- corner sweeps, point pruning

#: The solver before corner sweeps and point pruning: corner sweeps only on a stall, every
#: sawtooth point kept,
#: every action's lower bound backed up.
PREVIOUS = {"corner_period": None, "point_prune_growth": None, "skip_actions": False}


def _random_sawtooth(rng, n_states=5, n_points=60):
    """A sawtooth bound over random points, some of them dominated by others."""
    from uascma.pomdp.sarsop.bounds import SawtoothUpperBound

    upper = SawtoothUpperBound(rng.uniform(5.0, 10.0, size=(2, n_states)))
    for _ in range(n_points):
        size = int(rng.integers(1, n_states + 1))
        support = np.sort(rng.choice(n_states, size=size, replace=False))
        probabilities = rng.dirichlet(np.ones(size))
        belief = np.zeros(n_states)
        belief[support] = probabilities
        # anywhere from well below the current bound to above it (useless points too)
        value = float(upper.values(belief[None, :])[0]) - rng.uniform(-0.5, 2.0)
        upper.add_point(support, probabilities, value)
    return upper


@pytest.mark.parametrize("seed", range(4))
def test_dropping_dominated_points_leaves_the_sawtooth_unchanged(seed):
    rng = np.random.default_rng(300 + seed)
    upper = _random_sawtooth(rng)
    n_states = upper.corners.shape[0]
    queries = np.vstack([rng.dirichlet(np.ones(n_states), size=200),
                         rng.dirichlet(0.2 * np.ones(n_states), size=200),  # near faces
                         np.eye(n_states)])
    before = upper.values(queries)
    n_before = upper.n_points
    mapping = upper.prune_dominated(1e-12)
    assert 0 < upper.n_points < n_before
    assert mapping.shape == (n_before,) and np.sum(mapping >= 0) == upper.n_points
    np.testing.assert_allclose(upper.values(queries), before, rtol=0, atol=1e-12)
    # the kept points are mutually undominated: a second prune drops nothing
    assert np.all(upper.prune_dominated(1e-12) == np.arange(upper.n_points))


@pytest.mark.parametrize("compiled", KERNELS)
def test_point_pruning_does_not_change_the_search(compiled):
    pomdp = random_pomdp(np.random.default_rng(31), n_states=12, n_actions=3,
                         n_observations=3, discount=0.95)
    kept = SARSOPSolver(max_trials=80, point_prune_growth=None, compiled=compiled)
    pruned = SARSOPSolver(max_trials=80, point_prune_growth=0.0, compiled=compiled)
    a, b = kept.solve_info(pomdp)[1], pruned.solve_info(pomdp)[1]
    assert a.lower == pytest.approx(b.lower, abs=1e-9)
    assert a.upper == pytest.approx(b.upper, abs=1e-9)
    assert (a.beliefs, a.iterations, a.backups) == (b.beliefs, b.iterations, b.backups)
    assert b.extra["sawtooth_points"] < a.extra["sawtooth_points"]


@pytest.mark.parametrize("seed", range(4))
def test_periodic_corner_sweeps_bracket_the_exact_value(seed):
    pomdp = random_pomdp(np.random.default_rng(400 + seed), n_states=2, n_actions=3,
                         n_observations=2, discount=0.8)
    # the bracket holds after any number of steps; seed 403 is the slow one, for exact value
    # iteration and not for SARSOP (which needs 20 trials): its vectors grow ~1.45x and its
    # time ~3x a step, and its bracket shrinks by 0.8 a step (width 5e-3 after 8 steps, 1 s;
    # 1e-6 would take ~50 steps). The cap is what made this case run for minutes before.
    _, exact = ExactValueIteration(precision=1e-6, max_horizon=8).solve_info(pomdp)
    # a sweep after every 0.1 |S| backups: many sweeps, each must keep the bound valid
    for compiled in (False, True):
        for settings in ({"corner_period": 0.1}, PREVIOUS):
            _, info = SARSOPSolver(precision=1e-4, compiled=compiled,
                                   **settings).solve_info(pomdp)
            assert info.stopped_by == "precision" and info.gap <= 1e-4
            assert info.lower <= exact.upper + 1e-9
            assert info.upper >= exact.lower - 1e-9


#: The 8-state model of a solve that once hung: dense random beliefs, on which the sawtooth upper
#: bound converges slowly under any settings (gap about 3e-3 after 1500 trials, the previous
#: settings 4e-3); a solve asked for 1e-4 without a budget runs for a very long time, which a
#: budget must bound.
EIGHT_STATES = {"n_states": 8, "n_actions": 2, "n_observations": 4, "discount": 0.8}


def _eight_states():
    return random_pomdp(np.random.default_rng(0), **EIGHT_STATES)


@pytest.mark.parametrize("compiled", KERNELS)
def test_the_eight_state_model_honours_its_budgets(compiled):
    pomdp = _eight_states()
    b0 = np.asarray(pomdp.initial_belief)
    fib = FIBSolver().solve(pomdp).value(b0)
    for budget in ({"max_trials": 40}, {"timeout": 0.05}):
        _, info = SARSOPSolver(precision=1e-4, compiled=compiled, **budget).solve_info(pomdp)
        assert info.stopped_by == "timeout" and info.lower <= info.upper <= fib + 1e-9
        if "max_trials" in budget:
            assert info.iterations == 40


def test_the_eight_state_model_is_the_same_search_in_both_engines():
    pomdp = _eight_states()
    a = SARSOPSolver(max_trials=150, compiled=False).solve_info(pomdp)[1]
    b = SARSOPSolver(max_trials=150, compiled=True).solve_info(pomdp)[1]
    _same_search(a, b)
    assert a.extra["corner_sweeps"] > 0  # the periodic sweeps ran


def test_the_eight_state_model_reaches_a_coarse_precision_with_both_settings():
    pomdp = _eight_states()
    new = SARSOPSolver(precision=1e-2).solve_info(pomdp)[1]
    old = SARSOPSolver(precision=1e-2, **PREVIOUS).solve_info(pomdp)[1]
    assert new.stopped_by == old.stopped_by == "precision"
    assert new.lower <= old.upper + 1e-9 and old.lower <= new.upper + 1e-9


@pytest.mark.parametrize("compiled", KERNELS)
def test_a_tiny_timeout_returns_bounds_around_the_exact_value(compiled):
    # Tiger's value is bracketed by exact value iteration (TIGER_EXACT)
    _, info = SARSOPSolver(precision=1e-9, timeout=1e-3,
                           compiled=compiled).solve_info(tiger_pomdp())
    assert info.stopped_by == "timeout"
    assert info.lower <= TIGER_EXACT[1] and info.upper >= TIGER_EXACT[0]


@pytest.mark.parametrize("name", ["4x3.95.POMDP", "RockSample_4_4.pomdp", "Tiger.pomdp"])
def test_new_and_previous_settings_bracket_the_same_value(name):
    pomdp = read_benchmark(name)
    new = SARSOPSolver(precision=1e-3).solve_info(pomdp)[1]
    old = SARSOPSolver(precision=1e-3, **PREVIOUS).solve_info(pomdp)[1]
    assert new.gap <= 1e-3 and old.gap <= 1e-3
    assert new.lower <= old.upper + 1e-9 and old.lower <= new.upper + 1e-9


# ----------------------------------------------------------------------------- benchmarks

FAST_CONVERGING = ["RockSample_4_4.pomdp", "4x3.95.POMDP"]


@pytest.mark.parametrize("name", FAST_CONVERGING)
def test_benchmark_converges_to_precision(name):
    pomdp = read_benchmark(name)
    _, info = SARSOPSolver(precision=1e-3).solve_info(pomdp)
    assert info.stopped_by == "precision" and info.gap <= 1e-3
    if name in CPP_BOUNDS:
        lo, hi = CPP_BOUNDS[name]
        assert info.lower <= hi + CPP_ROUNDING and info.upper >= lo - CPP_ROUNDING


@pytest.mark.parametrize("name", ["tiger-grid.pomdp", "Hallway.pomdp", "Hallway2.pomdp",
                                  "RockSample_5_5.pomdp"])
def test_benchmark_bounds_overlap_the_cpp_bounds(name):
    pomdp = read_benchmark(name)
    _, info = SARSOPSolver(max_trials=30).solve_info(pomdp)
    lo, hi = CPP_BOUNDS[name]
    assert info.lower <= hi and info.upper >= lo


SMALL_FILES = ["Tiger.pomdp", "1d.pomdp", "paint.95.POMDP", "network.POMDP", "parr95.95.pomdp",
               "shuttle.95.POMDP", "4x3.95.POMDP", "cheese.95.POMDP", "mini-hall2.pomdp",
               "4x4.95.POMDP", "milos-aaai97.POMDP", "tiger-grid.pomdp", "Hallway.pomdp",
               "Hallway2.pomdp", "RockSample_4_4.pomdp", "RockSample_5_5.pomdp", "mit.POMDP",
               "pentagon.POMDP", "cit.POMDP", "sunysb.POMDP", "TagAvoid.pomdp",
               "RockSample_5_7.pomdp"]
# slow because of their initial bounds: discount 0.999 (aloha, machine) or size (the others)
LARGE_FILES = ["aloha.10.POMDP", "machine.POMDP", "fourth.POMDP", "RockSample_7_8.pomdp.gz"]


def _check_bound_order(name: str, trials: int) -> None:
    pomdp = read_benchmark(name)
    b0 = np.asarray(pomdp.initial_belief)
    qmdp = QMDPSolver().solve(pomdp).value(b0)
    fib = FIBSolver().solve(pomdp).value(b0)
    _, info = SARSOPSolver(max_trials=trials).solve_info(pomdp)
    tol = 1e-9 * max(1.0, abs(qmdp))
    assert qmdp >= fib - tol
    assert fib >= info.upper - tol
    assert info.upper >= info.lower - tol
    if name in CPP_BOUNDS:
        lo, hi = CPP_BOUNDS[name]
        assert info.lower <= hi + CPP_ROUNDING and info.upper >= lo - CPP_ROUNDING
    for known, exact in (("Tiger.pomdp", TIGER_VALUE),):
        if name == known:
            assert info.lower <= exact <= info.upper


@pytest.mark.parametrize("name", SMALL_FILES)
def test_bound_order_on_benchmark_files(name):
    _check_bound_order(name, trials=20)


@pytest.mark.slow
@pytest.mark.parametrize("name", LARGE_FILES)
def test_bound_order_on_large_benchmark_files(name):
    _check_bound_order(name, trials=5)


@pytest.mark.parametrize("name, lower, upper", [
    # exact value iteration brackets (ExactValueIteration(precision=1e-2), see BENCHMARKS.md)
    ("parr95.95.pomdp", 7.1996, 7.2091),
])
def test_benchmark_brackets_exact_value(name, lower, upper):
    pomdp = read_benchmark(name)
    _, info = SARSOPSolver(precision=1e-3).solve_info(pomdp)
    assert info.gap <= 1e-3
    assert info.lower <= upper and info.upper >= lower


def test_exact_oracle_on_benchmark_parr95():
    pomdp = read_benchmark("parr95.95.pomdp")
    _, exact = ExactValueIteration(precision=1e-2).solve_info(pomdp)
    _, info = SARSOPSolver(precision=1e-3).solve_info(pomdp)
    assert info.lower <= exact.upper and info.upper >= exact.lower


def test_the_policy_does_not_depend_on_how_the_search_is_sliced():
    # the compiled search runs in slices sized by its measured backup rate (which follows the
    # machine and its load) when it has a time limit or prints progress; a solve that ends at
    # its precision must return the same vectors however it was sliced
    from uascma.model.pomdp import build_cma_pomdp

    pomdp = build_cma_pomdp(p_obs=0.8, battery="P")
    runs = [SARSOPSolver(precision=1e-2, timeout=None).solve(pomdp),
            SARSOPSolver(precision=1e-2, timeout=3600).solve(pomdp),
            SARSOPSolver(precision=1e-2, timeout=3600, verbose=True, progress_interval=1e-4,
                         stream=io.StringIO()).solve(pomdp)]
    for other in runs[1:]:
        np.testing.assert_array_equal(other.alphas, runs[0].alphas)
        np.testing.assert_array_equal(other.alpha_actions, runs[0].alpha_actions)



def _numpy_search(pomdp, trials):
    """The NumPy search's pieces after ``trials`` trials, without its final prune."""
    from uascma.pomdp.beliefs import compile_pomdp
    from uascma.pomdp.blind import BlindLowerBound
    from uascma.pomdp.sarsop.backup import backup
    from uascma.pomdp.sarsop.bounds import AlphaVectorSet, SawtoothUpperBound
    from uascma.pomdp.sarsop.sample import sample_trial
    from uascma.pomdp.sarsop.tree import BeliefTree

    model = compile_pomdp(pomdp)
    init = BlindLowerBound().vectors(model)
    n = init.shape[0]  # a blind vector is its own successor
    lower = AlphaVectorSet(init, np.arange(n),
                           np.repeat(np.arange(n)[:, None], model.n_observations, axis=1))
    upper = SawtoothUpperBound(FIBSolver().vectors(model))
    tree = BeliefTree(model.n_states)
    b0 = model.initial_belief
    tree.find_or_add(b0, float(lower.values(b0[:, None])[0]), float(upper.values(b0[None])[0]))
    scale = float(np.ptp(model.rewards) / (1.0 - model.discount))
    for _ in range(trials):
        root = tree.nodes[0]
        path, _ = sample_trial(model, tree, lower, upper, 0.5 * (root.upper - root.lower), 0.5,
                               200, scale, lambda: False, True)
        for index in reversed(path):
            backup(model, tree.nodes[index], lower, upper, scale, True)
    return model, lower, tree, scale


def _best_action_only(child_lower, action):
    """``child_lower`` ``(A, O)`` with the rows of the other actions not scored (``-inf``)."""
    only = np.full_like(child_lower, -np.inf)
    only[action] = child_lower[action]
    return only


def _assert_successors_keep_their_values(model, vectors, beliefs, child_lower, scale):
    """At every successor ``b_ao`` a node's last backup scored (finite ``child_lower``
    ``(A, O)``), the ``vectors`` left find at least what it found: ``P(o|b,a) V_L(b_ao)``
    recomputed from the model (``joint_all``), not from the search's own arrays."""
    checked = 0
    for belief, found in zip(beliefs, child_lower, strict=True):
        joint = model.joint_all(belief)  # (S, A*O)
        values = (vectors @ joint).max(axis=0).reshape(found.shape)
        scored = np.isfinite(found)
        assert np.all(values[scored] >= found[scored] - 1e-9 * scale)
        checked += int(scored.sum())
    assert checked > 0


@pytest.mark.parametrize("name", ["tiger-grid.pomdp", "4x3.95.POMDP"])
def test_pruning_keeps_the_values_the_backups_found_at_the_successors(name):
    # A backup scores every vector at every successor b_ao of its node, sampled or not; with
    # the successors' witnesses a prune leaves the best of them at those of the best action,
    # so the next backup of the node finds no less there (nearly all are never sampled).
    from uascma.pomdp.sarsop.backup import _IMPROVEMENT_TOLERANCE, first_best
    from uascma.pomdp.sarsop.prune import prune_alpha_vectors

    model, lower, tree, scale = _numpy_search(read_benchmark(name), 30)
    best = [first_best(node.q_lower, _IMPROVEMENT_TOLERANCE * scale) for node in tree.nodes
            if node.expanded]
    before = lower.size
    assert prune_alpha_vectors(lower, tree, _IMPROVEMENT_TOLERANCE * scale, successors=True) > 0
    assert lower.size < before  # it still prunes
    expanded = [node for node in tree.nodes if node.expanded]
    _assert_successors_keep_their_values(
        model, lower.vectors, [node.dense(model.n_states) for node in expanded],
        [_best_action_only(node.child_lower, a) for node, a in zip(expanded, best, strict=True)],
        scale)


def test_vector_ids_follow_the_vectors_through_adds_and_keeps():
    from uascma.pomdp.sarsop.bounds import AlphaVectorSet

    vectors = AlphaVectorSet(np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([0, 1]))
    assert vectors.add(np.array([2.0, 2.0]), 0, np.array([0]))  # dominates both: they go
    assert vectors.ids.tolist() == [2]
    assert vectors.add(np.array([3.0, -1.0]), 1, np.array([1]))
    assert not vectors.add(np.array([1.0, 1.0]), 0, np.array([0]))  # dominated: refused, no id used
    assert vectors.add(np.array([-1.0, 3.0]), 1, np.array([1]))
    assert vectors.ids.tolist() == [2, 3, 4]
    vectors.keep(np.array([0, 2]))
    assert vectors.ids.tolist() == [2, 4]
    assert vectors.vectors.tolist() == [[2.0, 2.0], [-1.0, 3.0]]


def test_compiled_pruning_keeps_the_values_the_backups_found_at_the_successors():
    # as the NumPy search's prune, on the compiled search's arrays
    from uascma.pomdp.beliefs import compile_pomdp
    from uascma.pomdp.blind import BlindLowerBound
    from uascma.pomdp.sarsop.backup import _IMPROVEMENT_TOLERANCE, first_best
    from uascma.pomdp.sarsop.engine import CompiledSearch

    model = compile_pomdp(read_benchmark("tiger-grid.pomdp"))
    init = BlindLowerBound().vectors(model)
    scale = float(np.ptp(model.rewards) / (1.0 - model.discount))
    search = CompiledSearch(model, init, np.arange(init.shape[0]),
                            np.full((init.shape[0], model.n_observations), -1),
                            FIBSolver().vectors(model),
                            scale=scale, epsilon=0.5, kappa=0.5, precision=1e-3,
                            improvement=_IMPROVEMENT_TOLERANCE, prune_growth=1e9,
                            max_depth=200, corner_stall_trials=None, skip_actions=True,
                            keep_successor_witnesses=True)
    search.search(deadline=None, max_trials=30, max_sweeps=1)
    before = search.n_alpha
    search.prune()
    vectors, _ = search.alpha_vectors()
    assert vectors.shape[0] < before
    n_ptr, n_idx, n_val, expanded, child_lower, q_lower = (search.tree[i]
                                                           for i in (0, 1, 2, 5, 9, 11))
    beliefs, found = [], []
    for node in np.flatnonzero(expanded[:search.n_beliefs]):
        belief = np.zeros(model.n_states)
        span = slice(n_ptr[node], n_ptr[node + 1])
        belief[n_idx[span]] = n_val[span]
        beliefs.append(belief)
        found.append(_best_action_only(
            child_lower[node], first_best(q_lower[node], _IMPROVEMENT_TOLERANCE * scale)))
    _assert_successors_keep_their_values(model, vectors, beliefs, found, scale)


def test_successor_witnesses_change_the_cache_key_only_when_on():
    default = SARSOPSolver().cache_key()
    assert "keep_successor_witnesses" not in default
    assert SARSOPSolver(keep_successor_witnesses=False).cache_key() == default
    on = SARSOPSolver(keep_successor_witnesses=True).cache_key()
    assert on["keep_successor_witnesses"] is True


def test_descent_backups_are_in_the_cache_key_and_the_old_search_keeps_the_old_key():
    assert SARSOPSolver().cache_key()["descent_backups"] is True
    assert "descent_backups" not in SARSOPSolver(descent_backups=False).cache_key()


def test_the_timeout_clock_is_in_the_cache_key_only_when_it_counts_cpu_time():
    assert "timeout_clock" not in SARSOPSolver().cache_key()
    assert SARSOPSolver(timeout_clock="wall").cache_key() == SARSOPSolver().cache_key()
    assert SARSOPSolver(timeout_clock="cpu").cache_key()["timeout_clock"] == "cpu"
    with pytest.raises(SolverSettingsError, match="timeout_clock"):
        SARSOPSolver(timeout_clock="monotonic")


@pytest.mark.parametrize("compiled", [False, True])
def test_a_cpu_time_limit_stops_the_search_with_valid_bounds(compiled):
    pomdp = read_benchmark("tiger-grid.pomdp")
    _, info = SARSOPSolver(timeout=0.5, timeout_clock="cpu", compiled=compiled,
                           precision=1e-9).solve_info(pomdp)
    assert info.stopped_by == "timeout" and info.lower <= info.upper


def test_successor_witnesses_are_the_same_search_in_both_engines_on_a_benchmark():
    pomdp = read_benchmark("tiger-grid.pomdp")
    a = SARSOPSolver(max_trials=12, compiled=False, keep_successor_witnesses=True,
                     prune_growth=0.0).solve_info(pomdp)[1]
    b = SARSOPSolver(max_trials=12, compiled=True, keep_successor_witnesses=True,
                     prune_growth=0.0).solve_info(pomdp)[1]
    _same_search(a, b)
    pruned = {"max_trials": 12, "compiled": False, "prune_growth": 0.0, "closed_policy": False}
    assert SARSOPSolver(**pruned, keep_successor_witnesses=True).solve_info(pomdp)[1]\
        .alpha_vectors > SARSOPSolver(**pruned).solve_info(pomdp)[1].alpha_vectors


def _plans_of_a_search(pomdp, trials, compiled):
    """The closed set's vectors, actions, ids and successors after ``trials`` trials and the
    final prune, from either engine's own search (as the solver runs it)."""
    from uascma.pomdp.beliefs import compile_pomdp
    from uascma.pomdp.blind import BlindLowerBound
    from uascma.pomdp.sarsop.backup import _IMPROVEMENT_TOLERANCE
    from uascma.pomdp.sarsop.engine import CompiledSearch
    from uascma.pomdp.sarsop.prune import prune_alpha_vectors

    if not compiled:
        model, lower, tree, scale = _numpy_search(pomdp, trials)
        prune_alpha_vectors(lower, tree, _IMPROVEMENT_TOLERANCE * scale)
        return model, lower.plans(), lower.vectors
    model = compile_pomdp(pomdp)
    init = BlindLowerBound().vectors(model)
    n = init.shape[0]
    scale = float(np.ptp(model.rewards) / (1.0 - model.discount))
    search = CompiledSearch(model, init, np.arange(n),
                            np.repeat(np.arange(n)[:, None], model.n_observations, axis=1),
                            FIBSolver().vectors(model), scale=scale, epsilon=0.5, kappa=0.5,
                            precision=1e-9, improvement=_IMPROVEMENT_TOLERANCE,
                            prune_growth=0.1, max_depth=200, corner_stall_trials=None,
                            skip_actions=True)
    search.search(deadline=None, max_trials=trials, max_sweeps=1)
    search.prune()
    return model, search.plans(), search.alpha_vectors()[0]


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("name", ["aloha.10.POMDP", "4x3.95.POMDP"])
def test_the_closed_set_holds_every_plan_it_starts(name, compiled):
    # Each vector of the closed set is its plan's value: alpha = R_a + gamma T_a sum_o
    # O_ao alpha_{succ(o)}, recomputed from the model's dense arrays, with every successor in
    # the set (a blind vector is its own successor: equality up to its round-off margin).
    pomdp = read_benchmark(name)
    _, (vectors, actions, ids, succ), kept = _plans_of_a_search(pomdp, 30, compiled)
    t, o, r = pomdp.dense_transitions(), pomdp.dense_observations(), np.asarray(pomdp.rewards)
    scale = float(np.ptp(r) / (1.0 - pomdp.discount))
    assert np.all(np.diff(ids) > 0) and np.all(np.isin(succ, ids))
    assert vectors.shape[0] > kept.shape[0]  # the pruned set alone is not closed here
    assert {tuple(v) for v in kept} <= {tuple(v) for v in vectors}
    row = {int(i): k for k, i in enumerate(ids)}
    for alpha, a, successors in zip(vectors, actions, succ, strict=True):
        future = sum(o[a, :, ob] * vectors[row[int(j)]] for ob, j in enumerate(successors))
        plan = r[:, a] + pomdp.discount * t[a] @ future
        assert np.all(alpha <= plan + 1e-9 * scale)
        assert np.all(alpha >= plan - 1e-6 * scale)


def test_both_engines_return_the_same_closed_policy():
    pomdp = read_benchmark("aloha.10.POMDP")
    a, b = (SARSOPSolver(max_trials=20, compiled=c).solve(pomdp) for c in (False, True))
    np.testing.assert_array_equal(a.alpha_actions, b.alpha_actions)
    np.testing.assert_allclose(a.alphas, b.alphas, rtol=0, atol=1e-9)


def test_the_closed_policy_earns_its_lower_bound_where_the_pruned_set_does_not():
    # aloha.10: after a few trials the pruned set claims 530.6 at b0 but its greedy policy
    # repeats one poor action (about 184); the closed set's greedy policy earns the bound.
    # Simulated returns: 300 episodes of 6000 steps, whose truncation can cost at most
    # gamma^6000 max R / (1 - gamma) (22 here); the bar is 3 standard errors below that.
    pomdp = read_benchmark("aloha.10.POMDP")
    horizon = 6000
    tail = pomdp.discount ** horizon * float(np.max(pomdp.rewards)) / (1.0 - pomdp.discount)
    for closed, earns in ((True, True), (False, False)):
        policy, info = SARSOPSolver(max_trials=3, closed_policy=closed).solve_info(pomdp)
        estimate = simulate_policy(pomdp, policy, 300, horizon, seed=1)
        reaches = estimate.mean + 3 * estimate.standard_error + tail >= info.lower
        assert reaches is earns, (closed, estimate, info.lower)


def test_the_closed_policy_is_in_the_cache_key_and_the_pruned_set_keeps_the_old_key():
    # a policy cached before the closed set existed was the pruned set: found under its key
    assert SARSOPSolver().cache_key()["closed_policy"] is True
    assert "closed_policy" not in SARSOPSolver(closed_policy=False).cache_key()
