"""The city planner's query: the bounded searches return the unbounded search's path, the
lattice lower bound is one, and a repeated query is answered from memory with the same
trajectory (or the same error)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from uascma.errors import ConfigError


@pytest.fixture(scope="module")
def planner(mission):
    return mission.city_planner


def _free_points(planner, rng, n):
    """Positions of free lattice nodes at least 40 m above their column's fence."""
    free = np.flatnonzero(planner.free.ravel())
    out = []
    while len(out) < n:
        p = planner._node_position(int(free[rng.integers(len(free))]))
        col = planner.fence.height_at(np.array([p[0]]), np.array([p[1]]))[0]
        if p[2] >= col + 40.0:
            out.append(p)
    return out


def _chain(pred, s, d):
    c = [d]
    while c[-1] != s:
        c.append(int(pred[c[-1]]))
    return c[::-1]


def test_bounded_search_returns_the_unbounded_path(planner):
    rng = np.random.default_rng(7)
    pts = _free_points(planner, rng, 16)
    n_tight = n_compared = 0
    for a, b in zip(pts[::2], pts[1::2], strict=True):
        b = a + (b - a) * rng.uniform(0.05, 0.6)  # emergency-landing distances: tens to 400 m
        b[2] = a[2]
        try:
            traj = planner.plan_uncached(a, b, kind="emergency")
        except ConfigError:
            continue
        s, d = planner._entry(a, "s"), planner._entry(b, "d")
        dist, pred = dijkstra(planner.graph, directed=True, indices=s, return_predecessors=True)
        full = np.array([planner._node_position(n) for n in _chain(pred, s, d)])
        np.testing.assert_array_equal(traj.meta["lattice_m"], full)
        n_compared += 1
        lb = planner.lower_bound(s, d)
        assert lb <= dist[d] * (1 + 1e-12)
        n_tight += bool(dist[d] <= lb * (1 + 1e-9) + 1e-6)
    assert n_compared >= 6 and n_tight >= 2  # the tight first bound answers some of them


def test_lower_bound_is_the_octile_distance_plus_the_climb_cost(planner):
    st = planner.settings
    a = int(planner.idx[3, 4, 0])
    b = int(planner.idx[10, 6, 2])  # 7 and 2 columns apart, 2 layers up
    expected = st.grid_m * (5 + 2 * np.sqrt(2.0)) + 2 * st.layer_m * st.climb_cost_factor
    assert planner.lower_bound(a, b) == pytest.approx(expected, rel=1e-12)
    assert planner.lower_bound(b, a) == planner.lower_bound(a, b)


def test_a_repeated_query_is_answered_from_memory(planner):
    rng = np.random.default_rng(3)
    a, b = _free_points(planner, rng, 2)
    b = a + (b - a) * 0.2
    v = np.array([3.0, -1.0, 0.0])
    first = planner.plan(a, b, initial_velocity_m_s=v, kind="emergency")
    hits = planner.memo_hits
    again = planner.plan(a.copy(), b.copy(), initial_velocity_m_s=v.copy(), kind="emergency")
    assert planner.memo_hits == hits + 1
    np.testing.assert_array_equal(first.samples, again.samples)
    assert again.samples is not first.samples and again.kind == "emergency"
    first.samples[:] = 0.0  # a caller's copy: the memory keeps its own
    third = planner.plan(a, b, initial_velocity_m_s=v, kind="emergency")
    np.testing.assert_array_equal(third.samples, again.samples)
    fresh = planner.plan_uncached(a, b, initial_velocity_m_s=v, kind="emergency")
    np.testing.assert_array_equal(fresh.samples, again.samples)
    # another velocity is another query
    planner.plan(a, b, initial_velocity_m_s=v * 0.5, kind="emergency")
    assert planner.memo_hits == hits + 2


