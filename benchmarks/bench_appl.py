"""SARSOP against APPL's ``pomdpsol`` on every benchmark model at equal time limits.

For each model and each time limit of ``--limits`` (seconds, default ``10,30,120``):

- our SARSOP (:class:`uascma.pomdp.sarsop.SARSOPSolver`, in this process) with ``timeout`` =
  the limit, counted on the clock of ``--clock`` (default ``cpu``, as ``pomdpsol`` counts its
  own), and precision ``--precision`` (default 1e-3); a warm-up solve of Tiger first loads (or
  compiles) the numba kernels, so compile and JIT-loading time is excluded from every measured
  solve (the time of compiling each model into the solver's arrays and of its initial bounds is
  included, as it is in ``pomdpsol``'s);
- APPL's ``pomdpsol --timeout LIMIT --precision P --output F.policy`` (a subprocess; the
  executable is ``$APPL_POMDPSOL``), its final lower and upper bound read from the last row of
  the progress table it prints;
- each policy's discounted return from ``b0``, simulated by
  :func:`uascma.pomdp.evaluation.simulate_sparse` (compiled, sparse beliefs, both cores) over
  ``--episodes`` episodes with the same episode streams for both policies (common random
  numbers: the same initial states and the same uniform draws; APPL's policy is read with
  :meth:`AlphaVectorPolicy.load_appl`). The horizon ``H`` of a model is the smallest with
  ``discount^H max|R| / (1 - discount) <= 1e-3``, so the truncation moves a return by at most
  1e-3 (reward units). Two episodes are timed first (less the simulator's set-up, timed on a
  one-step run); when ``--episodes`` of them would take more than ``--sim-seconds``, the cell
  simulates as many as fit (it says how many; the first ``n`` episodes of the same streams), or
  none when fewer than ``MIN_EPISODES`` fit.

The rows are the model files of the shared benchmark folder (``$UASCMA_SHARED``, else
``../shared``; ``benchmarks/pomdp``) and the CMA POMDP exported at four cells (P_o, battery)
(:func:`uascma.model.pomdp.build_cma_pomdp`, written by :func:`uascma.pomdp.cassandra.write_pomdp`,
read back so that both solvers see the same file). A gzipped file is unpacked into the work
folder for ``pomdpsol``. A model our reader or ``pomdpsol`` cannot read gets a row saying so.
Without ``$APPL_POMDPSOL`` (or when it is not executable) the APPL columns say "not run".

``--jobs 2`` starts ``pomdpsol`` and then runs our solver on the same model at the same time
(each on its own core of an otherwise idle machine); ``--jobs 1`` runs them one after the other.
``pomdpsol``'s ``--timeout`` counts its process's CPU time; ``--clock cpu`` (the default) makes
ours count this process's CPU time too, so that on a machine shared with other work both get
the same work out of a limit (``--clock wall``: ours counts wall seconds, which on a loaded
machine buys it less work than ``pomdpsol``). The last column gives each solve's CPU seconds
(ours: this process's ``time.process_time``; APPL's: the reaped child's user and system
time).

Usage::

    .venv/bin/python benchmarks/bench_appl.py [--limits 10,30,120] [--episodes 2000]
        [--only Tiger.pomdp cma_p0.6_G ...] [--jobs 1|2] [--out FILE] [--work DIR]
        [--clock cpu|wall] [--precision 1e-3] [--sim-seconds 120]
        [--files F.pomdp ...]                            # these files instead
    .venv/bin/python benchmarks/bench_appl.py --quick   # a few vendored models, 1 s, 200 eps
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import re
import resource
import shlex
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uascma.errors import UascmaError
from uascma.io import atomic_write_bytes, atomic_write_text, read_maybe_gzip
from uascma.pomdp.cassandra import read_pomdp, write_pomdp
from uascma.pomdp.evaluation import simulate_sparse
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.toy_models import tiger_pomdp

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("UASCMA_SHARED", REPO.parent / "shared")) / "benchmarks" / "pomdp"
VENDORED = REPO / "tests" / "data"
#: the CMA POMDP's exported cells: (P_o, battery)
CMA_CELLS = ((0.6, "G"), (0.8, "P"), (0.6, "P"), (1.0, "G"))
#: ``--quick``: small models vendored in tests/data
QUICK_MODELS = ("tiger.pomdp", "shuttle.95.POMDP", "4x3.95.POMDP", "paint.95.POMDP")
#: the default precision of both solvers
PRECISION = 1e-3
#: the largest change of a return the horizon's truncation may cause (reward units)
TRUNCATION = 1e-3
#: the fewest episodes a return is given for (fewer fit in ``--sim-seconds``: not simulated)
MIN_EPISODES = 200
#: ``pomdpsol`` is stopped after ``KILL_FACTOR`` times its limit plus 300 s of wall time
KILL_FACTOR = 10
#: the relative resolution of the bounds ``pomdpsol`` prints (six significant digits)
APPL_DIGITS = 5e-6
#: 95 % normal interval
Z95 = 1.959964


@dataclass(frozen=True)
class Bounds:
    """A solver's bounds and the policy's simulated return (``None``: not simulated)."""

    lower: float
    upper: float
    policy: AlphaVectorPolicy | None
    note: str = ""
    #: CPU seconds (user + system) the solve took
    cpu_s: float = math.nan


@dataclass(frozen=True)
class Return:
    """A simulated discounted return: mean, standard error, episodes and horizon."""

    mean: float
    standard_error: float
    n_episodes: int
    horizon: int

    def interval(self) -> tuple[float, float]:
        """The 95 % interval of the mean."""
        half = Z95 * self.standard_error
        return self.mean - half, self.mean + half


def horizon(pomdp: TabularPOMDP) -> int:
    """The smallest ``H`` with ``discount^H max|R| / (1 - discount) <= TRUNCATION``."""
    reward = float(np.abs(np.asarray(pomdp.rewards)).max())
    gamma = float(pomdp.discount)
    if reward == 0.0 or gamma == 0.0:
        return 1
    if gamma >= 1.0:
        raise UascmaError("an undiscounted model has no finite simulation horizon")
    return max(1, math.ceil(math.log(TRUNCATION * (1 - gamma) / reward) / math.log(gamma)))


def simulate(pomdp: TabularPOMDP, policy: AlphaVectorPolicy, episodes: int, seed: int,
             seconds: float) -> Return | str:
    """:func:`simulate_sparse` over ``episodes`` episodes (the streams of ``seed``, the same for
    every policy), or over as many as two timed episodes (less the set-up, timed on a one-step
    run) say fit in ``seconds``: a :class:`Return`, or why not."""
    h = horizon(pomdp)
    start = time.perf_counter()
    simulate_sparse(pomdp, policy, 2, 1, seed=seed)  # the set-up: the model's and policy's arrays
    set_up = time.perf_counter() - start
    start = time.perf_counter()
    simulate_sparse(pomdp, policy, 2, h, seed=seed)
    per_episode = max(time.perf_counter() - start - set_up, 1e-9) / 2
    budget = seconds - set_up
    n = episodes if per_episode * episodes <= budget else max(0, int(budget / per_episode))
    if n < MIN_EPISODES:
        return (f"not simulated (an episode of {h} steps takes {per_episode:.2g} s: "
                f"{n} in {seconds:g} s)")
    estimate = simulate_sparse(pomdp, policy, n, h, seed=seed)
    return Return(estimate.mean, estimate.standard_error, n, h)


def read_model(path: Path) -> TabularPOMDP:
    """A ``.pomdp`` file (gzipped or not), the format's warnings silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_pomdp(path)


