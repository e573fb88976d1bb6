"""The parachute descent's integration loop, the one source of its arithmetic
(:func:`uascma.hifi.contingency.parachute.parachute_descent` calls it).

Like the flight kernels (:mod:`uascma.hifi.vehicle.kernel_paths`), this file runs compiled by
numba or, loaded by :func:`uascma.hifi.vehicle.kernel_paths.interpreted_twin`, as plain Python
(``_USE_NUMBA``): the tests check the two paths agree bit for bit. Every expression keeps the
order of the NumPy form it replaced (``|rel|`` as ``sqrt(x x + y y + z z)``, the sum NumPy's
norm of a 3-vector forms), so the compiled descent is the same to the last bit.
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
def ground_height(x: float, y: float, heights, x0: float, y0: float, res: float) -> float:
    """The height-map raster's roof height (m) under (x, y); 0 outside it
    (:meth:`uascma.hifi.vehicle.flight.HeightMap.height_at` for one point)."""
    ix = math.floor((x - x0) / res)
    iy = math.floor((y - y0) / res)
    if 0 <= ix < heights.shape[0] and 0 <= iy < heights.shape[1]:
        return heights[ix, iy]
    return 0.0


@_njit(cache=True, nogil=True)
def _accel(v, w, c, k: float, m: float, g: float, out) -> None:
    """out = (0, 0, -g) - (c + k) |v - w| (v - w) / m."""
    r0 = v[0] - w[0]
    r1 = v[1] - w[1]
    r2 = v[2] - w[2]
    sp = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    out[0] = 0.0 - (c[0] + k) * sp * r0 / m
    out[1] = 0.0 - (c[1] + k) * sp * r1 / m
    out[2] = -g - (c[2] + k) * sp * r2 / m


@_njit(cache=True, nogil=True)
def descend(p0, v0, wind, chute, dt: float, n_max: int, ground, track) -> int:
    """RK4 on (p, v) from ``p0``, ``v0`` (3,) until the height above the raster of ``ground``
    (a :class:`uascma.hifi.records.Ground`) falls to zero, the crossing interpolated within
    the last step; ``chute`` (a :class:`uascma.hifi.records.Chute`) the body, its canopy's
    drag on for the steps that start at or after its ``delay_s``. Writes the rows of ``track``
    (a :class:`uascma.hifi.records.Track`: times (n_max + 2,), positions and velocities
    (n_max + 2, 3)) and returns the number of rows written (the last is the touchdown), or -1
    if there is none within ``n_max`` steps. The start on or below the ground is one row.
    """
    c_body, k_chute, mass, g, delay_s = chute
    heights, x0, y0, res = ground
    ts, ps, vs = track
    p = p0.copy()
    v = v0.copy()
    ts[0] = 0.0
    ps[0] = p
    vs[0] = v
    if p[2] - ground_height(p[0], p[1], heights, x0, y0, res) <= 0.0:
        return 1
    k1v = np.empty(3)
    k2v = np.empty(3)
    k3v = np.empty(3)
    k4v = np.empty(3)
    q = np.empty(3)
    u = np.empty(3)
    p_new = np.empty(3)
    v_new = np.empty(3)
    h2 = dt / 2
    h6 = dt / 6
    for i in range(n_max):
        t = i * dt
        k = k_chute if t >= delay_s - 1e-9 else 0.0
        _accel(v, wind, c_body, k, mass, g, k1v)  # k1p = v
        for j in range(3):
            u[j] = v[j] + h2 * k1v[j]  # k2p
        _accel(u, wind, c_body, k, mass, g, k2v)
        for j in range(3):
            q[j] = v[j] + h2 * k2v[j]  # k3p
        _accel(q, wind, c_body, k, mass, g, k3v)
        for j in range(3):
            k3p = q[j]
            k2p = u[j]
            k4p = v[j] + dt * k3v[j]
            p_new[j] = p[j] + h6 * (v[j] + 2 * k2p + 2 * k3p + k4p)
            q[j] = k4p
        _accel(q, wind, c_body, k, mass, g, k4v)
        for j in range(3):
            v_new[j] = v[j] + h6 * (k1v[j] + 2 * k2v[j] + 2 * k3v[j] + k4v[j])
        h_old = p[2] - ground_height(p[0], p[1], heights, x0, y0, res)
        h_new = p_new[2] - ground_height(p_new[0], p_new[1], heights, x0, y0, res)
        if h_new <= 0.0:
            fr = h_old / (h_old - h_new) if h_old > h_new else 1.0
            for j in range(3):
                ps[i + 1, j] = p[j] + fr * (p_new[j] - p[j])
                vs[i + 1, j] = v[j] + fr * (v_new[j] - v[j])
            ps[i + 1, 2] = ground_height(ps[i + 1, 0], ps[i + 1, 1], heights, x0, y0, res)
            ts[i + 1] = t + fr * dt
            return i + 2
        for j in range(3):
            p[j] = p_new[j]
            v[j] = v_new[j]
        ts[i + 1] = t + dt
        ps[i + 1] = p
        vs[i + 1] = v
    return -1