def test_a_failed_query_fails_again_from_memory(planner):
    inside = np.array([*planner.lo - 50.0, 60.0])  # outside the planning region
    b = np.array([*(planner.lo + planner.hi) / 2, 60.0])
    msgs = []
    for _ in range(2):
        with pytest.raises(ConfigError) as e:
            planner.plan(inside, b, key_prefix="landasap")
        msgs.append((str(e.value), e.value.key))
    assert msgs[0] == msgs[1] and msgs[0][1] == "landasap.start"


def test_a_bounded_search_on_its_box_is_the_whole_lattice_search_step_for_step(planner):
    """Dijkstra within a limit on the box's graph gives every node of the box the distance and
    the predecessor it gets on the whole lattice's graph, and no node outside the box is
    reached on the whole graph (so the path found, ties included, is the same)."""
    rng = np.random.default_rng(11)
    free = np.flatnonzero(planner.free.ravel())
    checked = 0
    for _ in range(12):
        s = int(free[rng.integers(len(free))])
        limit = float(rng.choice([25.0, 60.0, 140.0, 333.3]))
        whole, whole_pred = dijkstra(planner.graph, directed=True, indices=s,
                                     return_predecessors=True, limit=limit)
        graph, lo, shape = planner.box_graph(s, limit)
        at = np.array(np.unravel_index(s, planner.shape)) - lo
        sb = int(np.ravel_multi_index(tuple(at), shape))
        box, box_pred = dijkstra(graph, directed=True, indices=sb, return_predecessors=True,
                                 limit=limit)
        # the box's nodes in the whole lattice's numbering
        ii, jj, kk = np.unravel_index(np.arange(graph.shape[0]), shape)
        ids = planner.idx[ii + lo[0], jj + lo[1], kk + lo[2]]
        reached = np.isfinite(whole)
        assert set(np.flatnonzero(reached)) <= set(ids.tolist())
        np.testing.assert_array_equal(box, whole[ids])
        got = np.where(box_pred >= 0, ids[np.maximum(box_pred, 0)], box_pred)
        np.testing.assert_array_equal(got, whole_pred[ids])
        checked += int(reached.sum())
    assert checked > 1000


def test_window_max_is_scipys_maximum_filter_sampled():
    from scipy import ndimage

    from uascma.hifi.world.planner import window_max

    rng = np.random.default_rng(5)
    for shape, k in (((40, 31), 1), ((17, 60), 4), ((5, 5), 7), ((64, 64), 0)):
        h = np.round(rng.exponential(20.0, size=shape), 1) * (rng.random(shape) < 0.4)
        ix = np.sort(rng.integers(0, shape[0], size=9))
        iy = rng.integers(0, shape[1], size=7)
        ref = ndimage.maximum_filter(h, size=2 * k + 1, mode="nearest")[np.ix_(ix, iy)]
        np.testing.assert_array_equal(window_max(h, ix, iy, k), ref)


def test_the_free_lattice_is_the_maximum_filtered_fence(planner):
    """The mission's free nodes as the maximum filter of the whole fence raster gives them."""
    import math

    from scipy import ndimage

    st, fence = planner.settings, planner.fence
    k = math.ceil(0.75 * st.grid_m / st.raster_m)
    fmax = ndimage.maximum_filter(fence.heights_m, size=2 * k + 1, mode="nearest")
    gx, gy = np.meshgrid(planner.xs, planner.ys, indexing="ij")
    ix = np.clip(((gx - fence.x0_m) / fence.res_m).astype(int), 0, fmax.shape[0] - 1)
    iy = np.clip(((gy - fence.y0_m) / fence.res_m).astype(int), 0, fmax.shape[1] - 1)
    expected = planner.zs[None, None, :] >= fmax[ix, iy][:, :, None]
    np.testing.assert_array_equal(planner.free, expected)
    assert 0 < planner.free.mean() < 1


# ---- the compiled lattice search (uascma.hifi.world.lattice_kernels) ----------------------


