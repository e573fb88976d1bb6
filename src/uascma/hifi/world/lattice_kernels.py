"""The city planner's compiled lattice search (:meth:`uascma.hifi.world.planner.CityPlanner.plan`
calls :func:`shortest_path`).

Dijkstra over the implicit lattice of :func:`uascma.hifi.world.planner.lattice_graph`: node
(i, j, k), numbered in C order, is free when the layer's altitude clears the top of its column
(the maximum of the fence raster over the column's window, computed here on first use, the
value :func:`uascma.hifi.world.planner.window_max` gives), and its neighbours are the 8 of its
layer (``w_straight``, ``w_diag``) and the nodes above and below (``w_vert``), when free. No
graph is built: a query costs the nodes it settles.

**The same path as SciPy's search.** The distances Dijkstra computes do not depend on the
order in which it settles nodes of equal distance (each is the minimum over its neighbours of
``dist[u] + w``, the same floating-point sums in any order), only the predecessors can: SciPy's
predecessor of ``v`` is the first node settled among those that reach ``v`` at its distance
(``dist[u] + w == dist[v]``; a later one does not improve it strictly), and nodes are settled
in order of distance, so it is the one of smallest distance among them, whichever the heap.
:func:`shortest_path` walks back from the destination by that rule and gives up (returns -1)
where two of them tie at that smallest distance (only the heap's order would decide): the
planner then asks SciPy. Whatever bound SciPy searched within, a path it finds is this one
(every node of it is within the bound), so one search here replaces its up to three.

Like the other kernels (:mod:`uascma.hifi.contingency.parachute_kernels`), this file runs
compiled by numba or, loaded by :func:`uascma.hifi.vehicle.kernel_paths.interpreted_twin`, as
plain Python (``_USE_NUMBA``): the tests check the two give the same paths.
"""

from __future__ import annotations

import math

import numpy as np

_USE_NUMBA = globals().get("_USE_NUMBA", True)

if _USE_NUMBA:
    from uascma.hifi.compiled_flight import jit as _njit
else:  # executed as plain Python (kernel_paths.interpreted_twin)

    def _njit(*a, **k):
        return lambda f: f


@_njit(cache=True, nogil=True)
def column_top(lat, i: int, j: int) -> float:
    """The top of lattice column (i, j) (m): the maximum of the raster over the square of
    half-width ``k`` cells around the column's cell, the edges extended by their nearest cell,
    NaN if any cell of it is NaN (NumPy's maximum); computed once and kept in ``lat.top``."""
    heights, ix, iy, k, _zs, top, known = lat
    if known[i, j] != 0:
        return top[i, j]
    n0, n1 = heights.shape
    a0 = ix[i]
    b0 = iy[j]
    m = -math.inf
    nan = False
    for a in range(max(a0 - k, 0), min(a0 + k, n0 - 1) + 1):
        for b in range(max(b0 - k, 0), min(b0 + k, n1 - 1) + 1):
            h = heights[a, b]
            if h != h:
                nan = True
            elif h > m:
                m = h
    if nan:
        m = math.nan
    top[i, j] = m
    known[i, j] = 1
    return m


@_njit(cache=True, nogil=True)
def _to_go(di: int, dj: int, dk: int, w_straight: float, w_diag: float, w_vert: float) -> float:
    """A lower bound of the lattice distance over offsets (di, dj, dk): octile horizontally,
    the climb cost vertically (:meth:`uascma.hifi.world.planner.CityPlanner.lower_bound`)."""
    a = abs(di)
    b = abs(dj)
    lo = min(a, b)
    return w_straight * (max(a, b) - lo) + w_diag * lo + w_vert * abs(dk)


@_njit(cache=True, nogil=True)
def _sift_up(heap, pos, dist, at: int) -> None:
    v = heap[at]
    dv = dist[v]
    while at > 0:
        up = (at - 1) >> 1
        u = heap[up]
        if dist[u] <= dv:
            break
        heap[at] = u
        pos[u] = at
        at = up
    heap[at] = v
    pos[v] = at


@_njit(cache=True, nogil=True)
def _sift_down(heap, pos, dist, size: int, at: int) -> None:
    v = heap[at]
    dv = dist[v]
    while True:
        c = 2 * at + 1
        if c >= size:
            break
        if c + 1 < size and dist[heap[c + 1]] < dist[heap[c]]:
            c += 1
        u = heap[c]
        if dist[u] >= dv:
            break
        heap[at] = u
        pos[u] = at
        at = c
    heap[at] = v
    pos[v] = at


