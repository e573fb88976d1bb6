"""The contingency planning's share of a fault flight's wall time: compiled planner against the
reference one, interleaved in one process.

The flight is ``uascma fly --policy map-mdp --p-obs 0.8 --battery P --random-faults --seed 3
--json`` (a spall at 166 s, the jam at 184.3 s, LandPract, LandASAP and Terminate at 187 s),
flown here through the command line's own ``main`` (its JSON's ``wall_s``). Each repeat flies
it once with the city planner compiled (:mod:`uascma.hifi.world.lattice_kernels`, the raster's
geofence candidates) and once with the reference planner (``compiled=False``: SciPy's Dijkstra
on the box graphs, bound after bound, the exact geofence test on every point: the path before
the compiled search), in alternating order, each with a fresh planner (the flight's first
query in the process, as in a fresh ``uascma fly``). Timed inside the flight: the LandASAP
site query (``plan_landasap``: the footprint, the ranking of the sites, the planner's queries)
and the parachute descent of Terminate; their sum over ``wall_s`` is the share. The flights
must give the same JSON (wall times aside), which is checked.

Usage::

    python benchmarks/bench_contingency.py [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import os
import platform
import statistics
import time

ARGV = "fly --policy map-mdp --p-obs 0.8 --battery P --random-faults --seed 3 --json".split()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="one repeat (the suite's smoke run)")
    args = ap.parse_args()
    repeats = 1 if args.quick else args.repeats

    import uascma.cma.executive as ex
    from uascma.cli.app import main as cli_main
    from uascma.hifi import mission as mission_mod
    from uascma.hifi.world import planner as planner_mod

    timers: dict[str, float] = {}

    def timed(name: str, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                timers[name] = timers.get(name, 0.0) + time.perf_counter() - t0

        return wrapper

    ex.plan_landasap = timed("landasap", ex.plan_landasap)
    ex.parachute_descent = timed("parachute", ex.parachute_descent)
    original_init = planner_mod.CityPlanner.__init__
    mode = {"compiled": True}

    def init(self, *a, compiled=None, **k):
        original_init(self, *a, compiled=mode["compiled"], **k)

    planner_mod.CityPlanner.__init__ = init  # type: ignore[method-assign]

    def fly(compiled: bool) -> dict:
        mode["compiled"] = compiled
        timers.clear()
        # a fresh planner each flight (the mission's and the landing context's are kept per
        # process): the mission is loaded again from its cache, before the flight's clock
        mission_mod._mission_cached.cache_clear()
        ex._CONTEXTS.clear()
        gc.collect()  # the last flight's mission and planner, freed before this one's clock
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            cli_main(ARGV)
        doc = json.loads(buf.getvalue())
        return {"doc": doc, "wall_s": doc["wall_s"], **timers}

    load0 = os.getloadavg()
    fly(True)  # warm: kernels, caches, imports
    fly(False)
    runs: dict[bool, list[dict]] = {True: [], False: []}
    for r in range(repeats):
        for compiled in ((True, False) if r % 2 == 0 else (False, True)):
            runs[compiled].append(fly(compiled))
    load1 = os.getloadavg()

    def strip(doc: dict) -> dict:
        return {k: v for k, v in doc.items() if k not in ("wall_s", "realtime_factor")}

    same = all(strip(a["doc"]) == strip(runs[True][0]["doc"])
               for a in runs[True] + runs[False])
    print(f"# bench_contingency: Python {platform.python_version()}, {repeats} flights each, "
          f"interleaved; load average {load0[0]:.2f} -> {load1[0]:.2f}")
    print("| planner | flight `wall_s` (s) | LandASAP site query (ms) | parachute descent (ms) "
          "| share of the flight |")
    print("|---|---:|---:|---:|---:|")
    for compiled, label in ((False, "reference (SciPy box search, exact geofence test)"),
                            (True, "compiled (lattice_kernels, raster candidates)")):
        rs = runs[compiled]
        wall = statistics.median(r["wall_s"] for r in rs)
        la = statistics.median(r.get("landasap", 0.0) for r in rs)
        pa = statistics.median(r.get("parachute", 0.0) for r in rs)
        share = statistics.median((r.get("landasap", 0.0) + r.get("parachute", 0.0))
                                  / r["wall_s"] for r in rs)
        print(f"| {label} | {wall:.4f} | {la * 1e3:.1f} | {pa * 1e3:.2f} | {share:.1%} |")
    print(f"same flights: {same}")
    assert same, "the compiled planner's flight differs from the reference's"


if __name__ == "__main__":
    main()