def _twins(planner):
    """A compiled and a reference (SciPy) planner over the mission planner's region and fence."""
    from uascma.hifi.world.planner import CityPlanner

    box = (planner.lo[0], planner.lo[1], planner.hi[0], planner.hi[1])
    return (CityPlanner(planner.city, planner.settings, box, fence=planner.fence, compiled=True),
            CityPlanner(planner.city, planner.settings, box, fence=planner.fence,
                        compiled=False))


def _reference_search(ref, s, d):
    """The reference path: SciPy's Dijkstra within the bounds plan_uncached tries in turn."""
    span = float(np.linalg.norm(ref._node_position(d) - ref._node_position(s)))
    tight = ref.lower_bound(s, d) * (1.0 + 1e-9) + 1e-6
    for limit in sorted({tight, max(3.0 * span + 500.0, tight), np.inf}):
        found = ref._search(s, d, limit)
        if found is not None:
            return found
    return None


@pytest.fixture(scope="module")
def twins(planner):
    return _twins(planner)


def test_the_compiled_search_finds_scipys_path_node_for_node(twins):
    """Hundreds of queries from free nodes to free nodes 0 to 60 columns and 0 to 4 layers
    away, and a few across the whole region (the unbounded stage): the compiled search's path
    is SciPy's, node for node, or it reports a tie (then the planner asks SciPy)."""
    new, ref = twins
    rng = np.random.default_rng(2024)
    free = ref.free
    nodes = np.flatnonzero(free.ravel())
    compared = ties = 0
    for q in range(420):
        s = int(nodes[rng.integers(len(nodes))])
        if q % 60 == 59:  # anywhere: across the region
            d = int(nodes[rng.integers(len(nodes))])
        else:
            i, j, k = np.unravel_index(s, ref.shape)
            r = (3, 15, 60)[q % 3]
            di, dj = rng.integers(-r, r + 1, size=2)
            c = (int(np.clip(i + di, 0, ref.shape[0] - 1)),
                 int(np.clip(j + dj, 0, ref.shape[1] - 1)),
                 int(np.clip(k + rng.integers(-4, 5), 0, ref.shape[2] - 1)))
            if not free[c]:
                continue
            d = int(ref.idx[c])
        found, tie = new._search_compiled(s, d)
        if tie:
            ties += 1
            continue
        expected = _reference_search(ref, s, d)
        if expected is None:
            assert found is None
        else:
            assert found is not None
            for a, b in zip(found, expected, strict=True):
                np.testing.assert_array_equal(a, b)
        compared += 1
    assert compared >= 250 and ties <= compared // 20
    assert new.tie_fallbacks == ties


def test_the_compiled_planner_plans_the_reference_trajectories(twins, planner):
    """Whole emergency plans (braking leg, entry and exit columns, search, shortcutting,
    smoothing) from both planners: the same samples and waypoints, bit for bit."""
    new, ref = twins
    rng = np.random.default_rng(17)
    pts = _free_points(planner, rng, 24)
    planned = 0
    for a, b in zip(pts[::2], pts[1::2], strict=True):
        b = a + (b - a) * rng.uniform(0.05, 0.5)
        b[2] = max(b[2] - rng.uniform(0.0, 30.0), 35.0)
        v = rng.normal(0.0, 4.0, size=3)
        v[2] = 0.0
        got = []
        for p in (new, ref):
            try:
                got.append(p.plan_uncached(a, b, initial_velocity_m_s=v, kind="emergency"))
            except ConfigError as e:
                got.append((str(e), e.key))
        if isinstance(got[0], tuple):
            assert got[0] == got[1]
            continue
        np.testing.assert_array_equal(got[0].samples, got[1].samples)
        np.testing.assert_array_equal(got[0].meta["waypoints_m"], got[1].meta["waypoints_m"])
        np.testing.assert_array_equal(got[0].meta["lattice_m"], got[1].meta["lattice_m"])
        planned += 1
    assert planned >= 6


