"""SARSOP on the CMA's 12 paper cells with and without the trials' descent backups.

For each cell (P_o 1.0, 0.9, 0.8, 0.6; battery G, M, P): the bounds at ``b0``, the wall time to
the precision (1e-3, at most 60 s) and the backups, for ``SARSOPSolver(descent_backups=False)``
(the search the CMA's policies are solved with, ``uascma.policies.build.CMA_DESCENT_BACKUPS``)
and ``descent_backups=True`` (the default elsewhere), both returning the pruned set as the CMA's
policies do. One solve per setting, one after the other, after a warm-up solve that loads the
kernels.

Usage::

    .venv/bin/python benchmarks/bench_sarsop_descent.py [--timeout 60]
"""

from __future__ import annotations

import argparse
import os
import time

from uascma.model.pomdp import build_cma_pomdp
from uascma.pomdp.sarsop import SARSOPSolver

CELLS = [(p, b) for p in (1.0, 0.9, 0.8, 0.6) for b in "GMP"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}")
    SARSOPSolver(max_trials=3).solve_info(build_cma_pomdp(p_obs=0.8, battery="G"))  # warm-up
    print("| P_o | battery | without: lower / upper, s, backups | with: lower / upper, s, "
          "backups |")
    print("|---:|---|---|---|")
    for p_obs, battery in CELLS:
        model = build_cma_pomdp(p_obs=p_obs, battery=battery)
        cells = []
        for descent in (False, True):
            start = time.perf_counter()
            _, info = SARSOPSolver(precision=1e-3, timeout=args.timeout, closed_policy=False,
                                   descent_backups=descent).solve_info(model)
            cells.append(f"{info.lower:.5f} / {info.upper:.5f}, "
                         f"{time.perf_counter() - start:.2f} s, {info.backups}")
        print(f"| {p_obs:g} | {battery} | {cells[0]} | {cells[1]} |", flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
