"""``uascma warm``: compile, now, every kernel the commands use, into numba's on-disk cache.

A new install compiles its kernels the first time a command needs them (the compile notice of
:mod:`uascma.jitcache`); ``uascma warm`` does it beforehand, once, for a machine image, a
container or a cluster's shared cache (``NUMBA_CACHE_DIR``): it runs a small piece of work of
each command with the compiled kernels and prints one line per command on stderr, with the
seconds it compiled. A second run only loads what the first compiled: idempotent, and a line
saying so (``0.0 s compiling``). It warms the compiled kernels whatever ``UASCMA_KERNELS``
says (:mod:`uascma.compiled`).

What each target runs (the kernels and argument types of the command it warms):

- ``fly``: the flight of ``uascma fly`` with its default arguments (flown, nothing written;
  the planned mission goes to the mission cache, as a first ``fly`` does), after building the
  flight's ahead-of-time bundle when the command line uses it (:mod:`uascma.aot`), and then
  once more in a child process on numba's JIT cache alone (``UASCMA_AOT=0``), so that the
  kernels are in that cache too (the path without ``numba.pycc``);
- ``solve``: SARSOP on the paper's POMDP (P_o 0.9, battery G) for a few trials, the kernels
  of ``solve pomdp`` and of the policies that ``tmat run`` and ``fly --policy`` solve;
- ``tmat``: a ``tmat run`` of the ``map-mdp`` policy, with as many runs as the parallel loop
  needs and with a few (the serial loop);
- ``pomcp``: a few searches of each online planner on the paper's POMDP (``--policy pomcp``,
  ``despot``, ``pomcpow``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable

from uascma.cli.common import add_command

#: the targets in the order they run
TARGETS = ("fly", "solve", "tmat", "pomcp")


def _warm_fly() -> str:
    from uascma import aot, envvars
    from uascma.cma.abstraction import attach_abstraction
    from uascma.hifi import compiled_flight
    from uascma.hifi.fault_flights import fly_with_faults

    name = compiled_flight.__name__
    built_before = aot.enabled() and aot.bundle_folder(name).exists()
    start = time.perf_counter()
    bundle = aot.ensure(name)  # built in a child process: not in this one's compile clock
    build_s = time.perf_counter() - start
    fly_with_faults(compiled=True, setup=lambda _sim, mon, _mission: attach_abstraction(mon))
    if not bundle:
        return "numba's JIT cache" + ("" if aot.enabled() else " (UASCMA_AOT=0)")
    # the same flight on numba's JIT cache alone (UASCMA_AOT=0, or a numba without pycc): a
    # process of its own, since a kernel here is bound to the bundle's entry now
    start = time.perf_counter()
    env = dict(os.environ, **{envvars.AOT: "0"})
    subprocess.run([sys.executable, "-m", "uascma.cli", "-q", "warm", "fly"], env=env,
                   check=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    jit_s = time.perf_counter() - start
    how = "loaded" if built_before else f"built in {build_s:.1f} s"
    return f"the ahead-of-time bundle {how}; numba's JIT cache, in a child, {jit_s:.1f} s"


def _cma_pomdp():
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    return build_cma_pomdp(load_model_config(), p_obs=0.9, battery="G")


def _warm_solve() -> str:
    from uascma.pomdp.sarsop import engine
    from uascma.pomdp.sarsop.solver import SARSOPSolver

    # arrays that start tiny grow within a few trials: the kernels of their growth (the belief
    # tree's rehash) compile too, which a long solve reaches only after 1024 beliefs
    capacity = engine.INITIAL_CAPACITY
    engine.INITIAL_CAPACITY = 2
    try:
        SARSOPSolver(compiled=True, max_trials=20).solve_info(_cma_pomdp())
    finally:
        engine.INITIAL_CAPACITY = capacity
    return "numba's JIT cache"


def _warm_tmat() -> str:
    from uascma.policies.build import PolicySettings
    from uascma.tmat.cell import CellSpec, run_cell
    from uascma.tmat.simulator import PARALLEL_RUNS

    for runs in (PARALLEL_RUNS, 8):  # the parallel and the serial run loop
        run_cell(CellSpec("map-mdp", 0.9, "G"), runs=runs, steps=5, seed=0,
                 settings=PolicySettings(cache_dir=None), batch_size=None)
    return "numba's JIT cache"


def _warm_pomcp() -> str:
    from uascma.pomdp.despot import DESPOTPlanner, DESPOTSettings
    from uascma.pomdp.pomcp import POMCPPlanner, POMCPSettings
    from uascma.pomdp.pomcpow import POMCPOWPlanner, POMCPOWSettings

    model = _cma_pomdp()
    for belief in ("particle", "exact"):
        POMCPPlanner(model, POMCPSettings(simulations=20, particles=50, belief=belief,
                                          compiled=True)).search(model.initial_belief, seed=0)
    DESPOTPlanner(model, DESPOTSettings(trials=5, compiled=True)).search(
        model.initial_belief, seed=0)
    POMCPOWPlanner(model, POMCPOWSettings(simulations=20, compiled=True)).search(
        model.initial_belief, seed=0)
    return "numba's JIT cache"


_WARM: dict[str, Callable[[], str]] = {"fly": _warm_fly, "solve": _warm_solve,
                                       "tmat": _warm_tmat, "pomcp": _warm_pomcp}


def _cmd_warm(args: argparse.Namespace) -> int:
    """Compile every kernel the commands use into numba's on-disk cache (__pycache__ beside
    the installed sources, or NUMBA_CACHE_DIR), and build the flight's ahead-of-time bundle
    when the command line uses it, so that no later command compiles. One line per target on
    stderr with the seconds it compiled; a second run only loads them."""
    from uascma import envvars, jitcache
    from uascma.cli.common import CLIError

    unknown = [t for t in args.targets if t not in TARGETS]
    if unknown:
        raise CLIError(f"warm: unknown target {unknown[0]!r}: expected any of "
                       f"{', '.join(TARGETS)}")
    targets = args.targets or list(TARGETS)
    # the compiled kernels are what is warmed, whatever this process's switch says
    os.environ[envvars.KERNELS] = "compiled"
    jitcache.track_compile_time()
    total = time.perf_counter()
    for name in TARGETS:
        if name not in targets:
            continue
        print(f"uascma warm: {name} ...", file=sys.stderr, flush=True)
        jitcache.announce_compilation(name if name != "solve" else "sarsop")
        start, compiled_before = time.perf_counter(), jitcache.compile_seconds()
        how = _WARM[name]()
        print(f"uascma warm: {name} ready in {time.perf_counter() - start:.1f} s "
              f"({jitcache.compile_seconds() - compiled_before:.1f} s compiling; {how})",
              file=sys.stderr, flush=True)
    print(f"uascma warm: done in {time.perf_counter() - total:.1f} s", file=sys.stderr)
    return 0


def add_warm(sub: argparse._SubParsersAction) -> None:
    """Register ``warm``."""
    cmd = add_command(sub, "warm", _cmd_warm,
                      help="compile the kernels of the commands now, once (a new install, an "
                           "image)")
    cmd.add_argument("targets", nargs="*", metavar="TARGET",
                     help=f"what to warm, any of {', '.join(TARGETS)} (default: all)")