def test_the_compiled_columns_are_the_free_lattice(twins):
    """The column tops the compiled search computed on demand give the free nodes of the
    whole-raster computation (``CityPlanner.free``)."""
    new, ref = twins
    new._search_compiled(int(ref.idx[40, 40, 3]), int(ref.idx[70, 90, 5]))
    lat = new._lattice
    known = lat.known.astype(bool)
    assert known.sum() > 500
    expected = ref.free[known]
    np.testing.assert_array_equal(new.zs[None, :] >= lat.top[known][:, None], expected)


def test_the_interpreted_kernel_is_the_compiled_one(twins):
    """The kernel's source run as plain Python gives the compiled kernel's paths."""
    from uascma.hifi.vehicle.kernel_paths import interpreted_twin
    from uascma.hifi.world import lattice_kernels
    from uascma.hifi.world.planner import CityPlanner

    new, ref = twins
    py = CityPlanner(ref.city, ref.settings, (ref.lo[0], ref.lo[1], ref.hi[0], ref.hi[1]),
                     fence=ref.fence, compiled=True)
    twin = interpreted_twin(lattice_kernels)
    rng = np.random.default_rng(4)
    nodes = np.flatnonzero(ref.free.ravel())
    for _ in range(4):
        s = int(nodes[rng.integers(len(nodes))])
        i, j, k = np.unravel_index(s, ref.shape)
        c = (int(np.clip(i + 6, 0, ref.shape[0] - 1)), int(np.clip(j - 4, 0, ref.shape[1] - 1)),
             int(k))
        if not ref.free[c]:
            continue
        d = int(ref.idx[c])
        a, _ = new._search_compiled(s, d)
        import uascma.hifi.world.lattice_kernels as lk

        compiled_kernel = lk.shortest_path
        try:
            lk.shortest_path = twin.shortest_path
            b, _ = py._search_compiled(s, d)
        finally:
            lk.shortest_path = compiled_kernel
        assert (a is None) == (b is None)
        if a is not None:
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)


def test_a_tie_on_the_path_is_reported():
    """A wall across the middle of a one-layer lattice, the ends on its axis: the two ways
    round are mirror images, equally long to the last bit, so the predecessor rule ties (the
    order of SciPy's heap would decide) and the kernel says so."""
    from uascma.hifi.records import Lattice, Search
    from uascma.hifi.world.lattice_kernels import shortest_path

    n = 9
    heights = np.zeros((n, n))
    heights[4, 3:6] = 100.0
    lat = Lattice(heights=heights, ix=np.arange(n, dtype=np.int64),
                  iy=np.arange(n, dtype=np.int64), k=0, zs=np.array([30.0]),
                  top=np.zeros((n, n)), known=np.zeros((n, n), dtype=np.int64))
    work = Search(dist=np.empty(n * n), stamp=np.zeros(n * n, dtype=np.int64),
                  heap=np.empty(n * n, dtype=np.int64), pos=np.empty(n * n, dtype=np.int64))
    w = (10.0, 10.0 * np.sqrt(2.0), 20.0)
    assert shortest_path(lat, work, n, n, 1, 4 * n + 0, 4 * n + 8, *w, np.inf, 1) == -1
    # within the straight route's length the wall is in the way: not reached within the bound
    assert shortest_path(lat, work, n, n, 1, 4 * n + 0, 4 * n + 8, *w, 80.0 + 1e-6, 4) == 0
    # reached at the bound itself: not sure of the path
    assert shortest_path(lat, work, n, n, 1, 0, 8, *w, 80.0, 5) == -2
    assert shortest_path(lat, work, n, n, 1, 0, 8, *w, 80.0 + 1e-6, 6) == 9
    # off the axis the way round one side is shorter: a path, from s to d
    got = shortest_path(lat, work, n, n, 1, 2 * n + 0, 3 * n + 8, *w, np.inf, 2)
    assert got > 0 and work.heap[0] == 2 * n and work.heap[got - 1] == 3 * n + 8
    # a walled-in destination: unreachable
    heights[:] = 0.0
    heights[6:9, 6:9] = 100.0
    heights[7, 7] = 0.0
    lat.known[:] = 0
    assert shortest_path(lat, work, n, n, 1, 0, 7 * n + 7, *w, np.inf, 3) == 0