def pomdpsol_executable() -> str | None:
    """``$APPL_POMDPSOL`` when it names an executable file, else None."""
    exe = os.environ.get("APPL_POMDPSOL")
    if exe and os.path.isfile(exe) and os.access(exe, os.X_OK):
        return exe
    return None


_NUMBER = re.compile(r"^-?\d+(\.\d+)?(e[-+]?\d+)?$", re.IGNORECASE)


def parse_pomdpsol(output: str) -> tuple[float, float] | None:
    """The lower and upper bound of the last row of ``pomdpsol``'s progress table (its columns:
    time, trials, backups, lower, upper, precision, alphas, beliefs), or None."""
    last = None
    for line in output.splitlines():
        cells = line.replace("|", " ").split()
        if len(cells) >= 8 and all(_NUMBER.match(c) for c in cells[:8]):
            last = (float(cells[3]), float(cells[4]))
    return last


def _why(output: str) -> str:
    """The line of ``pomdpsol``'s output that says why it failed: its first error line, else
    its last line (at most 100 characters)."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line.lower()]
    why = errors[0] if errors else (lines[-1] if lines else "no output")
    return why[:100]


def _children_cpu() -> float:
    """CPU seconds (user + system) of the reaped child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


class AppRun:
    """One ``pomdpsol`` run on ``path`` at ``limit`` s, started at construction. Its
    ``--timeout`` counts the CPU time of its process (APPL's ``CPTimer``: ``times()``, user
    plus system), not the wall clock: on a loaded machine it runs longer than ``limit`` s."""

    def __init__(self, exe: str, path: Path, limit: float, policy_path: Path,
                 precision: float = PRECISION) -> None:
        self.policy_path = policy_path
        self.limit = limit
        self.cpu_before = _children_cpu()
        self.command = [exe, "--timeout", f"{limit:g}", "--precision", f"{precision:g}",
                        "--output", str(policy_path), str(path)]
        self.proc = subprocess.Popen(self.command, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)

    def result(self, pomdp: TabularPOMDP | None) -> Bounds:
        """Wait for it; its bounds and policy, or a note saying why not."""
        try:
            # its limit is CPU time: on a machine shared with other work it takes longer on
            # the wall clock, so only a run far past it (a hung pomdpsol) is stopped
            output, _ = self.proc.communicate(timeout=KILL_FACTOR * self.limit + 300)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()
            return Bounds(math.nan, math.nan, None,
                          f"APPL still running after {KILL_FACTOR} x its limit + 300 s (killed)")
        cpu = _children_cpu() - self.cpu_before  # the one child this run waited for
        bounds = parse_pomdpsol(output)
        if self.proc.returncode != 0 or bounds is None:
            return Bounds(math.nan, math.nan, None,
                          f"APPL failed (exit {self.proc.returncode}): {_why(output)}", cpu)
        if pomdp is None or not self.policy_path.is_file():
            return Bounds(*bounds, None, cpu_s=cpu)
        try:
            policy = AlphaVectorPolicy.load_appl(self.policy_path)
        except UascmaError as exc:
            return Bounds(*bounds, None, f"APPL's policy unreadable: {exc}", cpu)
        if policy.alphas.shape[1] != pomdp.n_states:
            return Bounds(*bounds, None, "APPL's policy has another state count", cpu)
        return Bounds(*bounds, policy, cpu_s=cpu)


