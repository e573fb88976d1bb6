"""Speed of the transition-matrix simulator against a one-run-at-a-time loop, in the same run.

    python benchmarks/bench_tmat.py [--runs 60000] [--steps 100] [--loop-runs 300]

Prints the wall time of ``runs`` x ``steps`` MAP-MDP runs with full belief updates (5000 runs per
battery health and P_o in {1.0, 0.9, 0.8, 0.6}, as the paper's 60 000 runs), the same runs
through the simulator's previous implementation (the array path, all runs advanced together step
by step; checked equal bit for bit) with the ratio and the CPU times, and through a
straightforward loop (one run at a time, NumPy belief update per step; timed on ``loop-runs``
runs per cell and scaled), and the ratio. The vectorised simulator's compile time is excluded by
a warm-up call.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import END_STATES, STATE_INDEX
from uascma.policies import make_policy
from uascma.pomdp.updater import DiscreteUpdater
from uascma.tmat import TransitionMatrixSimulator
from uascma.tmat.simulator import run_keys

ENDS = [STATE_INDEX[n] for n in END_STATES]


def loop_simulation(pomdp, mdp_actions, runs, steps, seed):
    """The straightforward baseline: one run at a time, one step at a time."""
    rng = np.random.default_rng(seed)
    t, o = pomdp.dense_transitions(), pomdp.dense_observations()
    updater = DiscreteUpdater(t, o)
    rewards = pomdp.rewards
    total = 0.0
    for _ in range(runs):
        s = int(rng.choice(len(pomdp.initial_belief), p=pomdp.initial_belief))
        b = pomdp.initial_belief.copy()
        for _step in range(steps):
            a = int(mdp_actions[int(np.argmax(b))])
            total += rewards[s, a]
            s = int(rng.choice(t.shape[1], p=t[a, s]))
            z = int(rng.choice(o.shape[2], p=o[a, s]))
            b = updater.update(b, a, z)
            if s in ENDS:
                break
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60_000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--loop-runs", type=int, default=300, help="baseline runs per cell")
    args = parser.parse_args()

    cells = [(p, bh) for bh in "GMP" for p in (1.0, 0.9, 0.8, 0.6)]
    per_cell = args.runs // len(cells)
    models = {cell: build_cma_pomdp(p_obs=cell[0], battery=cell[1]) for cell in cells}
    policy = make_policy("map-mdp", p_obs=0.9, battery="G")

    warm = TransitionMatrixSimulator(models[cells[0]])
    warm.simulate(policy, runs=50, steps=5, seed=0)  # compile the kernels

    sims = {cell: TransitionMatrixSimulator(models[cell]) for cell in cells}
    key = run_keys(1)
    ids = np.arange(per_cell)
    sims[cells[0]]._simulate_arrays(policy, ids[:50], 5, key)  # compile the array path's kernels

    start, cpu = time.perf_counter(), time.process_time()
    fast_runs = {cell: sims[cell].simulate(policy, runs=per_cell, steps=args.steps, seed=1)
                 for cell in cells}
    fast, fast_cpu = time.perf_counter() - start, time.process_time() - cpu

    # the previous implementation (all runs advanced together step by step, the batch belief
    # kernel): the same results, bit for bit
    start, cpu = time.perf_counter(), time.process_time()
    array_runs = {cell: sims[cell]._simulate_arrays(policy, ids, args.steps, key)
                  for cell in cells}
    arrays, arrays_cpu = time.perf_counter() - start, time.process_time() - cpu
    for cell in cells:
        for name, column in fast_runs[cell].columns().items():
            assert np.array_equal(column, array_runs[cell].columns()[name]), (cell, name)
        assert fast_runs[cell].belief_fallbacks == array_runs[cell].belief_fallbacks

    start = time.perf_counter()
    for cell in cells:
        loop_simulation(models[cell], policy.mdp_policy.actions, args.loop_runs, args.steps, 1)
    loop = (time.perf_counter() - start) * per_cell / args.loop_runs

    total = per_cell * len(cells)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"map-mdp, {total} runs x {args.steps} steps, full belief updates")
    print(f"  compiled run loop         {fast:8.2f} s   ({fast / total * 1e6:.1f} us per run; "
          f"CPU {fast_cpu:.2f} s)")
    print(f"  previous array path       {arrays:8.2f} s   (CPU {arrays_cpu:.2f} s; identical "
          f"results)")
    print(f"  run loop vs array path    {arrays / fast:8.2f} x   "
          f"(CPU {arrays_cpu / fast_cpu:.2f} x)")
    print(f"  one-run-at-a-time loop    {loop:8.2f} s   (timed on {args.loop_runs} runs per cell,"
          f" scaled)")
    print(f"  speed-up                  {loop / fast:8.1f} x")


if __name__ == "__main__":
    main()
