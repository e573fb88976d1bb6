"""Speed of the full high-fidelity flight with the CMA executive in the loop.

Every flight below is the default delivery (2.65 km, 337 s plan) with the fault layer (IMM at
20 Hz, prognosis, 1 Hz abstraction) and the CMA executive (1 Hz: belief update, policy, the
landing actions). The real-time factor is simulated seconds over the flight loop's wall time
(``FlightRecord.wall_s``: everything inside ``FlightSim.run``, hooks and landing planning
included; the map, the route, the LandPract database and the policies are built once per
process before). Single process, one core.

Flights:

- ``case study``: ``uascma case-study`` (true-mdp; LandPract at 180 s, lands at 208 s);
- ``<policy>, no fault``: every policy at P_o 0.9, battery M, no fault (NoOp all the way for the
  MDP-based policies);
- ``<policy>, jam``: spall on rotor 3 at 120 s (jam 18 s later), P_o 0.9, battery M;
- ``fault layer only``: the same no-fault flight without the executive, for reference.

Also the executive's own cost per decision (belief update + policy, timed inside it) and the
time of each LandPract (nearest checkpoint ahead, EOD per candidate, splice) and LandASAP
(footprint and CityPlanner re-plans) it ran.

Usage::

    python benchmarks/bench_cma.py [--repeats 3] [--cache DIR]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from uascma.cma.abstraction import attach_abstraction
from uascma.cma.case_study import run_case_study
from uascma.cma.executive import fly_with_cma
from uascma.hifi.fault_flights import fly_with_faults
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import make_policy
from uascma.policies.build import POLICY_NAMES, PolicySettings, default_cache_dir


def _row(label, recs, exs) -> str:
    rt = [r.realtime_factor for r in recs]
    wall = [r.wall_s for r in recs]
    lp = [t for e in exs for t in e.timings_s.get("LandPract", [])]
    la = [t for e in exs for t in e.timings_s.get("LandASAP", [])]
    ends = sorted({r.exit_status.value for r in recs})
    def fmt(xs, k=1000.0):
        return (f"{statistics.median(xs) * k:.1f}" if xs else "")
    return (f"| {label} | {recs[0].flight_time_s:.0f} | {statistics.median(wall):.2f} | "
            f"{min(rt):.0f} - {max(rt):.0f} | {fmt(lp)} | {fmt(la)} | {', '.join(ends)} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    cache = args.cache or default_cache_dir()
    mc = load_model_config()
    print(f"Python {platform.python_version()}, numpy {np.__version__}, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    run_case_study(None, cache_dir=cache)  # warm-up: map, route, database, jit
    print("| flight | simulated s | wall s (median) | real-time factor (min - max) | LandPract "
          "ms | LandASAP ms | outcome |")
    print("|---|---:|---:|---|---:|---:|---|")
    recs, exs = [], []
    for _ in range(args.repeats):
        r, _, e, _ = run_case_study(None, cache_dir=cache)
        recs.append(r)
        exs.append(e)
    print(_row("case study (true-mdp)", recs, exs))
    per_decision = []
    pomdp = build_cma_pomdp(mc, p_obs=0.9, battery="M")
    for jam in (False, True):
        for name in POLICY_NAMES:
            pol = make_policy(name, p_obs=0.9, battery="M", config=mc,
                              settings=PolicySettings(cache_dir=cache))
            recs, exs = [], []
            for _ in range(args.repeats):
                kw = dict(spall_time_s=120.0, spall_rotor=3) if jam else {}
                r, _, e, _ = fly_with_cma(pol, pomdp, cache_dir=cache, battery="M", seed=0,
                                          p_obs=0.9, **kw)
                recs.append(r)
                exs.append(e)
            if not jam:
                dec = [t for e in exs for t in e.timings_s["decide"]]
                per_decision.append((name, statistics.median(dec), float(np.percentile(dec, 99))))
            print(_row(f"{name}, {'jam' if jam else 'no fault'}", recs, exs))
    base = [fly_with_faults(None, battery="M", seed=0, p_obs=0.9,
                            setup=lambda sim, mon, mission: attach_abstraction(mon))[0]
            for _ in range(args.repeats)]
    print(_row("fault layer only (no executive)", base, []))
    print()
    print("| policy | belief update + policy per decision, median (us) | 99th percentile (us) |")
    print("|---|---:|---:|")
    for name, c, c99 in per_decision:
        print(f"| {name} | {c * 1e6:.0f} | {c99 * 1e6:.0f} |")


if __name__ == "__main__":
    main()
