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
