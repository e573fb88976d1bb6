"""SARSOP speed against the C++ APPL ``pomdpsol`` reference figures measured on this machine.

Two measurements, each with its target:

- time to reach the C++ solver's final gap on Tiger, 4x3.95 and RockSample_4_4 (target: at
  most 2x the C++ time);
- the gap after ``--timeout`` seconds (default 60) on tiger-grid, Hallway, Hallway2 and
  RockSample_5_5 (target: no wider than the C++ gap at 60 s), and for comparison (no target)
  on TagAvoid, RockSample_5_7 and RockSample_7_8.

The reference figures are the C++ solver's, measured on this machine;
they are not re-measured here. Times include compiling the model and the FIB/blind
initialisation, as ``pomdpsol``'s do; a warm-up solve first loads the numba kernel from its
cache so that JIT loading is not charged to the first model.

Usage::

    .venv/bin/python benchmarks/bench_sarsop.py [--timeout 60] [--numpy] [--only NAME ...]
    .venv/bin/python benchmarks/bench_sarsop.py --export        # P_o 1.0 and 0.6, P
    .venv/bin/python benchmarks/bench_sarsop.py --export --marks-precision 1e-4  # run to 120 s
    .venv/bin/python benchmarks/bench_sarsop.py --export-all --timeout 20  # every export
    .venv/bin/python benchmarks/bench_sarsop.py --random-models 60 [--numpy]  # no solve hangs

"numba" is the compiled search (:mod:`uascma.pomdp.sarsop.compiled`), "numpy" the NumPy
path; ``--numpy`` also runs the NumPy path on every model, in the same process. ``--cma``
adds the CMA POMDP (``uascma.model.pomdp.build_cma_pomdp``, battery G) at every P_o of the
paper: time to gap 1e-3 within the timeout, against the guide figures for the C++
solver on a CMA-like 112-state model (not the same file: that comparison needs ``pomdpsol`` on
our exported files).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.toy_models import tiger_pomdp

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = Path(os.environ.get("UASCMA_SHARED", REPO.parent / "shared")) / "benchmarks" / "pomdp"

#: C++ pomdpsol on this machine: (seconds, lower, upper) for the time-to-gap models.
CPP_TIME_TO_GAP = {
    "Tiger.pomdp": (0.01, 19.3711, 19.3721),
    "4x3.95.POMDP": (0.79, None, None),
    "RockSample_4_4.pomdp": (0.30, 17.9245, 17.9245),
}
#: C++ pomdpsol after 60 s, this machine: (lower, upper).
CPP_AT_60S = {
    "tiger-grid.pomdp": (2.2528, 2.5318),
    "Hallway.pomdp": (0.9937, 1.2064),
    "Hallway2.pomdp": (0.3578, 0.9045),
    "RockSample_5_5.pomdp": (19.237, 20.437),
    "TagAvoid.pomdp": (-6.201, -1.942),
    "RockSample_5_7.pomdp": (24.383, 27.180),
    "RockSample_7_8.pomdp.gz": (20.352, 25.438),
}
#: The models of CPP_AT_60S with a speed target; the others are compared, no target.
GAP_TARGETS = {"tiger-grid.pomdp", "Hallway.pomdp", "Hallway2.pomdp", "RockSample_5_5.pomdp"}
#: C++ pomdpsol on a CMA-like 112-state model, discount 0.95 (a guide figure): P_o -> s.
CPP_CMA_GUIDE = {1.0: 0.01, 0.8: 1.1, 0.6: 22.0}

#: The gap pomdpsol stopped at (its default precision 1e-3; RockSample_4_4 closed exactly, so
#: we ask for the default precision there too).
TARGET_GAP = 1e-3


def _load(name: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_pomdp(BENCHMARKS / name)


def _kernels(with_numpy: bool) -> list[bool]:
    return [True, False] if with_numpy else [True]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="seconds for the gap-at-timeout models (C++ figures are at 60 s)")
    parser.add_argument("--numpy", action="store_true",
                        help="also run the pure-NumPy kernel")
    parser.add_argument("--only", nargs="*", default=None, help="model file names to run")
    parser.add_argument("--cma", action="store_true",
                        help="also solve the CMA POMDP at P_o = 1.0, 0.9, 0.8, 0.7, 0.6")
    parser.add_argument("--export", action="store_true",
                        help="only the exported CMA POMDPs (battery P): P_o 1.0 to "
                             "1e-3, P_o 0.6 bounds at 10, 30 and 120 s (--marks)")
    parser.add_argument("--marks", default="10,30,120", help="with --export: seconds")
    parser.add_argument("--marks-precision", type=float, default=1e-3,
                        help="with --export: the precision of the runs read at the marks "
                             "(below 1e-3, e.g. 1e-4, they run on to the last mark)")
    parser.add_argument("--no-baseline", action="store_true",
                        help="with --export: skip the same-process run with the previous "
                             "settings (PREVIOUS_SETTINGS)")
    parser.add_argument("--export-all", action="store_true",
                        help="every exported CMA POMDP, this solver against the previous "
                             "settings within --timeout s each (use e.g. --timeout 20)")
    parser.add_argument("--random-models", type=int, default=0, metavar="N",
                        help="only N random models (2-10 states): this solver against the "
                             "previous settings at equal trials (--trials), precision 1e-3")
    parser.add_argument("--trials", type=int, default=1500,
                        help="with --random-models: the trial budget of each solve")
    args = parser.parse_args(argv)
    if args.random_models:
        return _bench_random(args.random_models, args.trials, args.numpy)
    if args.export_all:
        return _bench_export_all(args.timeout)
    if args.export:
        return _bench_export([float(x) for x in args.marks.split(",")],
                             baseline=not args.no_baseline, precision=args.marks_precision)
    if not BENCHMARKS.is_dir():
        print(f"benchmark folder {BENCHMARKS} not found", file=sys.stderr)
        return 2
    SARSOPSolver(compiled=True).solve(tiger_pomdp())  # warm-up: load the kernels

    def wanted(name: str) -> bool:
        return args.only is None or name in args.only

    print("## time to reach the C++ gap (C++ figures measured on this machine)\n")
    print("| model | kernel | our time s | C++ time s | ratio | target <= 2x | lower | upper |"
          " gap |")
    print("|---|---|---:|---:|---:|---|---:|---:|---:|")
    for name, (cpp_time, _, _) in CPP_TIME_TO_GAP.items():
        if not wanted(name):
            continue
        pomdp = _load(name)
        for compiled in _kernels(args.numpy):
            solver = SARSOPSolver(precision=TARGET_GAP, timeout=args.timeout, compiled=compiled)
            _, info = solver.solve_info(pomdp)
            ratio = info.time_s / cpp_time
            met = "met" if info.stopped_by == "precision" and ratio <= 2.0 else "not met"
            print(f"| {name} | {'numba' if compiled else 'numpy'} | {info.time_s:.2f} | "
                  f"{cpp_time:.2f} | {ratio:.1f}x | {met} | {info.lower:.4f} | "
                  f"{info.upper:.4f} | {info.gap:.2g} |", flush=True)

    print(f"\n## gap after {args.timeout:g} s (C++ figures at 60 s, this machine)\n")
    print("| model | kernel | our lower | our upper | our gap | C++ gap | ratio | "
          "target <= 1x | trials | alphas | beliefs |")
    print("|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|")
    for name, (cpp_lower, cpp_upper) in CPP_AT_60S.items():
        if not wanted(name):
            continue
        pomdp = _load(name)
        cpp_gap = cpp_upper - cpp_lower
        for compiled in _kernels(args.numpy):
            solver = SARSOPSolver(precision=TARGET_GAP, timeout=args.timeout, compiled=compiled)
            _, info = solver.solve_info(pomdp)
            ratio = info.gap / cpp_gap
            met = ("met" if ratio <= 1.0 else "not met") if name in GAP_TARGETS else "(none)"
            print(f"| {name} | {'numba' if compiled else 'numpy'} | {info.lower:.4f} | "
                  f"{info.upper:.4f} | {info.gap:.4f} | {cpp_gap:.4f} | {ratio:.2f} | {met} | "
                  f"{info.iterations} | {info.alpha_vectors} | {info.beliefs} |", flush=True)
    if args.cma:
        _bench_cma(args.timeout, args.numpy)
    return 0


def _bench_cma(timeout: float, with_numpy: bool) -> None:
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    print(f"\n## CMA POMDP, time to gap {TARGET_GAP:g} (timeout {timeout:g} s; C++ guide "
          "figures for a CMA-like model, target <= 2x)\n")
    print("| P_o | kernel | our time s | stopped by | lower | upper | gap | C++ guide s | "
          "ratio | target | trials | alphas | beliefs |")
    print("|---:|---|---:|---|---:|---:|---:|---:|---:|---|---:|---:|---:|")
    config = load_model_config(None)
    for p_obs in (1.0, 0.9, 0.8, 0.7, 0.6):
        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery="G")
        for compiled in _kernels(with_numpy):
            solver = SARSOPSolver(precision=TARGET_GAP, timeout=timeout, compiled=compiled)
            _, info = solver.solve_info(pomdp)
            guide = CPP_CMA_GUIDE.get(p_obs)
            if guide is None:
                ratio, met = "", "(no figure)"
            else:
                ratio = f"{info.time_s / guide:.1f}x"
                met = ("met" if info.stopped_by == "precision" and info.time_s <= 2 * guide
                       else "not met")
            print(f"| {p_obs:.1f} | {'numba' if compiled else 'numpy'} | {info.time_s:.2f} | "
                  f"{info.stopped_by} | {info.lower:.5f} | {info.upper:.5f} | {info.gap:.2g} | "
                  f"{'' if guide is None else guide} | {ratio} | {met} | {info.iterations} | "
                  f"{info.alpha_vectors} | {info.beliefs} |", flush=True)


FIRST_SOLVE = """
import sys, time
start = time.perf_counter()
from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.sarsop import SARSOPSolver
pomdp = read_pomdp(sys.argv[1])
loaded = time.perf_counter()
_, info = SARSOPSolver(precision=1e-3, verbose=False).solve_info(pomdp)
print(loaded - start, info.time_s, info.gap)
"""


def _export(folder: Path, p_obs: float, battery: str) -> Path:
    """The file ``uascma export pomdp --p-obs P --battery B`` writes."""
    from uascma.model.pomdp import build_cma_pomdp, for_cassandra
    from uascma.pomdp.cassandra import write_pomdp

    path = folder / f"cma_p{p_obs:g}_{battery}.pomdp"
    write_pomdp(for_cassandra(build_cma_pomdp(p_obs=p_obs, battery=battery)), path)
    return path


def _pomdpsol(path: Path, precision: float, timeout: float) -> str:
    """The last lines ``pomdpsol`` prints on ``path`` (``$APPL_POMDPSOL``), or why not."""
    import subprocess
    import tempfile

    exe = os.environ.get("APPL_POMDPSOL")
    if not exe:
        return "skipped: APPL_POMDPSOL is not set (APPL's pomdpsol is not installable here)"
    with tempfile.TemporaryDirectory() as tmp:
        done = subprocess.run([exe, "--precision", f"{precision:g}", "--timeout",
                               f"{timeout:g}", "-o", str(Path(tmp) / "out.policy"), str(path)],
                              capture_output=True, text=True)
    return "\n    ".join((done.stdout + done.stderr).strip().splitlines()[-6:])


def _bounds_at(table: str, marks: list[float]) -> list[tuple[float, float, float, float]]:
    """(mark, time, lower, upper) of the last progress row at or before each mark."""
    rows = []
    for line in table.splitlines():
        cells = line.split()
        if len(cells) == 8 and cells[0].replace(".", "", 1).isdigit():
            rows.append((float(cells[0]), float(cells[3]), float(cells[4])))
    return [(m, *max((r for r in rows if r[0] <= m), default=(float("nan"),) * 3))
            for m in marks]


#: The solver as it was before the corner sweeps and point pruning, for the same-process baseline of
#: ``--export``: no periodic corner sweeps, no pruning of dominated sawtooth points, every
#: action's lower bound backed up.
PREVIOUS_SETTINGS = {"corner_period": None, "point_prune_growth": None, "skip_actions": False}


def _bounds_table(pomdp, marks: list[float], settings: dict, precision: float = 1e-3):
    """Solve to ``precision`` for ``max(marks)`` seconds; the bounds at each mark and info."""
    import io

    table = io.StringIO()
    _, info = SARSOPSolver(precision=precision, timeout=max(marks), verbose=True, stream=table,
                           **settings).solve_info(pomdp)
    return _bounds_at(table.getvalue(), marks), info


def _bench_export(marks: list[float], baseline: bool = True, precision: float = 1e-3) -> int:
    import subprocess
    import tempfile

    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    runs = [("this solver", {})] + ([("previous settings", PREVIOUS_SETTINGS)] if baseline
                                    else [])
    with tempfile.TemporaryDirectory() as tmp:
        p10, p06 = _export(Path(tmp), 1.0, "P"), _export(Path(tmp), 0.6, "P")
        pomdp = read_pomdp(p10)
        SARSOPSolver(precision=1e-3, verbose=False).solve_info(pomdp)  # load the kernels
        first = subprocess.run([sys.executable, "-c", FIRST_SOLVE, str(p10)], check=True,
                               capture_output=True, text=True).stdout.split()
        print("\n## exported CMA POMDP, P_o 1.0, battery P, to precision 1e-3\n")
        for label, settings in runs:
            times, cpus = [], []
            for _ in range(5):
                cpu = time.process_time()
                times.append(SARSOPSolver(precision=1e-3, verbose=False, **settings)
                             .solve_info(pomdp)[1].time_s)
                cpus.append(time.process_time() - cpu)
            times.sort()
            print(f"  {label + ', solve, kernels loaded (median of 5)':<52} {times[2]:.3f} s  "
                  f"[{times[0]:.3f}, {times[-1]:.3f}] wall, {sorted(cpus)[2]:.3f} s CPU")
        print(f"  first solve of a fresh process                       {float(first[1]):.3f} s  "
              f"(gap {float(first[2]):.2g}; numba loads its kernels; imports and reading "
              f"the file before it: {float(first[0]):.3f} s)")
        print(f"  pomdpsol: {_pomdpsol(p10, 1e-3, 60)}")
        pomdp = read_pomdp(p06)
        results = []
        for label, settings in runs:
            cpu = time.process_time()
            rows, info = _bounds_table(pomdp, marks, settings, precision)
            cpu = time.process_time() - cpu
            results.append(rows)
            print(f"\n## exported CMA POMDP, P_o 0.6, battery P, precision {precision:g}, timeout "
                  f"{max(marks):g} s, {label} (stopped by {info.stopped_by} at "
                  f"{info.time_s:.1f} s wall, {cpu:.1f} s CPU; load {os.getloadavg()[0]:.2f})\n")
            print("| at s | row at s | lower | upper | gap |\n|---:|---:|---:|---:|---:|")
            for mark, t, lower, upper in rows:
                print(f"| {mark:g} | {t:.2f} | {lower:.5f} | {upper:.5f} | "
                      f"{upper - lower:.5f} |")
            print(f"| end | {info.time_s:.2f} | {info.lower:.5f} | {info.upper:.5f} | "
                  f"{info.gap:.5f} |")
            print(f"  trials {info.iterations}, backups {info.backups}, alpha vectors "
                  f"{info.alpha_vectors}, sawtooth points {info.extra['sawtooth_points']}, "
                  f"beliefs {info.beliefs}, corner sweeps {info.extra['corner_sweeps']}")
        # the target is on one core: CPU seconds of this process, which the load of a shared
        # machine stretches less than the wall clock
        cpu = time.process_time()
        _, info = SARSOPSolver(precision=1e-3, timeout=10 * max(marks)).solve_info(pomdp)
        cpu = time.process_time() - cpu
        print(f"\n  this solver to precision 1e-3 (stopped by {info.stopped_by}): {cpu:.1f} s CPU "
              f"(process time), {info.time_s:.1f} s wall at load {os.getloadavg()[0]:.2f}; "
              f"bounds [{info.lower:.5f}, {info.upper:.5f}], gap {info.gap:.5f}")
        if baseline:
            print("\n  gap ratio, previous settings / this solver, at each mark: " + ", ".join(
                f"{new[0]:g} s {(old[3] - old[2]) / (new[3] - new[2]):.2f}x"
                for new, old in zip(results[0], results[1], strict=True)))
        print(f"\n  pomdpsol: {_pomdpsol(p06, precision, max(marks))}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


def _bench_export_all(timeout: float) -> int:
    """Every exported file (P_o 0.6-1.0, batteries G, M, P): this solver against the previous
    settings, precision 1e-3 within ``timeout`` s each; the two intervals must overlap."""
    import tempfile

    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print("| file | lower | upper | gap | s | previous lower | upper | gap | s | overlap |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    SARSOPSolver(precision=1e-3).solve(tiger_pomdp())  # load the kernels
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for p_obs in (0.6, 0.8, 0.9, 1.0):
            for battery in "GMP":
                pomdp = read_pomdp(_export(Path(tmp), p_obs, battery))
                new, old = (SARSOPSolver(precision=1e-3, timeout=timeout, **settings)
                            .solve_info(pomdp)[1] for settings in ({}, PREVIOUS_SETTINGS))
                overlap = new.lower <= old.upper + 1e-9 and old.lower <= new.upper + 1e-9
                bad += not overlap
                print(f"| P_o {p_obs:g} {battery} | {new.lower:.5f} | {new.upper:.5f} | "
                      f"{new.gap:.5f} | {new.time_s:.2f} | {old.lower:.5f} | {old.upper:.5f} | "
                      f"{old.gap:.5f} | {old.time_s:.2f} | {'yes' if overlap else 'NO'} |",
                      flush=True)
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 1 if bad else 0


def _random_shapes(n_models: int):
    """``(seed, n_states, n_actions, n_observations, discount)`` of the random models."""
    rng = np.random.default_rng(12345)
    for seed in range(n_models):
        yield (seed, int(rng.integers(2, 11)), int(rng.integers(2, 5)), int(rng.integers(2, 5)),
               float(rng.choice([0.8, 0.9, 0.95])))


def _bench_random(n_models: int, trials: int, with_numpy: bool) -> int:
    """Random models (:func:`uascma.pomdp.toy_models.random_pomdp`), precision 1e-3, a trial
    budget and a 60 s timeout per solve (the hunt for a solve that does not end):
    the models that stop on the budget, with the previous settings at the same trials.
    Counts at the end; exit 1 if an interval misses the other or a timeout is overrun."""
    from uascma.pomdp.toy_models import random_pomdp

    timeout = 60.0
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print("| seed | S, A, O, discount | kernel | lower | upper | gap | CPU s | previous gap | "
          "CPU s | gap ratio |")
    print("|---:|---|---|---:|---:|---:|---:|---:|---:|---:|")
    SARSOPSolver(precision=1e-3).solve(tiger_pomdp())  # load the kernels
    counts = {"models": 0, "precision": 0, "budget": 0, "worse": 0, "bad": 0}
    for seed, n_s, n_a, n_o, gamma in _random_shapes(n_models):
        pomdp = random_pomdp(np.random.default_rng(seed), n_states=n_s, n_actions=n_a,
                             n_observations=n_o, discount=gamma)
        for compiled in _kernels(with_numpy):
            counts["models"] += 1
            infos, cpus = [], []
            for settings in ({}, PREVIOUS_SETTINGS):
                cpu = time.process_time()
                infos.append(SARSOPSolver(precision=1e-3, timeout=timeout, max_trials=trials,
                                          compiled=compiled, **settings)
                             .solve_info(pomdp)[1])
                cpus.append(time.process_time() - cpu)
                if infos[0].stopped_by == "precision":
                    break
            new = infos[0]
            late = any(info.time_s > timeout + 1.0 for info in infos)
            if new.stopped_by == "precision" and not late:
                counts["precision"] += 1
                continue
            counts["budget"] += 1
            old = infos[-1]
            overlap = new.lower <= old.upper + 1e-9 and old.lower <= new.upper + 1e-9
            counts["bad"] += late or not overlap
            counts["worse"] += new.gap > old.gap
            print(f"| {seed} | {n_s}, {n_a}, {n_o}, {gamma:g} | "
                  f"{'numba' if compiled else 'numpy'} | {new.lower:.5f} | {new.upper:.5f} | "
                  f"{new.gap:.2e} | {cpus[0]:.2f} | {old.gap:.2e} | {cpus[-1]:.2f} | "
                  f"{old.gap / new.gap:.2f}x{'' if overlap else ' NO OVERLAP'}"
                  f"{' LATE' if late else ''} |", flush=True)
    print(f"\n{counts['models']} solves: {counts['precision']} reached 1e-3 within {trials} "
          f"trials; {counts['budget']} stopped on the budget, of which {counts['worse']} with a "
          f"wider gap than the previous settings; {counts['bad']} disjoint or late")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 1 if counts["bad"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
