"""A kernel compiled both serial and parallel keeps two cache entries: after a process has
cached the parallel variant, a later process's serial call runs no OpenMP threads (which would
make a campaign's later ``fork()`` of its workers abort).

numba keys its disk cache by function, not by compile options; the parallel variants are
compiled from a renamed twin (:func:`uascma.jitcache.cache_twin`).
"""

from __future__ import annotations

import os
import subprocess
import sys

from uascma.jitcache import cache_twin

SCRIPT = """
import sys
import numba
import numpy as np
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import make_policy
from uascma.pomdp.updater import PARALLEL_ROWS, CompiledUpdater
from uascma.tmat.simulator import PARALLEL_RUNS, TransitionMatrixSimulator

n = PARALLEL_RUNS if sys.argv[1] == "parallel" else 50
pomdp = build_cma_pomdp(load_model_config(), p_obs=0.9, battery="G")
TransitionMatrixSimulator(pomdp).simulate(make_policy("map-mdp", p_obs=0.9, battery="G"),
                                          runs=n, steps=2, seed=0)
rows = PARALLEL_ROWS if sys.argv[1] == "parallel" else 50
updater = CompiledUpdater(pomdp.dense_transitions(), pomdp.dense_observations())
beliefs = np.tile(pomdp.initial_belief, (rows, 1))
updater.update_rows(beliefs, np.arange(rows), np.zeros(rows, dtype=np.int64),
                    np.zeros(rows, dtype=np.int64))
try:
    print("threads:", numba.threading_layer())
except ValueError:
    print("threads: none")
"""


def test_a_serial_call_after_a_cached_parallel_one_runs_no_threads(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))

    def run(mode: str) -> str:
        out = subprocess.run([sys.executable, "-c", SCRIPT, mode], env=env, capture_output=True,
                             text=True, timeout=1800)
        assert out.returncode == 0, out.stderr[-3000:]
        return out.stdout.strip().splitlines()[-1]

    assert run("parallel") != "threads: none"  # the parallel kernels ran (and were cached)
    assert run("serial") == "threads: none"


def test_a_cache_twin_is_the_same_function_under_another_name():
    def scaled(x, k=2, *, offset=0):
        """Doc."""
        return k * x + offset

    twin = cache_twin(scaled, "_twin")
    assert twin.__qualname__ == scaled.__qualname__ + "_twin" and twin.__name__ == "scaled_twin"
    assert twin.__doc__ == "Doc." and twin.__module__ == scaled.__module__
    assert twin(3) == scaled(3) == 6 and twin(3, 3, offset=1) == 10
