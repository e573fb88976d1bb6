"""SARSOP on a long horizon (machine.POMDP, discount 0.999) and the compiled FIB's sums.

machine.POMDP's trials are 630 to 706 steps deep. Without the descent backups its lower bound
climbs from the blind policy's 37.5 through 128.79 (one trial) to about 390 in 40 trials; a
benchmark run once reported it flat at 128.79 (the one-trial state) at 10 s and 30 s. With
them (the default) it climbs as APPL's ``pomdpsol`` does, about 248 in four trials. These tests
pin the climb to a count of trials, with no clock. The compiled FIB initialiser (4.5 s of a
10 s solve on this model: about 23 000 sweeps at discount 0.999, 2.9 s since it lists its
non-zero weights once) must still sum term for term as the plain loop over ``T`` and ``O``, so
that every solve it starts (the CMA policies among them) is the same bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchfiles import read_benchmark
from uascma.pomdp.beliefs import compile_pomdp
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.sarsop import compiled as k
from uascma.pomdp.sarsop.engine import stacked_transitions
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu


def test_machine_lower_bound_climbs_past_the_one_trial_state():
    pomdp = read_benchmark("machine.POMDP")
    old = {"closed_policy": False, "descent_backups": False}
    _, one = SARSOPSolver(max_trials=1, **old).solve_info(pomdp)
    _, four = SARSOPSolver(max_trials=4, **old).solve_info(pomdp)
    # the figure a benchmark once showed as a stall is the state after one trial
    assert one.lower == pytest.approx(128.7894, abs=1e-3)
    assert one.iterations == 1
    # measured 177.90 after four trials (131.55, 134.54 after two and three)
    assert four.iterations == 4
    assert four.lower > 170.0
    assert four.lower <= four.upper
    # the upper bound is FIB's and the sawtooth's: below the QMDP-like start (645.98)
    assert four.upper < 645.98


#: APPL's ``pomdpsol`` (AdaCompNUS/sarsop, built from source; precision 1e-3) on
#: machine.POMDP: its progress table at the end of trials 2 and 4, ``(backups, lower bound)``
APPL_TRIALS = {2: (2649, 176.633), 4: (5431, 248.928)}


def test_descent_backups_make_appl_s_trials_on_machine():
    """``pomdpsol`` backs up every node of a trial on the way down as well as on the way back:
    with the descent backups ours does the same count of backups per trial, and its lower bound
    climbs as fast; without them the trials after the first barely move it."""
    pomdp = read_benchmark("machine.POMDP")
    for trials, (backups, lower) in APPL_TRIALS.items():
        _, info = SARSOPSolver(max_trials=trials, closed_policy=False).solve_info(pomdp)
        assert info.iterations == trials
        assert info.backups == backups
        assert info.lower == pytest.approx(lower, rel=0.01)
    _, old = SARSOPSolver(max_trials=4, closed_policy=False,
                          descent_backups=False).solve_info(pomdp)
    assert old.lower < 0.75 * APPL_TRIALS[4][1]


def _fib_plain(t_ptr, t_idx, t_val, obs, rewards, gamma, tolerance):
    """The FIB sweep as a plain loop over T's rows and every observation (the compiled
    kernel's arithmetic before it listed its weights): the reference, in Python."""
    n_s, n_a = rewards.shape
    n_o = obs.shape[2]
    value = rewards.max(axis=1).astype(float)
    q = np.empty((n_a, n_s))
    while True:
        for a in range(n_a):
            for s in range(n_s):
                row = a * n_s + s
                v = 0.0
                for j in range(t_ptr[row], t_ptr[row + 1]):
                    v += t_val[j] * value[t_idx[j]]
                q[a, s] = rewards[s, a] + gamma * v
        residual = 0.0
        for s in range(n_s):
            nv = q[0, s]
            for a in range(1, n_a):
                nv = max(nv, q[a, s])
            residual = max(residual, abs(nv - value[s]))
            value[s] = nv
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance:
            break
    qmdp = q + margin
    q = qmdp.copy()
    new_q = np.empty_like(q)
    while True:
        for a in range(n_a):
            for s in range(n_s):
                row = a * n_s + s
                inner = [[0.0] * n_a for _ in range(n_o)]
                seen = [False] * n_o
                for j in range(t_ptr[row], t_ptr[row + 1]):
                    sp = t_idx[j]
                    for o in range(n_o):
                        w = t_val[j] * obs[a, sp, o]
                        if w != 0.0:
                            seen[o] = True
                            for b in range(n_a):
                                inner[o][b] += w * q[b, sp]
                total = 0.0
                for o in range(n_o):
                    if seen[o]:
                        total += max(inner[o])
                new_q[a, s] = rewards[s, a] + gamma * total
        residual = float(np.max(np.abs(new_q - q)))
        q[:, :] = new_q
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance:
            break
    return np.minimum(q + margin, qmdp)


@pytest.mark.parametrize("which", ["tiger", "random-5", "random-7", "paint.95.POMDP"])
def test_compiled_fib_sums_term_for_term_as_the_plain_loop(which):
    if which == "tiger":
        pomdp = tiger_pomdp()
    elif which.startswith("random"):
        seed = int(which.split("-")[1])
        pomdp = random_pomdp(np.random.default_rng(seed), n_states=6, n_actions=3,
                              n_observations=4, discount=0.95)
    else:
        pomdp = read_benchmark(which)
    model = compile_pomdp(pomdp)
    args = (*stacked_transitions(model), np.ascontiguousarray(model.observations),
            np.ascontiguousarray(model.rewards), model.discount)
    got = k.fib_vectors(*args, 1e-6, -1)
    expected = _fib_plain(*args, 1e-6)
    assert np.array_equal(got, expected)  # bit for bit, not to a tolerance
