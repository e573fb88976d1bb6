"""SARSOP's bounds over time on the models whose lower bound stalled behind APPL's: the trials
with and without their descent backups (``SARSOPSolver.descent_backups``), each with and without
keeping the successors' witnesses (``SARSOPSolver.keep_successor_witnesses``).

For each model and setting: the lower / upper bound at ``b0`` after 1, 3, 10 and 30 s (the
progress rows of one solve with ``--timeout`` seconds), the backups done and the vectors kept.
Beside them, the C++ APPL ``pomdpsol`` figures at 30 s measured on this machine (precision 1e-3),
for comparison (no target is checked). Times are seconds of search on a shared machine: run the
settings one after the other (``--rounds`` repeats them interleaved) and compare within a round.

Usage::

    .venv/bin/python benchmarks/bench_sarsop_lower.py [--timeout 30] [--rounds 1]
    .venv/bin/python benchmarks/bench_sarsop_lower.py --only Hallway.pomdp tiger-grid.pomdp
"""

from __future__ import annotations

import argparse
import io
import os
import warnings
from pathlib import Path

from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.sarsop import SARSOPSolver

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = Path(os.environ.get("UASCMA_SHARED", REPO.parent / "shared")) / "benchmarks" / "pomdp"
#: where each model is read from (aloha.10 is vendored)
MODELS = {"TagAvoid.pomdp": BENCHMARKS, "aloha.10.POMDP": REPO / "tests" / "data"}
#: C++ pomdpsol at 30 s on this machine, precision 1e-3: (lower, upper)
CPP_AT_30S = {"TagAvoid.pomdp": (-6.201, -1.983), "aloha.10.POMDP": (535.073, 544.796)}
CHECKPOINTS = (1.0, 3.0, 10.0, 30.0)


#: the settings compared, by label: (descent backups, successors' witnesses kept)
SETTINGS = {"no descent, tree only": (False, False),
            "no descent, successors kept": (False, True),
            "descent, tree only (default)": (True, False),
            "descent, successors kept": (True, True)}


def curve(path: Path, timeout: float, descent: bool, keep: bool) -> tuple[list[str], str]:
    """The bounds at the checkpoints within ``timeout``, and a summary of the solve."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pomdp = read_pomdp(path)
    stream = io.StringIO()
    _, info = SARSOPSolver(timeout=timeout, precision=1e-3, verbose=True, progress_interval=0.25,
                           stream=stream, keep_successor_witnesses=keep,
                           descent_backups=descent).solve_info(pomdp)
    rows = [line.split() for line in stream.getvalue().splitlines()[1:]]
    points = [(float(r[0]), float(r[3]), float(r[4])) for r in rows]
    cells = []
    for at in CHECKPOINTS:
        if at > timeout:
            break
        before = [p for p in points if p[0] <= at]
        _, lower, upper = before[-1] if before else points[0]
        cells.append(f"{lower:.3f} / {upper:.3f}")
    return cells, (f"final {info.lower:.3f} / {info.upper:.3f}, {info.backups} backups, "
                   f"{info.alpha_vectors} vectors, {info.stopped_by}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--only", nargs="*", help="model files (default: TagAvoid, aloha.10)")
    args = parser.parse_args()
    names = args.only or list(MODELS)
    header = " ".join(f"{f'{at:g} s':>19}" for at in CHECKPOINTS if at <= args.timeout)
    for round_ in range(args.rounds):
        for name in names:
            path = MODELS.get(name, BENCHMARKS) / name
            print(f"{name} (round {round_ + 1}){'':12}{header}")
            for label, (descent, keep) in SETTINGS.items():
                cells, summary = curve(path, args.timeout, descent, keep)
                print(f"  {label:<30}" + " ".join(f"{c:>19}" for c in cells) + f"  {summary}")
            if name in CPP_AT_30S:
                lower, upper = CPP_AT_30S[name]
                print(f"  {'pomdpsol at 30 s':<30}{lower:.3f} / {upper:.3f}")


if __name__ == "__main__":
    main()
