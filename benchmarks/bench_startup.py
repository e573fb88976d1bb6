"""Whole-process time of the commands a user types, against ``python -c pass`` in the same run.

    python benchmarks/bench_startup.py [--repeat 7] [--fly] [--tmat] [--cmd "model info --json"]

Each command runs ``--repeat`` times as a fresh process (``uascma`` beside this interpreter, or
``python -m uascma.cli``), interleaved with the baseline so that load changes hit both; it
prints the median, min and max wall time and the median minus the baseline's. ``--fly`` adds
``uascma fly --battery G --seed 1 --json`` (warm: run it once first so that the compiled kernels
and the mission cache exist) and the same flight with numba's JIT (``UASCMA_AOT=0``, the path
before the compiled kernels, same run); ``--tmat`` adds the 60 000 x 100 map-mdp ``tmat run`` of
the paper's design. Also prints the load average before and after. Targets: ``--help``
under 0.3 s, ``model info`` under 0.8 s, warm ``fly`` under 1.0 s, the ``tmat run`` under 2.5 s.
``--baseline-src DIR`` adds the same commands of another version of the package, same run.
``--floor`` adds the least a process that flies can take: import NumPy and numba and make the
first call of one cached kernel (numba's one-time initialisation; it imports scipy.linalg).
Each row also gives the median CPU time (user + system) of the runs, the fair figure when other
jobs share the machine.
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

FLY = "fly --battery G --seed 1 --json"
TMAT = "tmat run --policy map-mdp --p-obs 0.8 --battery G --runs 60000 --steps 100 --json"


def uascma_command() -> list[str]:
    """The ``uascma`` console script of this interpreter's environment, else ``-m uascma.cli``."""
    script = Path(sys.executable).with_name("uascma")
    return [str(script)] if script.exists() else [sys.executable, "-m", "uascma.cli"]


FLOOR = ("import numpy as np; from uascma.hifi.vehicle import kernels as K; "
         "K.linear_filter_run(np.eye(1), np.eye(1), np.ones(1), np.zeros(1), np.zeros((2, 1)), "
         "np.empty(2))")


def wall(cmd: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one run of ``cmd``; its output is discarded, a failure raises."""
    before = os.times()
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    elapsed = time.perf_counter() - start
    after = os.times()
    cpu = (after.children_user - before.children_user
           + after.children_system - before.children_system)
    return elapsed, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--fly", action="store_true", help=f"also time 'uascma {FLY}'")
    parser.add_argument("--tmat", action="store_true", help=f"also time 'uascma {TMAT}'")
    parser.add_argument("--cmd", action="append", default=[], metavar="ARGS",
                        help="another uascma command line to time (repeatable)")
    parser.add_argument("--baseline-src", metavar="DIR", type=Path,
                        help="also time --help and model info of the uascma package in DIR "
                             "(e.g. an older checkout's src/, by 'git archive REV src'), "
                             "PYTHONPATH=DIR python -m uascma.cli, in the same run")
    parser.add_argument("--floor", action="store_true",
                        help="also time NumPy + numba + the first call of one cached kernel")
    args = parser.parse_args()

    base = uascma_command()
    commands = {"python -c pass": [sys.executable, "-c", "pass"]}
    if args.floor:
        commands["floor: numpy + numba + one cached kernel's first call"] = [
            sys.executable, "-c", FLOOR]
    for line in ["--help", "model info", *([FLY] if args.fly else []),
                 *([TMAT] if args.tmat else []), *args.cmd]:
        commands[f"uascma {line}"] = base + shlex.split(line)
    if args.fly:  # the same flight with numba's JIT instead of the compiled kernels (uascma.aot)
        commands[f"UASCMA_AOT=0 uascma {FLY}"] = ["env", "UASCMA_AOT=0", *base, *shlex.split(FLY)]
    if args.baseline_src is not None:
        old = ["env", f"PYTHONPATH={args.baseline_src.resolve()}", sys.executable, "-m",
               "uascma.cli"]
        for line in ("--help", "model info", *([FLY] if args.fly else [])):
            commands[f"baseline {line}"] = old + shlex.split(line)
    for cmd in commands.values():  # warm the OS file cache and the .pyc files
        wall(cmd)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    times: dict[str, list[float]] = {name: [] for name in commands}
    cpus: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(args.repeat):
        for name, cmd in commands.items():
            w, c = wall(cmd)
            times[name].append(w)
            cpus[name].append(c)
    baseline = statistics.median(times["python -c pass"])
    print(f"{'command':<72}{'median':>8}{'min':>8}{'max':>8}{'- base':>8}{'cpu':>8}"
          f"  (s, {args.repeat} runs)")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<72}{med:8.3f}{min(ts):8.3f}{max(ts):8.3f}{med - baseline:8.3f}"
              f"{statistics.median(cpus[name]):8.3f}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