@dataclass(frozen=True)
class Model:
    """A row's model: its label, the file our reader reads and the file ``pomdpsol`` reads."""

    label: str
    path: Path
    plain: Path


def models(args: argparse.Namespace, work: Path) -> list[Model]:
    """The rows: the benchmark files (or the quick ones), then the exported CMA cells."""
    rows: list[Model] = []
    if args.files:
        files = list(args.files)
    elif args.quick:
        files = [VENDORED / name for name in QUICK_MODELS]
    elif SHARED.is_dir():
        files = sorted((p for p in SHARED.iterdir() if p.is_file() and p.name != "SOURCES.md"),
                       key=lambda p: p.name.lower())
    else:
        raise UascmaError(f"benchmark folder {SHARED} not found (set UASCMA_SHARED)")
    for path in files:
        plain = path
        if path.suffix == ".gz" and (args.only is None or path.name in args.only):
            plain = work / path.name[:-3]
            try:
                atomic_write_bytes(plain, read_maybe_gzip(path, what="model file"))
            except UascmaError:
                plain = path
        rows.append(Model(path.name, path, plain))
    if not args.quick and not args.files:
        for p_obs, battery in CMA_CELLS:
            label = f"cma_p{p_obs:g}_{battery}"
            if args.only is not None and label not in args.only:
                continue
            from uascma.model.pomdp import build_cma_pomdp, for_cassandra

            path = work / f"{label}.pomdp"
            write_pomdp(for_cassandra(build_cma_pomdp(p_obs=p_obs, battery=battery)), path)
            rows.append(Model(label, path, path))
    if args.only is not None:
        rows = [m for m in rows if m.label in args.only]
    return rows


