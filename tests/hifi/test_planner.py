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
