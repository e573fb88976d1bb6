"""Flight plans as time-sampled reference trajectories, and time-parametrisation of a path.

A :class:`Trajectory` is what the GNC tracks: position, velocity, acceleration and yaw sampled
every ``dt_s`` from plan time 0. The flight loop can swap it mid-flight (emergency landing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Trajectory:
    """A reference trajectory.

    ``samples`` (K, 10): position (3, m, local ENU), velocity (3, m/s), acceleration (3, m/s^2),
    yaw (rad) every ``dt_s`` seconds. ``kind`` says what it is for ("delivery", "emergency", ...);
    ``meta`` holds free-form information for records (not read by the hot loop).
    """

    samples: np.ndarray
    dt_s: float
    kind: str = "delivery"
    meta: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Plan duration (s)."""
        return (self.samples.shape[0] - 1) * self.dt_s

    @property
    def positions(self) -> np.ndarray:
        """Positions (K, 3), m."""
        return self.samples[:, 0:3]

    @property
    def length_m(self) -> float:
        """Path length (m)."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def at(self, t_s: float) -> np.ndarray:
        """The sample (10,) at plan time ``t_s`` (linear interpolation, held past the end)."""
        k = np.clip(t_s / self.dt_s, 0.0, self.samples.shape[0] - 1)
        i0 = int(np.floor(k))
        i1 = min(i0 + 1, self.samples.shape[0] - 1)
        fr = k - i0
        return self.samples[i0] * (1 - fr) + self.samples[i1] * fr

    def rotor_thrust_profile_n(self, mass_kg: float, g_m_s2: float, drag_kg_per_m: np.ndarray,
                               wind_m_s: np.ndarray | None = None) -> np.ndarray:
        """Quasi-steady total thrust (K,) N to fly the plan: |m (a + g e_z) - F_drag(v - wind)|.

        Drag uses the mean of the horizontal drag coefficients (heading-independent estimate).
        """
        v = self.samples[:, 3:6].copy()
        if wind_m_s is not None:
            v -= np.asarray(wind_m_s, dtype=float)
        sp = np.linalg.norm(v, axis=1, keepdims=True)
        cxy = 0.5 * (drag_kg_per_m[0] + drag_kg_per_m[1])
        c = np.array([cxy, cxy, drag_kg_per_m[2]])
        f = mass_kg * (self.samples[:, 6:9] + np.array([0.0, 0.0, g_m_s2])) + c * sp * v
        return np.linalg.norm(f, axis=1)


def _accel_passes(v: list[float], dl: list[float], accel_m_s2: float) -> list[float]:
    """The forward and backward passes of :func:`time_parametrize` with the acceleration limit,
    on Python floats (``v`` in place, returned): the arithmetic of the NumPy scalars they were
    (``x ** 2`` and ``*`` in the same order, a correctly rounded square root, ``min``), each
    step the same to the last bit, at a fraction of the time."""
    two_a = 2 * accel_m_s2
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + two_a * dl[i - 1]))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + two_a * dl[i]))
    return v


def time_parametrize(points: np.ndarray, cruise_speed_m_s: float, climb_speed_m_s: float,
                     descent_speed_m_s: float, accel_m_s2: float, lateral_accel_m_s2: float,
                     dt_s: float = 0.05, ds_m: float = 0.5, smooth_m: float = 4.0,
                     yaw_rad: float = 0.0, initial_speed_m_s: float = 0.0) -> Trajectory:
    """Turn a polyline ``points`` (N, 3) m into a smooth, flyable :class:`Trajectory`.

    1. Resample at ``ds_m`` and smooth with a Gaussian kernel of standard deviation ``smooth_m``
       (endpoints pinned), which rounds the corners (the caller checks the geofences after).
    2. Speed limit along the path: min(cruise, sqrt(a_lat / curvature), climb / sin(gamma) when
       climbing, descent / sin(-gamma) when descending).
    3. Forward and backward passes with the acceleration limit, zero speed at the end and
       ``initial_speed_m_s`` along the first segment at the start (a plan swapped in mid-flight
       starts at the vehicle's speed; give the first segment the direction of its velocity).
    4. Integrate time, resample every ``dt_s``; velocity and acceleration by central differences,
       acceleration smoothed over 0.5 s.
    """
    pts = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    pts = pts[keep]
    s_knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    total = s_knots[-1]
    n = max(int(np.ceil(total / ds_m)) + 1, 3)
    s = np.linspace(0.0, total, n)
    p = np.column_stack([np.interp(s, s_knots, pts[:, c]) for c in range(3)])
    if smooth_m > 0 and n > 5:
        half = int(3 * smooth_m / (s[1] - s[0]))
        k = np.exp(-0.5 * (np.arange(-half, half + 1) * (s[1] - s[0]) / smooth_m) ** 2)
        k /= k.sum()
        # pad by odd reflection through the endpoints so the ends stay pinned and straight
        pp = np.pad(p, ((half, half), (0, 0)), mode="reflect", reflect_type="odd")
        p = np.column_stack([np.convolve(pp[:, c], k, mode="valid") for c in range(3)])
        p[0] = pts[0]
        p[-1] = pts[-1]
    d = np.diff(p, axis=0)
    dl = np.linalg.norm(d, axis=1)
    dl = np.maximum(dl, 1e-9)
    tang = d / dl[:, None]
    # curvature at interior nodes from the turning angle over the mean segment length
    cosang = np.clip((tang[1:] * tang[:-1]).sum(axis=1), -1.0, 1.0)
    kappa = np.zeros(len(p))
    kappa[1:-1] = np.arccos(cosang) / (0.5 * (dl[1:] + dl[:-1]))
    vmax = np.full(len(p), cruise_speed_m_s)
    with np.errstate(divide="ignore"):
        vmax = np.minimum(vmax, np.sqrt(lateral_accel_m_s2 / np.maximum(kappa, 1e-12)))
    sg = np.zeros(len(p))
    sg[:-1] = tang[:, 2]
    sg[1:] = np.where(np.abs(tang[:, 2]) > np.abs(sg[1:]), tang[:, 2], sg[1:])
    up = sg > 1e-6
    dn = sg < -1e-6
    vmax[up] = np.minimum(vmax[up], climb_speed_m_s / sg[up])
    vmax[dn] = np.minimum(vmax[dn], descent_speed_m_s / -sg[dn])
    v = vmax.copy()
    v[0] = min(max(initial_speed_m_s, 0.0), vmax[0])
    v[-1] = 0.0
    v = np.array(_accel_passes(v.tolist(), dl.tolist(), float(accel_m_s2)))
    vm = np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)
    t_nodes = np.concatenate([[0.0], np.cumsum(dl / vm)])
    tt = np.arange(0.0, t_nodes[-1] + dt_s, dt_s)
    tt[-1] = min(tt[-1], t_nodes[-1])
    pos = np.column_stack([np.interp(tt, t_nodes, p[:, c]) for c in range(3)])
    vel = np.gradient(pos, dt_s, axis=0)
    acc = np.gradient(vel, dt_s, axis=0)
    w = max(int(0.5 / dt_s), 1)
    ker = np.ones(w) / w
    acc = np.column_stack([np.convolve(acc[:, c], ker, mode="same") for c in range(3)])
    if initial_speed_m_s <= 0.0:
        vel[0] = 0.0
        acc[0] = 0.0
    vel[-1] = 0.0
    acc[-1] = 0.0
    # hold the end point for a few seconds so the vehicle can settle there
    hold = int(3.0 / dt_s)
    end = np.zeros((hold, 10))
    end[:, 0:3] = pos[-1]
    samples = np.zeros((len(tt), 10))
    samples[:, 0:3] = pos
    samples[:, 3:6] = vel
    samples[:, 6:9] = acc
    samples = np.vstack([samples, end])
    samples[:, 9] = yaw_rad
    return Trajectory(samples=samples, dt_s=dt_s)