def ours(pomdp: TabularPOMDP, limit: float, precision: float = PRECISION,
         clock: str = "cpu") -> Bounds:
    """Our SARSOP at ``limit`` s on ``clock`` (``cpu``: this process's CPU seconds, as
    ``pomdpsol`` counts; ``wall``) and ``precision``."""
    start = time.process_time()
    policy, info = SARSOPSolver(precision=precision, timeout=limit,
                                timeout_clock=clock).solve_info(pomdp)
    return Bounds(info.lower, info.upper, policy, cpu_s=time.process_time() - start)


def _cell(text: str) -> str:
    """``text`` fit for one table cell (one line, no column bar)."""
    return " ".join(text.replace("|", "/").split())


def _bounds_cell(b: Bounds | None) -> str:
    if b is None:
        return "not run"
    if b.note and math.isnan(b.lower):
        return _cell(b.note)
    return f"{b.lower:.4f} / {b.upper:.4f}"


def _return_cell(r: Return | str | None, episodes: int) -> str:
    if r is None:
        return "not run"
    if isinstance(r, str):
        return _cell(r)
    low, high = r.interval()
    fewer = "" if r.n_episodes == episodes else f" ({r.n_episodes} episodes)"
    return f"{r.mean:.4f} [{low:.4f}, {high:.4f}]{fewer}"


def _cpu_cell(a: Bounds | None, b: Bounds | None) -> str:
    def one(x: Bounds | None) -> str:
        return "-" if x is None or math.isnan(x.cpu_s) else f"{x.cpu_s:.1f}"
    return f"{one(a)} / {one(b)}"


def _leader(a: Bounds | None, b: Bounds | None) -> str:
    if a is None or b is None or math.isnan(a.lower) or math.isnan(b.lower):
        return "-"
    # pomdpsol prints six significant digits: closer than that is a tie
    if abs(a.lower - b.lower) <= APPL_DIGITS * max(abs(b.lower), 1e-300):
        return "tie"
    if a.lower > b.lower:
        return "ours"
    return f"APPL by {b.lower - a.lower:.4g}"


def _simulated(pomdp: TabularPOMDP, b: Bounds | None, episodes: int, seconds: float,
               seed: int) -> Return | str | None:
    if b is None:
        return None
    if b.policy is None:
        return "-" if math.isnan(b.lower) else (b.note or "no policy")
    return simulate(pomdp, b.policy, episodes, seed, seconds)