def test_a_tie_falls_back_to_scipys_search(planner, monkeypatch):
    """When the kernel reports a tie, the planner plans with SciPy's search: the reference
    trajectory, and the fallback counted."""
    from uascma.hifi.world import lattice_kernels

    new, ref = _twins(planner)
    monkeypatch.setattr(lattice_kernels, "shortest_path", lambda *a: -1)
    rng = np.random.default_rng(9)
    a, b = _free_points(planner, rng, 2)
    b = a + (b - a) * 0.3
    got = new.plan_uncached(a, b, kind="emergency")
    want = ref.plan_uncached(a, b, kind="emergency")
    np.testing.assert_array_equal(got.samples, want.samples)
    assert new.tie_fallbacks == 1


def test_the_raster_prefilter_finds_the_exact_violations(twins):
    """The compiled planner's geofence check (exact test only below the fence raster) gives
    the exact test's indices: random points over the region, many close around buildings and
    their roofs, some outside the raster, with and without exempt buildings."""
    new, ref = twins
    assert new._raster_covers
    city, st = ref.city, ref.settings
    rng = np.random.default_rng(31)
    n = 60_000
    lo, hi = ref.lo - 20.0, ref.hi + 20.0
    pts = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                           rng.uniform(0.0, 130.0, n)])
    # and points just around the geofences' edges and tops
    near = rng.choice(len(city.polygons), 2000)
    for b in near[:1000]:
        x0, y0, x1, y1 = city.polygons[b].bounds
        m = st.clearance_m + 1.5
        q = np.column_stack([rng.uniform(x0 - m, x1 + m, 20), rng.uniform(y0 - m, y1 + m, 20),
                             city.heights_m[b] + st.vertical_clearance_m
                             + rng.uniform(-1.0, 1.0, 20)])
        pts = np.vstack([pts, q])
    for exempt in ((), tuple(int(b) for b in near[:5])):
        want = city.geofence_violations(pts, st.clearance_m, st.vertical_clearance_m,
                                        exempt=exempt)
        got = new._violations(pts, exempt)
        np.testing.assert_array_equal(got, want)
        assert len(want) > 1000


def test_the_acceleration_passes_are_the_numpy_scalar_loops():
    """time_parametrize's forward and backward passes on Python floats give, bit for bit, the
    loops over NumPy scalars they replaced (random speed limits, segment lengths, starts)."""
    from uascma.hifi.vehicle.trajectory import _accel_passes

    rng = np.random.default_rng(8)
    for n in (2, 3, 17, 400, 2500):
        for _ in range(5):
            vmax = np.minimum(rng.uniform(0.0, 12.0, n), rng.exponential(6.0, n))
            dl = rng.uniform(0.3, 0.7, n - 1) * (rng.random(n - 1) < 0.97)
            a = float(rng.choice([2.0, 3.0, rng.uniform(0.5, 4.0)]))
            v = vmax.copy()
            v[0] = min(max(float(rng.uniform(-1.0, 10.0)), 0.0), vmax[0])
            v[-1] = 0.0
            want = v.copy()
            for i in range(1, n):
                want[i] = min(want[i], np.sqrt(want[i - 1] ** 2 + 2 * a * dl[i - 1]))
            for i in range(n - 2, -1, -1):
                want[i] = min(want[i], np.sqrt(want[i + 1] ** 2 + 2 * a * dl[i]))
            got = np.array(_accel_passes(v.tolist(), dl.tolist(), a))
            np.testing.assert_array_equal(got, want)
