"""Campaign throughput: 1 worker, 2 workers and a 2-worker Dask LocalCluster, in the same run.

    python benchmarks/bench_campaign.py [--simulator tmat|hifi] [--runs-per-cell N]
                                        [--executors 1,2,dask]

The paper's grid (true-mdp, obs-mdp, map-mdp, pomdp, noop x P_o {1.0, 0.9, 0.8, 0.6} x battery
{G, M, P}) is run once per executor into a fresh folder; the tables (and, for the high-fidelity
simulator, the stored transitions) are checked identical and the wall times printed with the
ratios. The POMDP policies are solved once before the timed runs (into a shared policy folder,
SARSOP precision 1e-3 or 60 s, as configs/paper-hifi.toml) and the LandPract database built once,
so the times are those of the flights: what a campaign costs once its policies exist.
``--runs-per-cell 35`` with ``--simulator hifi`` is the paper's grid at its size (2100 flights);
``--spec configs/paper-hifi.toml`` times the paper's campaign itself (its seed and settings), so
that its table can be compared with another version's ``uascma campaign run`` of the same spec.

``--campaign-cpu R`` prints instead the CPU time per flight of the paper campaign's own flights
(``configs/paper-hifi.toml``: every cell, runs 0..R-1, flown in this process through the
campaign's ``run_task`` as a worker flies them, so the policies, P_o and common random numbers
are the campaign's), split into the compiled flight loop, the CMA's contingency actions and the
rest; then the same flights with the city planner's memory cleared before each task (a worker
that never meets a query twice across tasks: the bound below what two workers share), the
worker's set-up CPU (start, imports, configs, mission, LandPract database, the 60 cells'
policies, the first flight) and what that makes of the 2100 flights on two cores.
``--sarsop-precision`` / ``--sarsop-timeout`` choose the POMDP policies (default the paper
campaign's 1e-3 / 60 s; a ``--policy-cache`` solved at other settings is reused only at those).

``--flight-cpu N`` prints instead the CPU time of N campaign flights (scenarios drawn as the
campaign draws them, the five policies' MDP ones and ``noop`` in the loop, batteries G/M/P in
turn) with the fault layer in the compiled loop and on the reference path, flown interleaved in
one process (the machine is shared: CPU time is what one core does), and what that makes of the
paper-size campaign's 2100 flights on two cores.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import tomllib
from pathlib import Path

from uascma.campaign import ResultStore, parse_spec, run_campaign

EXECUTORS = {"1": ("1 worker", {"workers": 1}), "2": ("2 workers", {"workers": 2}),
             "dask": ("Dask LocalCluster, 2 workers", {"dask_local": 2})}


def flight_cpu(n: int, cache: Path) -> None:
    """CPU time per campaign flight, compiled fault layer against the reference path."""

    from uascma.cma.executive import fly_with_cma
    from uascma.cma.scenarios import ScenarioDistribution, draw_scenario, scenario_config
    from uascma.hifi.config import load_config
    from uascma.hifi.diagnosis.faults import load_fault_config
    from uascma.hifi.mission import build_mission
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import PolicySettings
    from uascma.streams import named

    hc, fc, mc = load_config(), load_fault_config(), load_model_config()
    duration = build_mission(hc).plan.duration_s
    names = ("true-mdp", "obs-mdp", "map-mdp", "noop")
    models = {}
    for bh in "GMP":
        pomdp = build_cma_pomdp(mc, p_obs=0.8, battery=bh)
        models[bh] = (pomdp, {nm: make_policy(nm, p_obs=0.8, battery=bh, config=mc,
                                              settings=PolicySettings(cache_dir=cache))
                              for nm in names})

    def fly(k: int, reference: bool):
        bh = "GMP"[k % 3]
        pomdp, pols = models[bh]
        sc = draw_scenario(ScenarioDistribution(), bh, named(2023, "campaign", "run", k),
                           plan_duration_s=duration, n_rotors=hc.airframe.n_rotors,
                           fault_config=fc)
        c0 = time.process_time()
        rec, _, ex, _ = fly_with_cma(
            pols[names[k % len(names)]], pomdp, cache_dir=cache,
            config=scenario_config(hc, sc), forecast_config=hc, fault_config=fc, seed=sc.seed,
            p_obs=0.8, battery_fade=sc.battery_fade, spall_time_s=sc.spall_time_s,
            spall_rotor=sc.spall_rotor, monitor_as_hook=reference)
        return time.process_time() - c0, rec, [(d.t_s, d.executed) for d in ex.decisions]

    fly(0, False)
    fly(0, True)  # LandPract database, policies, numba kernels: once
    cpu = {False: 0.0, True: 0.0}
    sim_s = 0.0
    same = True
    for k in range(1, n + 1):
        a = fly(k, False)
        b = fly(k, True)
        cpu[False] += a[0]
        cpu[True] += b[0]
        sim_s += a[1].flight_time_s
        same &= (a[1].exit_status == b[1].exit_status
                 and a[1].flight_time_s == b[1].flight_time_s and a[2] == b[2])
    per = {k: v / n for k, v in cpu.items()}
    print(f"{n} campaign flights ({sim_s / n:.0f} s simulated on average), CPU time per flight "
          f"(load average {os.getloadavg()[0]:.1f}):")
    print(f"  fault layer in the compiled loop  {per[False] * 1e3:7.0f} ms "
          f"({sim_s / cpu[False]:.0f}x real time per CPU second)")
    print(f"  reference path                    {per[True] * 1e3:7.0f} ms "
          f"({sim_s / cpu[True]:.0f}x)")
    print(f"  ratio                             {per[True] / per[False]:7.2f} x")
    print(f"  2100 flights on two cores at that CPU time: {2100 * per[False] / 2 / 60:.1f} min "
          f"(reference path {2100 * per[True] / 2 / 60:.1f} min), worker set-up not included")
    print(f"  same outcomes and CMA decisions on both paths: {same}")


def campaign_cpu(runs: int, cache: Path, precision: float, timeout: float) -> None:
    """CPU time per flight of the paper campaign's cells, runs 0..runs-1, and the projection."""
    import collections
    import tomllib

    from uascma.campaign import runner
    from uascma.cma import executive
    from uascma.hifi.diagnosis import loop

    with open(Path(__file__).resolve().parents[1] / "configs" / "paper-hifi.toml", "rb") as fh:
        data = tomllib.load(fh)
    data.update(runs_per_cell=runs, solver={"sarsop_precision": precision,
                                            "sarsop_timeout_s": timeout})
    spec = parse_spec(data)
    cpu: collections.Counter = collections.Counter()

    def timed(owner, name: str, label: str) -> None:
        fn = getattr(owner, name)

        def wrapper(*a, **k):
            t0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                cpu[label] += time.process_time() - t0

        setattr(owner, name, wrapper)

    phases = [("start and imports", time.process_time())]
    timed(loop, "fault_segment", "compiled flight loop")
    for name in ("_landasap", "_landpract", "_terminate"):
        timed(executive.CMAExecutive, name, "contingency actions (LandASAP, LandPract, Terminate)")
    flights = runner._hifi_setup(spec)
    flights.prepare(runner._landpract_cache())
    phases.append(("configs, mission, sites, LandPract database", time.process_time()))
    tasks = runner.campaign_tasks(spec)
    for t in tasks:
        runner._cell(spec, cache, t, lambda pomdp: pomdp)
    phases.append(("the cells' policies and POMDPs", time.process_time()))
    runner.run_task(spec, str(cache), runner.Task("pomdp", 0.6, "P", runs, 1))  # warm: kernels
    setup = time.process_time()  # everything this process has spent so far: a worker's set-up
    phases.append(("first flight (kernels loaded, planner graph)", setup))
    # the code before the planner had a memory (a baseline run with PYTHONPATH=<older src>)
    forget = getattr(flights.mission.city_planner, "forget", lambda: None)
    per = {}
    for shared in (True, False):
        cpu.clear()
        forget()
        t0 = time.process_time()
        rows = []
        for t in tasks:
            if not shared:
                forget()
            rows += runner.run_task(spec, str(cache), t)
        n = len(rows)
        per[shared] = (time.process_time() - t0) / n
        errors = sum(r["status"] != "ok" for r in rows)
        print(f"{n} flights of the paper campaign (runs 0..{runs - 1} of its 60 cells, "
              f"{errors} raised), CPU time per flight (load average "
              f"{os.getloadavg()[0]:.1f}), planner memory "
              f"{'shared across tasks' if shared else 'cleared before each task'}:")
        print(f"  all                                  {per[shared] * 1e3:7.1f} ms")
        for label, v in cpu.items():
            print(f"  {label:<36} {v / n * 1e3:7.1f} ms")
        print(f"  the rest (1 Hz decision, loop I/O, set-up of each flight) "
              f"{(per[shared] - sum(cpu.values()) / n) * 1e3:5.1f} ms")
    print(f"worker set-up {setup:.1f} s CPU (a forked worker inherits the first two parts "
          "from the campaign's process):")
    last = 0.0
    for label, t in phases:
        print(f"  {label:<46} {t - last:5.2f} s")
        last = t
    for shared in (True, False):
        total = (2100 * per[shared] + 2 * setup) / 2
        print(f"  2100 flights on two busy cores, set-up included, memory "
              f"{'shared' if shared else 'per task'}: {total / 60:.2f} min "
              f"({(2100 * per[shared] + 2 * setup) / 2100 * 1e3:.0f} ms per flight)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulator", choices=("tmat", "hifi"), default="tmat")
    parser.add_argument("--runs-per-cell", type=int, default=None,
                        help="default 2000 (tmat) or 5 (hifi)")
    parser.add_argument("--executors", default="1,2,dask",
                        help="comma-separated subset of 1, 2, dask")
    parser.add_argument("--policy-cache", type=Path, default=None,
                        help="folder of solved policies to reuse (default: a temporary one)")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep the campaign folders here (run_1, run_2, run_dask)")
    parser.add_argument("--master-seed", type=int, default=1)
    parser.add_argument("--spec", type=Path, default=None, metavar="TOML",
                        help="time this campaign spec as it is (e.g. configs/paper-hifi.toml: "
                             "the paper's campaign, its seed and settings) instead of the "
                             "built-in grid; --runs-per-cell overrides its runs")
    parser.add_argument("--flight-cpu", type=int, default=None, metavar="N",
                        help="CPU time of N campaign flights, compiled fault layer vs reference")
    parser.add_argument("--campaign-cpu", type=int, default=None, metavar="R",
                        help="CPU time per flight of the paper campaign's runs 0..R-1, in-process")
    parser.add_argument("--sarsop-precision", type=float, default=1e-3)
    parser.add_argument("--sarsop-timeout", type=float, default=60.0)
    args = parser.parse_args()
    if args.campaign_cpu:
        campaign_cpu(args.campaign_cpu, args.policy_cache or Path(tempfile.mkdtemp()),
                     args.sarsop_precision, args.sarsop_timeout)
        return
    if args.flight_cpu:
        flight_cpu(args.flight_cpu, args.policy_cache or Path(tempfile.mkdtemp()))
        return
    if args.spec is not None:  # a campaign spec as it is (its seed, cells and settings)
        with args.spec.open("rb") as f:
            data = tomllib.load(f)
        if args.runs_per_cell is not None:
            data["runs_per_cell"] = args.runs_per_cell
        hifi = data.get("simulator") == "hifi"
    else:
        hifi = args.simulator == "hifi"
        runs = args.runs_per_cell or (5 if hifi else 2000)
        data = {"name": "bench", "simulator": args.simulator,
                "policies": ["true-mdp", "obs-mdp", "map-mdp", "pomdp", "noop"],
                "p_obs": [1.0, 0.9, 0.8, 0.6], "batteries": ["G", "M", "P"],
                "runs_per_cell": runs, "master_seed": args.master_seed,
                "solver": {"sarsop_precision": args.sarsop_precision,
                           "sarsop_timeout_s": args.sarsop_timeout}}
        data["hifi" if hifi else "tmat"] = ({"wind_speed_m_s": [2.0, 8.0],
                                             "wind_from_deg": [0.0, 360.0],
                                             "medium_fades": ["capacity", "power"],
                                             "runs_per_task": 5} if hifi
                                            else {"steps": 100, "runs_per_task": 1000})
    spec = parse_spec(data)
    times, tables = {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.out or Path(scratch)
        cache = args.policy_cache or Path(tmp) / "policies"
        warm = parse_spec(dict(data, runs_per_cell=1, policies=["pomdp"]))
        start = time.perf_counter()
        run_campaign(warm, Path(tmp) / "warm", workers=1, policy_cache=cache,
                     log=lambda line: print("  prepare:", line, flush=True))
        print(f"policies and databases ready in {time.perf_counter() - start:.1f} s "
              f"(load average {os.getloadavg()[0]:.1f})", flush=True)
        for key in args.executors.split(","):
            label, kwargs = EXECUTORS[key]
            folder = Path(tmp) / f"run_{key}"
            start = time.perf_counter()
            run_campaign(spec, folder, policy_cache=cache, **kwargs)
            times[label] = time.perf_counter() - start
            print(f"  {label:<30} {times[label]:8.1f} s (load average "
                  f"{os.getloadavg()[0]:.1f})", flush=True)
            with ResultStore(folder) as store:
                tables[label] = (store.rows(), store.transitions())
    first = next(iter(tables.values()))
    assert all(t == first for t in tables.values()), "tables differ"
    n = len(first[0])
    errors = sum(r["status"] == "error" for r in first[0])
    what = "high-fidelity flights" if hifi else "transition-matrix runs x 100 steps"
    print(f"{spec.name}: {n} {what}, {errors} raised (tables identical across executors)")
    for label, t in times.items():
        print(f"  {label:<30} {t:8.1f} s   {t / n * 1e3:8.1f} ms per run")
    if "1 worker" in times and "2 workers" in times:
        print(f"  speed-up 1 -> 2 workers        {times['1 worker'] / times['2 workers']:8.2f} x")
    if "2 workers" in times and "Dask LocalCluster, 2 workers" in times:
        print(f"  Dask / local pool (2 workers)  "
              f"{times['Dask LocalCluster, 2 workers'] / times['2 workers']:8.2f}")


if __name__ == "__main__":
    main()