def run(args: argparse.Namespace, work: Path, say) -> int:
    exe = pomdpsol_executable()
    say(f"command: {' '.join(shlex.quote(a) for a in [sys.executable, *sys.argv])}")
    say(f"date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}")
    say(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    appl = exe or "not run (APPL_POMDPSOL not set or not executable)"
    jobs = ("pomdpsol and our solver at the same time" if args.jobs == 2
            else "one after the other")
    say(f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs; APPL pomdpsol: {appl}; jobs {args.jobs} ({jobs})")
    # warm-up: load (or compile) the solver's and the simulator's numba kernels
    warm_policy = SARSOPSolver(precision=PRECISION).solve(tiger_pomdp())
    simulate_sparse(tiger_pomdp(), warm_policy, 2, 2)
    say(f"our solver: numba kernels loaded by a warm-up solve first (compile time excluded); "
        f"its timeout on the {args.clock} clock; precision {args.precision:g} (both solvers); "
        f"returns: {args.episodes} episodes (as many as fit in {args.sim_seconds:g} s per "
        f"policy), the same episode streams for both policies, horizon H per model with "
        f"discount^H max|R|/(1-discount) <= {TRUNCATION:g}")
    say("")
    say("| model | limit s | ours lower / upper | APPL lower / upper | ours return [95 % CI] | "
        "APPL return [95 % CI] | lower bound leads | CPU s ours / APPL |")
    say("|---|---:|---:|---:|---:|---:|---|---:|")
    for model in models(args, work):
        try:
            pomdp: TabularPOMDP | None = read_model(model.path)
        except UascmaError as exc:
            pomdp = None
            why = f"our reader cannot read it: {str(exc)[:120]}"
        for limit in args.limits:
            app = None
            if exe is not None and args.jobs == 2:
                app = AppRun(exe, model.plain, limit, work / f"{model.label}-{limit:g}.policy",
                             args.precision)
            mine: Bounds | None = None
            if pomdp is not None:
                try:
                    mine = ours(pomdp, limit, args.precision, args.clock)
                except UascmaError as exc:
                    mine = Bounds(math.nan, math.nan, None, f"our solver failed: {exc}")
            else:
                mine = Bounds(math.nan, math.nan, None, why)
            if exe is not None and args.jobs == 1:
                app = AppRun(exe, model.plain, limit, work / f"{model.label}-{limit:g}.policy",
                             args.precision)
            theirs = app.result(pomdp) if app is not None else None
            if pomdp is not None:
                r_mine = _simulated(pomdp, mine, args.episodes, args.sim_seconds, args.seed)
                r_theirs = _simulated(pomdp, theirs, args.episodes, args.sim_seconds, args.seed)
            else:
                r_mine = r_theirs = "-"
            say(f"| {model.label} | {limit:g} | {_bounds_cell(mine)} | {_bounds_cell(theirs)} | "
                f"{_return_cell(r_mine, args.episodes)} | "
                f"{_return_cell(r_theirs, args.episodes)} | {_leader(mine, theirs)} | "
                f"{_cpu_cell(mine, theirs)} |")
    say("")
    say(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limits", default="10,30,120", help="seconds, comma-separated")
    parser.add_argument("--episodes", type=int, default=2000, help="simulated episodes")
    parser.add_argument("--seed", type=int, default=0, help="the simulations' seed")
    parser.add_argument("--only", nargs="*", default=None,
                        help="model labels to run (file names, or cma_p0.6_G and the like)")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=2,
                        help="2: pomdpsol and our solver at the same time; 1: one after the other")
    parser.add_argument("--sim-seconds", type=float, default=120.0,
                        help="the most seconds one policy's simulation may take (estimated from "
                             "two timed episodes; fewer episodes when more would not fit)")
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                        help="what our solver's timeout counts: this process's CPU seconds, as "
                             "pomdpsol's does (default), or wall seconds")
    parser.add_argument("--precision", type=float, default=PRECISION,
                        help="both solvers' target gap at b0 (default %(default)g)")
    parser.add_argument("--out", type=Path, default=None, help="also write the report here")
    parser.add_argument("--work", type=Path, default=None,
                        help="folder for exported and unpacked models and APPL's policies "
                             "(default: a temporary folder)")
    parser.add_argument("--files", type=Path, nargs="+", default=None,
                        help="these model files instead of the benchmark folder and the CMA")
    parser.add_argument("--quick", action="store_true",
                        help="a few small vendored models, limit 1 s, 200 episodes")
    args = parser.parse_args(argv)
    if args.quick:
        args.limits, args.episodes = "1", 200
    if not args.precision > 0:
        parser.error(f"--precision {args.precision}: must be > 0")
    if not args.sim_seconds > 0:
        parser.error(f"--sim-seconds {args.sim_seconds}: must be > 0")
    try:
        args.limits = [float(x) for x in str(args.limits).split(",")]
    except ValueError:
        parser.error(f"--limits: not a list of seconds: {args.limits!r}")
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        print(line, flush=True)

    try:
        if args.work is not None:
            args.work.mkdir(parents=True, exist_ok=True)
            status = run(args, args.work, say)
        else:
            with tempfile.TemporaryDirectory() as tmp:
                status = run(args, Path(tmp), say)
        if args.out is not None:
            atomic_write_text(args.out, "\n".join(lines) + "\n")
    except UascmaError as exc:
        print(f"bench_appl: error: {exc}", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    raise SystemExit(main())
