"""Speed of the emergency-landing pieces: LandASAP online, the LandPract lookup, Terminate.

The paper prefers LandPract to LandASAP because LandASAP "can be computationally expensive"
while LandPract selects from a database built offline; this measures both on the default
mission (2.65 km delivery over Midtown, Castagno and flat-roof sites), and the ratio between them,
in the same process. States: the nominal plan's position and velocity every 20 s of its cruise
(60 s to 280 s), EOD 20, 60 and 120 s.

Reported (median over the states): the footprint alone; LandASAP with obstacle-free
minimum-time trajectories; LandASAP with the best ``candidates_planned`` sites re-planned around
the buildings by the CityPlanner (what a flight would use); the LandPract query; the pre-flight
database build (once per route and site list); one parachute descent from cruise.

Usage::

    python benchmarks/bench_landing.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from uascma.hifi.config import load_config
from uascma.hifi.contingency.config import load_landing_config
from uascma.hifi.contingency.footprint import ReachLimits, footprint, plan_landasap
from uascma.hifi.contingency.landpract import build_landpract
from uascma.hifi.contingency.parachute import parachute_descent
from uascma.hifi.mission import build_mission
from uascma.hifi.world.landing_sites import CastagnoSites, RoofSites, usable_sites


def _median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config()
    lc = load_landing_config()
    t0 = time.perf_counter()
    m = build_mission(cfg)
    t_mission = time.perf_counter() - t0
    t0 = time.perf_counter()
    city = m.city
    off = lc.sites.castagno_datum_offset_m
    sites = usable_sites(CastagnoSites(m.frame, city, datum_offset_m=off).sites()
                         + RoofSites(city, lc.roof_sites).sites(), city, lc.sites,
                         cfg.planner.clearance_m, cfg.planner.vertical_clearance_m)
    t_sites = time.perf_counter() - t0
    t0 = time.perf_counter()
    planner = m.city_planner
    t_planner = time.perf_counter() - t0
    lim = ReachLimits.from_settings(lc.footprint)
    plan = m.plan
    states = [(plan.samples[int(t / plan.dt_s), 0:3], plan.samples[int(t / plan.dt_s), 3:6])
              for t in range(60, 281, 20)]
    eods = (20.0, 60.0, 120.0)
    rows = []
    for t_eod in eods:
        fp = [_median_time(lambda p=p, v=v, t_eod=t_eod: footprint(p, v, t_eod, lim,
                                                      lc.footprint.n_directions), args.repeats)
              for p, v in states]
        free = [_median_time(lambda p=p, v=v, t_eod=t_eod: plan_landasap(p, v, t_eod, sites,
                                                                         lc.footprint),
                             args.repeats) for p, v in states]
        planned, n_in = [], []
        for p, v in states:
            planner.forget()  # each query searched afresh, not answered from the memory
            t1 = time.perf_counter()
            ch = plan_landasap(p, v, t_eod, sites, lc.footprint, planner=planner)
            planned.append(time.perf_counter() - t1)
            n_in.append(0 if ch is None else len(ch.candidates))
        rows.append((t_eod, statistics.median(fp), statistics.median(free),
                     statistics.median(planned), statistics.median(n_in)))
    t0 = time.perf_counter()
    db = build_landpract(plan, sites, planner, cfg.airframe, lc.landpract, lc.sites,
                         cfg.wind.mean_m_s)
    t_build = time.perf_counter() - t0
    n_q = 2000
    t0 = time.perf_counter()
    for k in range(n_q):
        p, _ = states[k % len(states)]
        db.query(p, 60.0)
    t_query = (time.perf_counter() - t0) / n_q
    t_chute = _median_time(lambda: parachute_descent(states[5][0], states[5][1], cfg.airframe,
                                                     lc.parachute, wind_m_s=cfg.wind.mean_m_s,
                                                     heightmap=m.heightmap), args.repeats)
    print(f"Python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}; {len(sites)} usable sites, {len(states)} states")
    print()
    print("| t_EOD (s) | footprint | LandASAP, obstacle-free | LandASAP, re-planned around "
          "buildings | sites in footprint (median) |")
    print("|---|---|---|---|---|")
    for t_eod, a, b, c, n in rows:
        print(f"| {t_eod:.0f} | {a * 1e3:.2f} ms | {b * 1e3:.1f} ms | {c * 1e3:.0f} ms | {n:.0f} |")
    print()
    worst = max(r[3] for r in rows)
    print("| what | time |")
    print("|---|---|")
    print(f"| LandPract query (nearest checkpoint + largest RM) | {t_query * 1e6:.0f} us |")
    print(f"| **ratio LandASAP (re-planned, t_EOD 60 s) / LandPract query** | "
          f"**{rows[1][3] / t_query:.0f}x** |")
    print(f"| LandASAP worst median above, as a share of the 1 s CMA epoch | {worst * 100:.0f} % |")
    print(f"| LandPract database build ({len(db.checkpoints)} checkpoints, "
          f"{len(db.entries)} trajectories; once per route) | {t_build:.1f} s |")
    print(f"| parachute descent from cruise (RK4 at "
          f"{lc.parachute.integration_step_s} s) | {t_chute * 1e3:.2f} ms |")
    print(f"| mission build / site lists / CityPlanner lattice (once per process) | "
          f"{t_mission:.1f} s / {t_sites:.1f} s / {t_planner:.1f} s |")


if __name__ == "__main__":
    main()