@_njit(cache=True, nogil=True)
def shortest_path(lat, work, nx: int, ny: int, nz: int, s: int, d: int, w_straight: float,
                  w_diag: float, w_vert: float, bound: float, query: int) -> int:
    """The lattice path from node ``s`` to node ``d`` (both free), written into
    ``work.heap[:n]`` from ``s`` to ``d``: returns ``n``; 0 if ``d`` cannot be reached within
    ``bound``; -1 if the predecessor rule ties on the path (the module docstring; the caller
    asks SciPy); -2 if ``d`` is reached too close to ``bound`` to be sure of the path (the
    caller searches again without it).

    ``bound`` (cost units, ``inf`` for none) prunes the nodes whose distance plus the lower
    bound of their distance to ``d`` (:func:`_to_go`) exceeds it: every node of a shortest path
    to ``d`` (and every node that reaches one at its distance) has that sum at most the
    distance of ``d`` (up to rounding, far below the 1e-7 m kept), so when ``d`` is found at
    least 1e-7 below ``bound`` those nodes have the distances the unpruned search gives them,
    and the pruned ones are on no shortest path: the same walk back, the same path.
    ``query`` (>= 1, one more than the last query's on the same ``work``) stamps the nodes this
    search reaches, so nothing is reset between queries."""
    dist, stamp, heap, pos = work
    nyz = ny * nz
    id_ = d // nyz
    jd = (d // nz) % ny
    kd = d % nz
    zs = lat.zs
    top = lat.top
    known = lat.known
    reached = 2 * query
    settled = reached + 1
    # a node's neighbours, the edges of lattice_graph (both directions): the 4 straight and 4
    # diagonal ones of its layer, the nodes above and below; their index offsets and weights
    di = np.array([1, -1, 0, 0, 1, -1, 1, -1, 0, 0])
    dj = np.array([0, 0, 1, -1, 1, -1, -1, 1, 0, 0])
    dk = np.array([0, 0, 0, 0, 0, 0, 0, 0, 1, -1])
    step = di * nyz + dj * nz + dk
    ws = np.array([w_straight, w_straight, w_straight, w_straight, w_diag, w_diag, w_diag,
                   w_diag, w_vert, w_vert])
    dist[s] = 0.0
    stamp[s] = reached
    heap[0] = s
    pos[s] = 0
    size = 1
    found = False
    while size > 0:
        u = heap[0]
        size -= 1
        if size > 0:
            heap[0] = heap[size]
            pos[heap[0]] = 0
            _sift_down(heap, pos, dist, size, 0)
        stamp[u] = settled
        if u == d:
            found = True
            break
        du = dist[u]
        i = u // nyz
        j = (u // nz) % ny
        k = u % nz
        for q in range(10):
            a = i + di[q]
            b = j + dj[q]
            c = k + dk[q]
            if a < 0 or a >= nx or b < 0 or b >= ny or c < 0 or c >= nz:
                continue
            v = u + step[q]
            sv = stamp[v]
            if sv == settled:
                continue
            nd = du + ws[q]
            if sv != reached:
                if nd + _to_go(a - id_, b - jd, c - kd, w_straight, w_diag, w_vert) > bound:
                    continue  # on no shortest path within the bound
                if known[a, b] == 0:
                    column_top(lat, a, b)
                if not zs[c] >= top[a, b]:  # not free
                    continue
                stamp[v] = reached
                dist[v] = nd
                heap[size] = v
                pos[v] = size
                size += 1
                _sift_up(heap, pos, dist, size - 1)
            elif nd < dist[v]:
                dist[v] = nd
                _sift_up(heap, pos, dist, pos[v])
    if not found:
        return 0
    if bound < math.inf and dist[d] > bound - (1e-7 + 1e-11 * bound):
        return -2
    # walk back from d: each node's predecessor is its settled neighbour of smallest distance
    # among those that reach it at its distance, if only one has that distance
    n = 0
    v = d
    heap[n] = v
    n += 1
    while v != s:
        dv = dist[v]
        i = v // nyz
        j = (v // nz) % ny
        k = v % nz
        best = -1
        best_d = math.inf
        ties = 0
        for q in range(10):
            a = i + di[q]
            b = j + dj[q]
            c = k + dk[q]
            if a < 0 or a >= nx or b < 0 or b >= ny or c < 0 or c >= nz:
                continue
            u = v + step[q]
            if stamp[u] != settled or dist[u] + ws[q] != dv:
                continue
            if dist[u] < best_d:
                best = u
                best_d = dist[u]
                ties = 1
            elif dist[u] == best_d:
                ties += 1
        if ties != 1:
            return -1
        v = best
        heap[n] = v
        n += 1
    # reverse into s -> d order
    for m in range(n // 2):
        t = heap[m]
        heap[m] = heap[n - 1 - m]
        heap[n - 1 - m] = t
    return n
