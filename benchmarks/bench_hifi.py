"""Speed of the high-fidelity simulator: a whole delivery flight, compiled vs plain Python.

The flight is the default config's (hexacopter, 2.6 km delivery over Manhattan, default wind with
Dryden turbulence and gusts, EOD at 1 Hz, 1 Hz decision hook slot): vehicle, GNC at 200 Hz,
battery, EOD prediction, wind. Both paths run the same source (``uascma/hifi/vehicle/kernels.py``):
``fast`` compiled by numba, ``pure`` executed as plain Python, in the same process. Reported:
wall time, real-time factor (simulated s per wall s) and the ratio between the two.
Planning (map load, graph search) and the numba first-call overhead are timed separately; they
happen once per process, not per flight.

Usage::

    python benchmarks/bench_hifi.py [--repeats 5] [--pure-seconds S] [--battery G] [--seed 0]
    python benchmarks/bench_hifi.py --sizing

``--pure-seconds S`` flies only the first S seconds on the pure path (default: the whole flight).
``--sizing`` prints instead the battery-sizing table of docs/hifi.md: per battery health, the
reachability margin and EOD at take-off, final SoC and outcome over seeds 0-4 with the default
wind, and the RM 2 s after a jam of rotor 2 at 179 s with reconfiguration at 180 s.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numba
import numpy as np

from uascma.hifi.config import load_config
from uascma.hifi.mission import _mission_cached, build_flight, build_mission, fly
from uascma.hifi.vehicle import kernel_paths as kernels
from uascma.hifi.vehicle.flight import PeriodicHook


def sizing() -> None:
    """The battery-sizing table of docs/hifi.md."""
    cfg = load_config()
    print("| BH | RM at take-off | t_EOD at take-off (s) | final SoC | outcome "
          "| RM 2 s after a jam at 179 s and reconfiguration |")
    print("|---|---|---|---|---|---|")

    def fault(sim, t):
        if abs(t - 179.0) < 1e-9:
            jam = np.zeros(sim.airframe.n_rotors)
            jam[1] = 1.0
            sim.set_rotor_health(jammed=jam)
        if abs(t - 180.0) < 1e-9:
            w = np.ones(sim.airframe.n_rotors, dtype=bool)
            w[[1, 4]] = False
            sim.set_working_rotors(w)

    for bh in "GMP":
        recs = [fly(cfg, battery=bh, seed=s) for s in range(5)]
        rm0 = np.mean([r.second("reachability_margin")[0] for r in recs])
        eod0 = np.mean([r.second("t_eod_s")[0] for r in recs])
        soc = np.mean([r.final_soc for r in recs])
        done = sum(r.exit_status.value == "completed" for r in recs)
        sim = build_flight(cfg.with_overrides(battery=bh), hooks=(PeriodicHook(fault, 1.0),))
        r = sim.run()
        i = int(np.searchsorted(r.second("t_s"), 182.0))
        print(f"| {bh} | {rm0:.2f} | {eod0:.0f} | {soc:.2f} | {done}/5 completed | "
              f"{r.second('reachability_margin')[i]:.2f} ({r.exit_status.value}) |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--pure-seconds", type=float, default=None)
    ap.add_argument("--battery", default="G")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizing", action="store_true")
    args = ap.parse_args()
    if args.sizing:
        sizing()
        return
    cfg = load_config().with_overrides(battery=args.battery, seed=args.seed)

    t0 = time.perf_counter()
    _mission_cached.cache_clear()
    mission = build_mission(cfg)
    t_plan = time.perf_counter() - t0

    t0 = time.perf_counter()
    sim = build_flight(cfg, mission)
    sim.run(max_time_s=1.0)  # first call: numba loads (or compiles) the kernels
    t_first = time.perf_counter() - t0

    walls = []
    builds = []
    rec = None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sim = build_flight(cfg, mission)
        builds.append(time.perf_counter() - t0)
        rec = sim.run()
        walls.append(rec.wall_s)
    t_build = statistics.median(builds)
    assert rec is not None
    fast_wall = statistics.median(walls)
    sim_s = rec.flight_time_s

    sim = build_flight(cfg, mission, compiled=False)
    rec_p = sim.run(max_time_s=args.pure_seconds)
    pure_wall = rec_p.wall_s
    pure_sim_s = rec_p.flight_time_s
    if args.pure_seconds is None:
        same = np.allclose(rec.log, rec_p.log, rtol=1e-7, atol=1e-7)
    else:
        n = rec_p.log.shape[0]
        same = np.allclose(rec.log[:n], rec_p.log, rtol=1e-7, atol=1e-7)

    # component: one EOD prediction over the rest of the plan at take-off
    sim = build_flight(cfg, mission)
    load = sim.predicted_load_w()
    eod = {}
    for name, pure in (("fast", False), ("pure", True)):
        k = kernels.get(compiled=not pure)
        n = 200 if not pure else 5
        t0 = time.perf_counter()
        for _ in range(n):
            sim.battery.time_to_eod_s(load, 1.0, 1.0, 7200.0, kernels=k)
        eod[name] = (time.perf_counter() - t0) / n

    # the general path: predict_eod before its Thevenin fast path, battery_step
    # stepped; the same numbers (tests/hifi/test_fault_layer.py)
    # (best of 10 interleaved batches of 20: the machine is shared)
    step_eod = kernels.get(False).predict_eod_stepped
    fast_eod = kernels.get(False).predict_eod
    eod_args = (sim.battery.params, sim.battery.state, np.ascontiguousarray(load), 1.0, 1.0,
                7200.0)
    step_eod(*eod_args)
    best = {"fast": np.inf, "stepped": np.inf}
    for _ in range(10):
        for name, fn in (("fast", fast_eod), ("stepped", step_eod)):
            t0 = time.perf_counter()
            for _ in range(20):
                fn(*eod_args)
            best[name] = min(best[name], (time.perf_counter() - t0) / 20)
    eod.update(best)

    rt_fast = sim_s / fast_wall
    rt_pure = pure_sim_s / pure_wall
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, numba {numba.__version__}")
    print(f"flight: {rec.exit_status.value}, {sim_s:.1f} s simulated, {rec.distance_m:.0f} m, "
          f"{round(sim_s * cfg.settings.gnc_rate_hz)} GNC steps, wind {cfg.wind.speed_m_s} m/s")
    print()
    print("| what | wall time | real-time factor |")
    print("|---|---|---|")
    print(f"| whole flight, numba (median of {args.repeats}) | {fast_wall * 1e3:.0f} ms | "
          f"{rt_fast:.0f}x |")
    print(f"| {'whole flight' if args.pure_seconds is None else f'first {pure_sim_s:.0f} s'}, "
          f"pure Python | {pure_wall:.2f} s | {rt_pure:.1f}x |")
    print(f"| **ratio numba / pure** | | **{rt_fast / rt_pure:.0f}x** |")
    print(f"| one EOD prediction (t_EOD ~ {rec.second('t_eod_s')[0]:.0f} s at 1 s steps), numba "
          f"(best batch) | {eod['fast'] * 1e6:.0f} us | |")
    print(f"| one EOD prediction, numba, stepping `battery_step` (the path before the Thevenin "
          f"fast path; best batch) | {eod['stepped'] * 1e6:.0f} us | |")
    print(f"| one EOD prediction, pure Python | {eod['pure'] * 1e3:.1f} ms | |")
    print(f"| map load + 3-D graph search + smoothing (once per route) | {t_plan:.2f} s | |")
    print(f"| wind field + battery + sim setup (per flight, median) | {t_build * 1e3:.0f} ms | |")
    print(f"| **whole flight including its setup, numba** | {(fast_wall + t_build) * 1e3:.0f} ms | "
          f"**{sim_s / (fast_wall + t_build):.0f}x** |")
    print(f"| numba first call in a process (cache load or compile) | {t_first:.2f} s | |")
    print()
    print(f"compiled and pure time histories agree (rtol 1e-7): {same}")


if __name__ == "__main__":
    main()
