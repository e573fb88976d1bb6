"""Flight plans over the city: 3-D graph search, line-of-sight shortcutting, smoothing.

:class:`CityPlanner` builds the lattice once for a region and answers many queries (delivery,
or emergency landings from mid-flight onto a rooftop); :func:`plan_delivery` is the one-off.

1. A lattice of nodes every ``grid_m`` horizontally on altitude layers every ``layer_m`` from
   ``min_altitude_m`` to the ceiling ``ceiling_m``; a node is free if it clears the geofences
   (buildings buffered by clearance + planning margin, roofs + vertical clearance + margin) over a
   square of half-width 0.75 grid around it.
2. Dijkstra (scipy.sparse.csgraph) over the 8-connected layers plus vertical edges, cost =
   horizontal length + ``climb_cost_factor`` x vertical length. The search is bounded
   (``limit``): first by the lattice distance's lower bound (octile horizontally, climb cost
   vertically: :meth:`CityPlanner.lower_bound`), which is the distance itself whenever the
   straight lattice route is free, as it is for nearly every emergency landing; then by
   3 x the straight-line span + 500 m; then unbounded. Below its bound Dijkstra settles the
   same nodes in the same order, so every bound that reaches the destination returns the same
   path (nodes at exactly equal distances are ordered by scipy's heap, whose structure a bound
   could change in principle: a test checks the paths against the unbounded search). A bounded
   search runs on the graph of the box of nodes within its bound's reach
   (:meth:`CityPlanner.box_graph`: the same search step for step, on thousands of nodes instead
   of the lattice's hundreds of thousands, so a process's first emergency landing does not
   build the whole graph); only an unbounded one builds and searches the whole lattice.
   That is the reference (``compiled=False``). Compiled, the planner searches the implicit
   lattice (:mod:`uascma.hifi.world.lattice_kernels`: no graph, one search pruned to the first
   bound, then one without) and walks the path back by the rule scipy's search follows, so it
   finds scipy's path; where that rule ties (the heap's order would decide) it asks scipy.
3. The path is start (-> a straight braking leg when the plan starts mid-flight) -> straight
   up or down to the first free layer -> lattice path -> straight down to the destination; then
   greedy line-of-sight shortcutting on a 2 m raster of the inflated geofences, then
   :func:`uascma.hifi.vehicle.trajectory.time_parametrize` (corner smoothing, speed profile at the
   cruise speed), and a final exact check against the geofences.

A planner remembers its latest answers (:data:`MEMO_SIZE`, keyed by the exact query): the
flights of a Monte Carlo campaign share their scenarios across policies and P_o (common random
numbers), so the same LandASAP query from the same state recurs, and is answered from memory
with the trajectory (a copy) or the error of the first time.

SciPy (``sparse``, ``csgraph``) is imported where the planner first plans, not at module top:
a flight that flies a cached mission never plans, and need not import it (BENCHMARKS.md,
start-up). The free nodes need no SciPy (:func:`window_max`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from uascma.compiled import use_compiled
from uascma.errors import ConfigError
from uascma.hifi.records import Lattice, Search
from uascma.hifi.vehicle.flight import HeightMap
from uascma.hifi.vehicle.trajectory import Trajectory, time_parametrize
from uascma.hifi.world.city import City
from uascma.validate import check_size

#: answers a :class:`CityPlanner` keeps: a paper-size campaign (2100 flights) asks about 1,250
#: distinct queries, 400 or so per battery health, whose flights share scenarios; an answer
#: holds about 66 kB on average (a landing trajectory at 20 Hz), so the memory stays under
#: ~70 MB per process
MEMO_SIZE = 1024


@dataclass(frozen=True)
class PlannerSettings:
    """Planner settings (units in the names): ``[planner]`` of ``configs/hifi.toml``, where the
    numbers and their sources are."""

    grid_m: float
    layer_m: float
    min_altitude_m: float
    ceiling_m: float
    clearance_m: float
    vertical_clearance_m: float
    planning_margin_m: float
    climb_cost_factor: float
    cruise_speed_m_s: float
    climb_speed_m_s: float
    descent_speed_m_s: float
    accel_m_s2: float
    lateral_accel_m_s2: float
    smoothing_m: float
    raster_m: float


def _los_free(a: np.ndarray, b: np.ndarray, fence: HeightMap, step_m: float = 1.0) -> bool:
    n = max(math.ceil(np.linalg.norm(b - a) / step_m), 1)
    s = np.linspace(0.0, 1.0, n + 1)
    p = a[None, :] * (1 - s[:, None]) + b[None, :] * s[:, None]
    return bool(np.all(p[:, 2] >= fence.height_at(p[:, 0], p[:, 1])))


def _shortcut(path: np.ndarray, fence: HeightMap) -> np.ndarray:
    out = [path[0]]
    i = 0
    n = len(path)
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not _los_free(path[i], path[j], fence):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def window_max(heights: np.ndarray, ix: np.ndarray, iy: np.ndarray, k: int) -> np.ndarray:
    """(len(ix), len(iy)): the maximum of ``heights`` over the square of half-width ``k``
    cells around each cell (``ix[a]``, ``iy[b]``), the edges extended by their nearest cell.
    Equal, value for value, to ``scipy.ndimage.maximum_filter(heights, size=2 k + 1,
    mode="nearest")[np.ix_(ix, iy)]`` (a maximum is exact, and the square's is the maximum of
    its rows' maxima), computed on the sampled cells alone and without SciPy."""
    n0, n1 = heights.shape
    rows = heights[np.clip(ix, 0, n0 - 1)]
    for d in range(1, k + 1):
        np.maximum(rows, heights[np.clip(ix - d, 0, n0 - 1)], out=rows)
        np.maximum(rows, heights[np.clip(ix + d, 0, n0 - 1)], out=rows)
    out = rows[:, np.clip(iy, 0, n1 - 1)]
    for d in range(1, k + 1):
        np.maximum(out, rows[:, np.clip(iy - d, 0, n1 - 1)], out=out)
        np.maximum(out, rows[:, np.clip(iy + d, 0, n1 - 1)], out=out)
    return out


def lattice_graph(free: np.ndarray, settings: PlannerSettings):
    """The edges between the free nodes of a lattice block ``free`` (nx, ny, nz) as a CSR
    matrix, both directions: the 8 horizontal neighbours of a layer (``grid_m`` straight,
    ``grid_m`` sqrt 2 diagonal) and the layer above and below (``layer_m`` x
    ``climb_cost_factor``). Nodes are numbered in C order of (i, j, k)."""
    g = settings.grid_m
    nx, ny, nz = free.shape
    idx = np.arange(free.size).reshape(free.shape)
    rows, cols, wts = [], [], []
    for di, dj, dk in ((1, 0, 0), (0, 1, 0), (1, 1, 0), (1, -1, 0), (0, 0, 1)):
        sa = (slice(max(0, -di), nx - max(0, di)), slice(max(0, -dj), ny - max(0, dj)),
              slice(0, nz - dk))
        sb = (slice(max(0, di), nx - max(0, -di) or None),
              slice(max(0, dj), ny - max(0, -dj) or None), slice(dk, None))
        ok = free[sa] & free[sb]
        w = (g * math.hypot(di, dj)) if dk == 0 else settings.layer_m * settings.climb_cost_factor
        rows.append(idx[sa][ok])
        cols.append(idx[sb][ok])
        wts.append(np.full(int(ok.sum()), w))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    weights = np.concatenate(wts)
    from scipy.sparse import coo_matrix

    return coo_matrix((np.concatenate([weights, weights]),
                       (np.concatenate([r, c]), np.concatenate([c, r]))),
                      shape=(idx.size, idx.size)).tocsr()


class CityPlanner:
    """Reusable 3-D planner over one region of a city (the lattice and graph are built once).

    ``bbox_m`` (x0, y0, x1, y1) m local: the region searched. Queries (:meth:`plan`) cost a
    Dijkstra, the shortcutting and the smoothing; the fence raster and the graph are shared, so
    pre-planning many emergency trajectories (checkpoints x landing sites) stays cheap.
    ``fence``: the inflated-geofence raster of this city, settings and box, if already made
    (:mod:`uascma.hifi.mission_cache` keeps it on disk); else it is rasterised here.
    ``compiled`` (:func:`uascma.compiled.use_compiled`): search the lattice with the compiled
    kernel (:mod:`uascma.hifi.world.lattice_kernels`: no graph built, one search, SciPy asked
    only where the kernel cannot tell a tie apart) or, interpreted, with SciPy's Dijkstra over
    the box graphs (the reference); both give the same paths.
    """

    def __init__(self, city: City, settings: PlannerSettings,
                 bbox_m: tuple[float, float, float, float] | None = None,
                 fence: HeightMap | None = None, *, compiled: bool | None = None):
        self.city = city
        self.settings = st = settings
        if bbox_m is None:
            b = np.array([p.bounds for p in city.polygons])
            bbox_m = (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())
        lo = np.array(bbox_m[:2], dtype=float)
        hi = np.array(bbox_m[2:], dtype=float)
        self.lo, self.hi = lo, hi
        m = st.planning_margin_m
        g = st.grid_m
        n_nodes = (max(int((hi[0] - lo[0]) // g), 0) * max(int((hi[1] - lo[1]) // g), 0)
                   * len(np.arange(st.min_altitude_m, st.ceiling_m + 1e-9, st.layer_m)))
        # a node costs its flags and index and its share of the edge lists (up to 26
        # neighbours, three arrays each) and of Dijkstra's work arrays: ~700 bytes
        check_size(f"planner lattice of {n_nodes:,} nodes (grid_m {g:g} m over "
                   f"{hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} m, layer_m {st.layer_m:g} m)",
                   n_nodes, 700)
        if fence is None:  # the inflated geofences on a raster (the slow part: seconds)
            fence = city.raster((lo[0], lo[1], hi[0], hi[1]), st.raster_m,
                                st.clearance_m + m, st.vertical_clearance_m + m)
        self.fence = fence
        nx = int((hi[0] - lo[0]) // g)
        ny = int((hi[1] - lo[1]) // g)
        self.zs = zs = np.arange(st.min_altitude_m, st.ceiling_m + 1e-9, st.layer_m)
        nz = len(zs)
        self.xs = lo[0] + g * np.arange(nx)
        self.ys = lo[1] + g * np.arange(ny)
        self.idx = np.arange(nx * ny * nz).reshape(nx, ny, nz)
        self.shape = (nx, ny, nz)
        self._free: np.ndarray | None = None
        self._graph = None
        self._box_nodes = 0  # nodes of the box graphs built so far
        self._memo: OrderedDict[tuple, Trajectory | ConfigError] = OrderedDict()
        self.memo_hits = 0
        self.compiled = use_compiled(compiled)
        self._lattice: Lattice | None = None  # the compiled search's lattice and work arrays
        self._work: Search | None = None
        self._queries = 0  # compiled searches made (their stamps)
        #: compiled searches that met a tie on their path and were answered by SciPy's
        self.tie_fallbacks = 0

    @property
    def free(self) -> np.ndarray:
        """(nx, ny, nz) bool: the lattice nodes clear of the inflated geofences (on first use)."""
        if self._free is None:
            k, ix, iy = self._windows()
            top = window_max(self.fence.heights_m, ix, iy, k)  # (nx, ny)
            self._free = self.zs[None, None, :] >= top[:, :, None]
        return self._free

    def _windows(self) -> tuple[int, np.ndarray, np.ndarray]:
        """The half-width (raster cells) of the square over which a node's column must clear
        the fence (0.75 grid), and each lattice column's raster cell along x (nx,) and y (ny,)."""
        st, fence = self.settings, self.fence
        k = math.ceil(0.75 * st.grid_m / st.raster_m)
        ix = np.clip(((self.xs - fence.x0_m) / fence.res_m).astype(int), 0,
                     fence.heights_m.shape[0] - 1)
        iy = np.clip(((self.ys - fence.y0_m) / fence.res_m).astype(int), 0,
                     fence.heights_m.shape[1] - 1)
        return k, ix, iy

    def _lattice_record(self) -> Lattice:
        """The compiled search's lattice (columns' tops filled on demand), made on first use."""
        if self._lattice is None:
            k, ix, iy = self._windows()
            nx, ny, _ = self.shape
            self._lattice = Lattice(
                heights=np.ascontiguousarray(self.fence.heights_m, dtype=np.float64),
                ix=np.ascontiguousarray(ix, dtype=np.int64),
                iy=np.ascontiguousarray(iy, dtype=np.int64), k=int(k),
                zs=np.ascontiguousarray(self.zs, dtype=np.float64),
                top=np.zeros((nx, ny)), known=np.zeros((nx, ny), dtype=np.int64))
        return self._lattice

    def _column_free(self, i: int, j: int) -> np.ndarray:
        """(nz,) bool: the free nodes of lattice column (i, j), ``free[i, j]`` (the compiled
        path computes the column alone, keeping its top for the compiled search)."""
        if not self.compiled or self._free is not None:
            return self.free[i, j]
        lat = self._lattice_record()
        if not lat.known[i, j]:
            lat.top[i, j] = window_max(lat.heights, lat.ix[i:i + 1], lat.iy[j:j + 1], lat.k)[0, 0]
            lat.known[i, j] = 1
        return self.zs >= lat.top[i, j]

    @property
    def graph(self):
        """The whole lattice's edges as a CSR matrix (both directions), built on the first
        unbounded query: a bounded one searches the graph of its box (:meth:`box_graph`), and a
        planner made for its fence alone (LandPract database loaded from its cache) never pays
        for either."""
        if self._graph is None:
            self._graph = lattice_graph(self.free, self.settings)
        return self._graph

    def box_graph(self, node: int, limit: float
                  ) -> tuple[Any, tuple[int, int, int], tuple[int, int, int]]:
        """The graph of the box of lattice nodes around ``node`` that holds every node whose
        :meth:`lower_bound` from it is within ``limit``, the box's first corner (i, j, k) and its
        shape.

        Its nodes are numbered in the whole lattice's order (C order of (i, j, k)) and its
        edges are the lattice's between them, listed the same way, so Dijkstra from ``node``
        bounded by ``limit`` does on it, step for step, what it does on :attr:`graph`: a node
        outside the box is farther than ``limit`` (its lower bound is), so the bounded search
        never reaches it on either graph, and every comparison between two nodes of the box
        (distances, then indices for ties) comes out the same under the renumbering."""
        st = self.settings
        nx, ny, nz = self.shape
        i, j, k = (int(v) for v in np.unravel_index(node, self.shape))
        # octile >= grid x the larger column offset; the climb cost >= layer x factor x layers
        r = int(limit // st.grid_m) + 1
        rk = int(limit // (st.layer_m * st.climb_cost_factor)) + 1
        lo = (max(i - r, 0), max(j - r, 0), max(k - rk, 0))
        free = self.free[lo[0]:min(i + r + 1, nx), lo[1]:min(j + r + 1, ny),
                         lo[2]:min(k + rk + 1, nz)]
        return lattice_graph(free, st), lo, free.shape

    def _node_position(self, node: int) -> np.ndarray:
        """The (x, y, z) m of a lattice node."""
        i, j, k = np.unravel_index(node, self.shape)
        return np.array([self.xs[i], self.ys[j], self.zs[k]])

    def forget(self) -> None:
        """Empty the memory of answers (:meth:`plan` then searches every query afresh)."""
        self._memo.clear()

    def lower_bound(self, a: int, b: int) -> float:
        """A lower bound of the lattice distance between nodes ``a`` and ``b`` (cost units, m):
        the octile distance of their columns (straight edges ``grid_m``, diagonal ones
        ``grid_m`` sqrt 2) plus the climb cost of their layers; the distance itself when the
        straight lattice route between them is free."""
        st = self.settings
        ia, ja, ka = np.unravel_index(a, self.shape)
        ib, jb, kb = np.unravel_index(b, self.shape)
        lo, hi = sorted((abs(int(ia) - int(ib)), abs(int(ja) - int(jb))))
        return (st.grid_m * (hi - lo) + st.grid_m * math.hypot(1, 1) * lo
                + st.layer_m * st.climb_cost_factor * abs(int(ka) - int(kb)))

    def _entry(self, p: np.ndarray, key: str) -> int:
        st = self.settings
        nx, ny, nz = self.shape
        i = int(np.clip(round((p[0] - self.lo[0]) / st.grid_m), 0, nx - 1))
        j = int(np.clip(round((p[1] - self.lo[1]) / st.grid_m), 0, ny - 1))
        col = self.fence.height_at(np.array([p[0]]), np.array([p[1]]))[0]
        free = self._column_free(i, j)
        for kz in range(nz):
            if free[kz] and self.zs[kz] >= col:
                return int(self.idx[i, j, kz])
        raise ConfigError(f"no free altitude under the ceiling {st.ceiling_m} m above "
                          f"({p[0]:.1f}, {p[1]:.1f})", key=key)

    def _check_end(self, p: np.ndarray, key: str, exempt: tuple[int, ...]) -> None:
        st = self.settings
        city = self.city
        mb = city.map_bounds_m
        if mb is not None and not (mb[0] <= p[0] <= mb[2] and mb[1] <= p[1] <= mb[3]):
            lon, lat = city.frame.to_lonlat(p[0], p[1])
            raise ConfigError(f"point (lon {float(lon):.6f}, lat {float(lat):.6f}) is outside the "
                              f"map's coverage ({city.source})", key=key)
        if not (self.lo[0] <= p[0] <= self.hi[0] and self.lo[1] <= p[1] <= self.hi[1]):
            raise ConfigError(f"point ({p[0]:.1f}, {p[1]:.1f}) m is outside the planning region",
                              key=key)
        b = city.building_at(p[0], p[1], p[2])
        if b is not None:
            raise ConfigError(f"point ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) m is inside building "
                              f"{city.names[b]!r} ({city.heights_m[b]:.1f} m tall)", key=key)
        b = city.nearest_fence(p[0], p[1], p[2], st.clearance_m, st.vertical_clearance_m,
                               exempt=exempt)
        if b is not None:
            raise ConfigError(f"point ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) m is within the "
                              f"{st.clearance_m} m geofence clearance of building "
                              f"{city.names[b]!r}", key=key)
        if p[2] > st.ceiling_m:
            raise ConfigError(f"altitude {p[2]} m is above the ceiling {st.ceiling_m} m", key=key)

    def _search(self, s_node: int, d_node: int, limit: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The lattice path from ``s_node`` to ``d_node`` Dijkstra finds within ``limit`` (its
        nodes' (i, j, k) indices), or ``None`` if ``d_node`` is farther. A finite limit searches
        the graph of its box (:meth:`box_graph`: the same search on fewer nodes) until the
        planner has built the whole lattice's, an infinite one the whole lattice's. The graphs
        hold both directions of every edge, so the directed search is the undirected one (same
        distances and predecessors) without scipy's transposed copy."""
        from scipy.sparse.csgraph import dijkstra

        if math.isfinite(limit) and self._graph is None:
            graph, lo, shape = self.box_graph(s_node, limit)
            # a box's graph costs in proportion to its nodes: once the boxes built add up to
            # the lattice, the whole graph is built once and searched from then on (at most
            # twice the cheaper of the two over any sequence of queries)
            self._box_nodes += graph.shape[0]
            if self._box_nodes >= self.idx.size:
                self._graph = lattice_graph(self.free, self.settings)
        else:
            graph, lo, shape = self.graph, (0, 0, 0), self.shape
        s_at = np.array(np.unravel_index(s_node, self.shape)) - lo
        d_at = np.array(np.unravel_index(d_node, self.shape)) - lo
        if np.any(d_at < 0) or np.any(d_at >= shape):
            return None  # outside the box: farther than the limit
        s, d = (int(np.ravel_multi_index(tuple(a), shape)) for a in (s_at, d_at))
        dist, pred = dijkstra(graph, directed=True, indices=s, return_predecessors=True,
                              limit=limit)
        if not np.isfinite(dist[d]):
            return None
        chain = [d]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        chain.reverse()
        ii, jj, kk = np.unravel_index(np.array(chain), shape)
        return ii + lo[0], jj + lo[1], kk + lo[2]

    def _violations(self, points_m: np.ndarray, exempt: tuple[int, ...]) -> np.ndarray:
        """Indices of the points (N, 3) inside a geofence not in ``exempt``
        (:meth:`uascma.hifi.world.city.City.geofence_violations`, the exact polygon test).

        Compiled, the exact test runs only on the points not above the fence raster: a point
        inside a building's geofence (its footprint buffered by the clearance, below its roof
        plus the vertical clearance) is within ``clearance_m`` of the footprint, so the centre
        of its raster cell is within ``clearance_m`` + half the cell's diagonal, inside the
        footprint buffered by ``clearance_m + planning_margin_m`` (shapely's 4 segments a
        quarter circle reach at least cos(pi / 16) of that: :attr:`_raster_covers`), and the
        raster there is at least the roof plus the vertical clearance plus the margin. A point
        at or above its cell's raster height, inside the raster, is in no geofence; the others
        get the exact test. The same indices either way."""
        st = self.settings
        pts = np.asarray(points_m, dtype=float)
        if not (self.compiled and self._raster_covers):
            return self.city.geofence_violations(pts, st.clearance_m, st.vertical_clearance_m,
                                                 exempt=exempt)
        f = self.fence
        ix = np.floor((pts[:, 0] - f.x0_m) / f.res_m).astype(int)
        iy = np.floor((pts[:, 1] - f.y0_m) / f.res_m).astype(int)
        n0, n1 = f.heights_m.shape
        inside = (ix >= 0) & (ix < n0) & (iy >= 0) & (iy < n1)
        top = f.heights_m[np.where(inside, ix, 0), np.where(inside, iy, 0)]
        cand = np.flatnonzero(~(inside & (pts[:, 2] >= top)))
        if len(cand) == 0:
            return cand
        return cand[self.city.geofence_violations(pts[cand], st.clearance_m,
                                                  st.vertical_clearance_m, exempt=exempt)]

    @property
    def _raster_covers(self) -> bool:
        """Whether the fence raster bounds every geofence (:meth:`_violations`): the margin's
        buffer, at 4 segments a quarter circle, still reaches a cell's centre from any point of
        the cell within the clearance, and the raster's heights carry the margin on top."""
        st = self.settings
        c, m = st.clearance_m, st.planning_margin_m
        return (m >= 0.0 and (c + m) * math.cos(math.pi / 16)
                >= c + self.fence.res_m * math.sqrt(0.5) + 1e-3)

    def _search_compiled(self, s_node: int, d_node: int
                         ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, bool]:
        """The lattice path from ``s_node`` to ``d_node`` by the compiled search
        (:func:`uascma.hifi.world.lattice_kernels.shortest_path`: the path SciPy's Dijkstra
        finds, within any bound that reaches ``d_node``) and False, or ``(None, False)`` if
        ``d_node`` cannot be reached; ``(None, True)`` if a tie on the path leaves the path to
        the order of SciPy's heap (the caller asks SciPy)."""
        from uascma.hifi.world.lattice_kernels import shortest_path

        st = self.settings
        nx, ny, nz = self.shape
        lat = self._lattice_record()
        if self._work is None:
            n = self.idx.size
            self._work = Search(dist=np.empty(n), stamp=np.zeros(n, dtype=np.int64),
                                heap=np.empty(n, dtype=np.int64),
                                pos=np.empty(n, dtype=np.int64))
        g = st.grid_m
        # the weights of lattice_graph, the same floating-point numbers; first within the
        # reference's first bound (pruned to the nodes that can be on a path within it: the
        # straight lattice route, when it is free), then without a bound
        w = (g * math.hypot(1, 0), g * math.hypot(1, 1), st.layer_m * st.climb_cost_factor)
        tight = self.lower_bound(s_node, d_node) * (1.0 + 1e-9) + 1e-6
        for bound in (tight, math.inf):
            self._queries += 1
            n_path = shortest_path(lat, self._work, nx, ny, nz, int(s_node), int(d_node), *w,
                                   bound, self._queries)
            if n_path > 0 or n_path == -1:
                break
        if n_path < 0:
            self.tie_fallbacks += 1
            return None, True
        if n_path == 0:
            return None, False
        ii, jj, kk = np.unravel_index(self._work.heap[:n_path].copy(), self.shape)
        return (ii, jj, kk), False

    def plan(self, start_m: np.ndarray, destination_m: np.ndarray, *,
             exempt_buildings: tuple[int, ...] = (), initial_velocity_m_s: np.ndarray | None = None,
             kind: str = "delivery", yaw_rad: float | None = None,
             key_prefix: str = "route") -> Trajectory:
        """A trajectory from ``start_m`` to ``destination_m`` (3,) m that clears the geofences
        (:meth:`plan_uncached`), answered from the planner's memory when the same query was
        made before (a copy of the same trajectory, or the same error)."""
        start = np.asarray(start_m, dtype=float)
        dest = np.asarray(destination_m, dtype=float)
        vel = (None if initial_velocity_m_s is None
               else np.asarray(initial_velocity_m_s, dtype=float))
        key = (start.tobytes(), dest.tobytes(), tuple(int(b) for b in exempt_buildings),
               None if vel is None else vel.tobytes(), kind,
               None if yaw_rad is None else float(yaw_rad), key_prefix)
        got = self._memo.get(key)
        if got is None:
            try:
                got = self.plan_uncached(start, dest, exempt_buildings=exempt_buildings,
                                         initial_velocity_m_s=vel, kind=kind, yaw_rad=yaw_rad,
                                         key_prefix=key_prefix)
            except ConfigError as e:
                got = e
            self._memo[key] = got
            if len(self._memo) > MEMO_SIZE:
                self._memo.popitem(last=False)
        else:
            self.memo_hits += 1
            self._memo.move_to_end(key)
        if isinstance(got, ConfigError):
            raise got.with_traceback(None)
        return Trajectory(got.samples.copy(), got.dt_s, got.kind, dict(got.meta))

    def plan_uncached(self, start_m: np.ndarray, destination_m: np.ndarray, *,
                      exempt_buildings: tuple[int, ...] = (),
                      initial_velocity_m_s: np.ndarray | None = None, kind: str = "delivery",
                      yaw_rad: float | None = None, key_prefix: str = "route") -> Trajectory:
        """A trajectory from ``start_m`` to ``destination_m`` (3,) m that clears the geofences.

        ``exempt_buildings``: indices of buildings whose geofence does not apply (the building a
        rooftop landing site is on; the final descent goes straight down onto it).
        ``initial_velocity_m_s`` (3,): the vehicle's velocity when the plan starts mid-flight; the
        plan first brakes straight ahead (distance v^2 / 2a + 2 m) at that speed. ``kind`` is the
        trajectory's kind ("delivery", "emergency", ...). Errors are ConfigError with keys
        ``<key_prefix>.start`` / ``<key_prefix>.destination``.
        """
        st = self.settings
        start = np.asarray(start_m, dtype=float)
        dest = np.asarray(destination_m, dtype=float)
        ks, kd = f"{key_prefix}.start", f"{key_prefix}.destination"
        self._check_end(start, ks, ())
        self._check_end(dest, kd, tuple(exempt_buildings))
        head = [start]
        speed = 0.0
        if initial_velocity_m_s is not None:
            v = np.asarray(initial_velocity_m_s, dtype=float)
            speed = float(np.linalg.norm(v))
            if speed > 0.5:
                brake = start + v / speed * (speed**2 / (2.0 * st.accel_m_s2) + 2.0)
                if not _los_free(start, brake, self.fence):
                    raise ConfigError("no room to brake straight ahead clear of the geofences",
                                      key=ks)
                head.append(brake)
            else:
                speed = 0.0
        first = head[-1]
        s_node = self._entry(first, ks)
        d_node = self._entry(dest, kd)
        # A shortest path is rarely longer than the lattice's lower bound, and rarely much
        # longer than the straight line: search within the lower bound first (plus rounding),
        # then within a generous bound, and over the whole lattice only if both fail
        # (Dijkstra settles nodes in the same order below a bound, so the path found is the
        # same: the module docstring).
        # The compiled search finds that path in one search, unbounded (lattice_kernels).
        found, tie = self._search_compiled(s_node, d_node) if self.compiled else (None, True)
        if tie:
            span = float(np.linalg.norm(self._node_position(d_node)
                                        - self._node_position(s_node)))
            tight = self.lower_bound(s_node, d_node) * (1.0 + 1e-9) + 1e-6
            for limit in sorted({tight, max(3.0 * span + 500.0, tight), np.inf}):
                found = self._search(s_node, d_node, limit)
                if found is not None:
                    break
        if found is None:
            raise ConfigError("destination unreachable: no path clears the geofences under the "
                              f"ceiling {st.ceiling_m} m", key=kd)
        ii, jj, kk = found
        lattice = np.column_stack([self.xs[ii], self.ys[jj], self.zs[kk]])
        path = np.vstack([first, [first[0], first[1], lattice[0, 2]], lattice,
                          [dest[0], dest[1], lattice[-1, 2]], dest])
        # keep the braking, vertical take-off and landing legs; shortcut the rest
        mid = _shortcut(path[1:-1], self.fence)
        pts = np.vstack([*head, mid, dest])
        if yaw_rad is None:
            yaw_rad = math.atan2(dest[1] - start[1], dest[0] - start[0])
        for smooth in (st.smoothing_m, st.smoothing_m / 2, 0.0):
            traj = time_parametrize(pts, st.cruise_speed_m_s, st.climb_speed_m_s,
                                    st.descent_speed_m_s, st.accel_m_s2, st.lateral_accel_m_s2,
                                    smooth_m=smooth, yaw_rad=yaw_rad, initial_speed_m_s=speed)
            bad = self._violations(traj.positions, tuple(exempt_buildings))
            if len(bad) == 0:
                break
        else:
            raise ConfigError("could not smooth the path clear of the geofences", key=kd)
        traj.kind = kind
        traj.meta.update(waypoints_m=pts, lattice_m=lattice, clearance_m=st.clearance_m,
                         vertical_clearance_m=st.vertical_clearance_m,
                         exempt_buildings=tuple(exempt_buildings))
        return traj


def plan_delivery(city: City, start_m: np.ndarray, destination_m: np.ndarray,
                  settings: PlannerSettings) -> Trajectory:
    """A collision-free delivery trajectory from ``start_m`` to ``destination_m`` (3,) m local,
    searched over the box around them plus 600 m (a one-off :class:`CityPlanner`).

    Raises ConfigError (key ``route.start`` / ``route.destination``) if an end point is inside a
    building or its geofence, or if no path exists under the ceiling.
    """
    start = np.asarray(start_m, dtype=float)
    dest = np.asarray(destination_m, dtype=float)
    lo = np.minimum(start[:2], dest[:2]) - 600.0
    hi = np.maximum(start[:2], dest[:2]) + 600.0
    planner = CityPlanner(city, settings, (lo[0], lo[1], hi[0], hi[1]))
    return planner.plan(start, dest)
