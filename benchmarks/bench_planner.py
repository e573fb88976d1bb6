"""The city planner's first query in a process: the box search against the whole lattice.

A process's first LandASAP re-plan used to build everything the planner derives from its fence
raster: the free lattice nodes (SciPy's maximum filter over the whole raster), the whole
lattice's graph (770,880 nodes, 5.3 million edges on the default mission) and the geofences
(every footprint of the city buffered by the clearance). Now a bounded search builds the graph
of its box alone (:meth:`uascma.hifi.world.planner.CityPlanner.box_graph`), the free nodes are
the maximum over each node's window only (:func:`uascma.hifi.world.planner.window_max`), and
the geofences come with the mission from its cache. Since then the search is compiled
(:mod:`uascma.hifi.world.lattice_kernels`: one Dijkstra over the implicit lattice, pruned to the
first bound, no graph built). This measures each piece both ways in one process, on the default
mission and the emergency queries of its nominal plan (every 20 s of the cruise, to a node 100
to 400 m away), and checks the paths are the same (whole graph, box, compiled).

Usage::

    python benchmarks/bench_planner.py [--repeats 5] [--queries 8]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import numpy as np


def _median(fn, repeats: int) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--queries", type=int, default=8)
    args = ap.parse_args()

    import shapely
    from scipy import ndimage
    from scipy.sparse.csgraph import dijkstra

    from uascma.hifi.config import load_config
    from uascma.hifi.mission import build_mission
    from uascma.hifi.world.planner import CityPlanner, lattice_graph, window_max

    load = os.getloadavg()
    mission = build_mission(load_config())
    planner = mission.city_planner
    st, fence, city = planner.settings, planner.fence, planner.city
    k = math.ceil(0.75 * st.grid_m / st.raster_m)
    ix = np.clip(((planner.xs - fence.x0_m) / fence.res_m).astype(int), 0,
                 fence.heights_m.shape[0] - 1)
    iy = np.clip(((planner.ys - fence.y0_m) / fence.res_m).astype(int), 0,
                 fence.heights_m.shape[1] - 1)

    def filtered() -> np.ndarray:
        fmax = ndimage.maximum_filter(fence.heights_m, size=2 * k + 1, mode="nearest")
        return fmax[np.ix_(ix, iy)]

    rows = []
    t_old, a = _median(filtered, args.repeats)
    t_new, b = _median(lambda: window_max(fence.heights_m, ix, iy, k), args.repeats)
    assert np.array_equal(a, b)
    rows.append(("free nodes: maximum filter of the whole raster / window maxima", t_old, t_new))

    t_old, _ = _median(lambda: shapely.buffer(np.array(city.polygons, dtype=object),
                                              st.clearance_m, quad_segs=4), args.repeats)
    _, coords, offsets = shapely.to_ragged_array(city.geofences(st.clearance_m))
    t_new, _ = _median(lambda: shapely.from_ragged_array(shapely.GeometryType.POLYGON, coords,
                                                         offsets), args.repeats)
    rows.append((f"geofences: buffer {len(city.polygons):,} footprints / read them back", t_old,
                 t_new))

    # emergency queries: from the nominal plan every 20 s towards a node 100-400 m away
    rng = np.random.default_rng(0)
    pos = mission.plan.positions
    free = planner.free
    queries = []
    for t in np.linspace(60, 280, args.queries):
        p = pos[min(int(t / mission.plan.dt_s), len(pos) - 1)]
        s = planner._entry(p, "s")
        i, j, kk = np.unravel_index(s, planner.shape)
        for _ in range(100):
            di, dj = rng.integers(-40, 41, size=2)
            c = (int(np.clip(i + di, 0, planner.shape[0] - 1)),
                 int(np.clip(j + dj, 0, planner.shape[1] - 1)), int(kk))
            if free[c] and 10 <= math.hypot(di, dj) <= 40:
                queries.append((s, int(planner.idx[c])))
                break
    t_graph, whole = _median(lambda: lattice_graph(free, st), 1)
    old_ts, new_ts, ref_ts, comp_ts, same = [], [], [], [], 0
    compiled = CityPlanner(city, st, (planner.lo[0], planner.lo[1], planner.hi[0],
                                      planner.hi[1]), fence=fence, compiled=True)
    for s, d in queries:
        limit = planner.lower_bound(s, d) * (1.0 + 1e-9) + 1e-6
        t0 = time.perf_counter()
        dist, pred = dijkstra(whole, directed=True, indices=s, return_predecessors=True,
                              limit=limit)
        old_ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        found = planner._search(s, d, limit)
        new_ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        staged = found
        if staged is None:  # the reference's next bounds, as CityPlanner.plan_uncached tries them
            span = float(np.linalg.norm(planner._node_position(d) - planner._node_position(s)))
            for bound in sorted({max(3.0 * span + 500.0, limit), np.inf}):
                staged = planner._search(s, d, bound)
                if staged is not None:
                    break
        ref_ts.append(time.perf_counter() - t0 + new_ts[-1])
        t0 = time.perf_counter()
        fast, _ = compiled._search_compiled(s, d)
        comp_ts.append(time.perf_counter() - t0)
        if found is None:  # farther than the bound: the compiled search's path, unbounded
            _, upred = dijkstra(whole, directed=True, indices=s, return_predecessors=True)
            chain = [d]
            while chain[-1] != s:
                chain.append(int(upred[chain[-1]]))
            same += bool(not np.isfinite(dist[d]) and fast is not None
                         and np.array_equal(planner.idx[fast], np.array(chain[::-1])))
            continue
        chain = [d]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        same += bool(np.array_equal(planner.idx[found], np.array(chain[::-1]))
                     and fast is not None and np.array_equal(planner.idx[fast], planner.idx[found]))
    rows.append((f"graph: the whole lattice's ({whole.shape[0]:,} nodes) / none", t_graph, 0.0))
    rows.append((f"search within the lower bound, median of {len(queries)}: whole graph / box",
                 statistics.median(old_ts), statistics.median(new_ts)))
    rows.append((f"the query's search, median of {len(queries)}: SciPy's, bound after bound / "
                 "compiled lattice search", statistics.median(ref_ts), statistics.median(comp_ts)))
    first_old = rows[0][1] + rows[1][1] + t_graph + old_ts[0]
    first_new = rows[0][2] + rows[1][2] + comp_ts[0]
    rows.append(("a process's first query, these pieces summed (the compiled search's first, "
                 "its arrays made)", first_old, first_new))

    print(f"# bench_planner: Python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {load[0]:.2f} -> {os.getloadavg()[0]:.2f}")
    print("| piece | before (s) | now (s) | ratio |")
    print("|---|---:|---:|---:|")
    for name, old, new in rows:
        ratio = f"{old / new:.0f}x" if new > 0 else "-"
        print(f"| {name} | {old:.4f} | {new:.4f} | {ratio} |")
    print(f"same paths: {same} of {len(queries)}")
    assert same == len(queries), "a box or compiled search found another path"


if __name__ == "__main__":
    main()
