"""The sparse compiled policy simulator against the dense one, on the same policies.

For each model (vendored in ``tests/data``): a SARSOP policy (``timeout`` s, precision 1e-3),
then :func:`uascma.pomdp.evaluation.simulate_policy` (dense ``(N, S, S)`` arrays, batched
NumPy) and :func:`uascma.pomdp.evaluation.simulate_sparse` (sparse beliefs, the memo of the
actions, compiled, every core) over the same number of episodes and the same horizon, timed in
this process, one after the other. The table gives both estimates (they are independent:
another generator each, so they agree within their standard errors, not to the bit), both
wall times and the ratio. The dense simulator's episodes are batched so that its ``(N, S, S)``
array stays under 256 MiB. A warm-up call compiles (or loads) the sparse kernel first.

Usage::

    .venv/bin/python benchmarks/bench_simulate.py [--episodes 2000] [--horizon 200]
        [--timeout 5] [--models tiger.pomdp 4x3.95.POMDP ...]
    .venv/bin/python benchmarks/bench_simulate.py --quick   # two small models, 200 episodes
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.evaluation import PolicyEstimate, simulate_policy, simulate_sparse
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.toy_models import tiger_pomdp

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
MODELS = ("tiger.pomdp", "4x3.95.POMDP", "tiger-grid.pomdp", "RockSample_4_4.pomdp",
          "mit.POMDP.gz", "RockSample_5_7.pomdp.gz")
QUICK_MODELS = ("tiger.pomdp", "4x3.95.POMDP")
#: the dense simulator's batch: its ``(N, S, S)`` array at most this many bytes
DENSE_MEMORY = 256 * 2**20


def dense(pomdp: TabularPOMDP, policy, episodes: int, horizon: int) -> PolicyEstimate:
    """:func:`simulate_policy` in batches that fit :data:`DENSE_MEMORY`, pooled."""
    batch = max(2, min(episodes, DENSE_MEMORY // (8 * pomdp.n_states ** 2)))
    total = squares = 0.0
    done = index = 0
    while done < episodes:
        n = max(2, min(batch, episodes - done))
        e = simulate_policy(pomdp, policy, n, horizon, seed=index)
        total += n * e.mean
        squares += (n - 1) * e.standard_error ** 2 * n + n * e.mean ** 2
        done += n
        index += 1
    mean = total / done
    variance = max(0.0, (squares - done * mean ** 2) / (done - 1))
    return PolicyEstimate(mean, math.sqrt(variance / done), done, horizon)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--horizon", type=int, default=200)
    parser.add_argument("--timeout", type=float, default=5.0,
                        help="SARSOP's limit per policy, seconds (CPU time)")
    parser.add_argument("--models", nargs="+", default=None, help="files of tests/data")
    parser.add_argument("--quick", action="store_true", help="two small models, 200 episodes")
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes, args.horizon, args.timeout = 200, 60, 1.0
    if args.episodes < 2 or args.horizon < 1 or not args.timeout > 0:
        parser.error("--episodes must be >= 2, --horizon >= 1 and --timeout > 0")
    models = args.models or (QUICK_MODELS if args.quick else MODELS)
    for name in models:
        if not (DATA / name).is_file():
            print(f"bench_simulate: error: no model {name} in {DATA}", file=sys.stderr)
            return 2
    print(f"command: {' '.join(sys.argv)}")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"Python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs; "
          f"{args.episodes} episodes of {args.horizon} steps per simulator")
    warm = tiger_pomdp()
    simulate_sparse(warm, SARSOPSolver(max_trials=2).solve(warm), 2, 2)  # compile or load
    print()
    print("| model | states | vectors | dense: mean ± se | dense s | sparse: mean ± se | "
          "sparse s | dense / sparse |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name in models:
        pomdp = read_pomdp(DATA / name)
        policy = SARSOPSolver(precision=1e-3, timeout=args.timeout,
                              timeout_clock="cpu").solve(pomdp)
        start = time.perf_counter()
        d = dense(pomdp, policy, args.episodes, args.horizon)
        t_dense = time.perf_counter() - start
        start = time.perf_counter()
        s = simulate_sparse(pomdp, policy, args.episodes, args.horizon, seed=0)
        t_sparse = time.perf_counter() - start
        print(f"| {name} | {pomdp.n_states} | {policy.n_vectors} | {d.mean:.4f} ± "
              f"{d.standard_error:.4f} | {t_dense:.2f} | {s.mean:.4f} ± {s.standard_error:.4f} "
              f"| {t_sparse:.2f} | {t_dense / max(t_sparse, 1e-9):.1f}x |", flush=True)
    print()
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
