"""LandASAP: the approximate reachable footprint, the sites inside it, and the best landing.

Model (paper, "Action Space Description", LandASAP; Atkins et al. 2006 for the footprint idea).
The horizontal motion is a double integrator split into a *longitudinal* axis (along the current
horizontal velocity, initial speed ``v0``) and a *lateral* axis (across it, initial speed 0),
with acceleration limits ``a_lon`` and ``a_lat`` and the speed limit ``v_max`` on |v|. A
minimum-control-effort (bang-bang) trajectory holds full effort in one thrust direction phi,
``a(phi) = (a_lon cos phi, a_lat sin phi)``, the velocity turning towards it along the speed
circle once at ``v_max`` (closed form in :func:`reach_curve`). The closed curve of the positions
reached at time ``t`` over all
``phi`` is the *reach curve* C(t); the *footprint* for an end-of-discharge time T is its convex
hull (a cross-section of the paper's cone at height T): where the vehicle can be when the
battery is exhausted. At high speed and low T it lies entirely ahead of the vehicle (it cannot
brake and turn back in time: at 9 m/s and T = 1 s it spans 8 to 9 m ahead); at zero speed it is
symmetric; its area grows with T.

LandASAP (:func:`plan_landasap`) takes the usable sites inside the footprint, the minimum time to
each (per-axis bang-coast-bang to rest above the pad, :func:`min_time_1d`, synchronised on the
slower axis, then the vertical leg at the climb / descent speed; the speed limit there applies
per axis, so the estimate is optimistic on diagonals by up to sqrt 2), RM = 1 - t_flight / t_EOD
(paper Eq. 2), and the site with the largest RM; with a :class:`CityPlanner`, the best
``candidates_planned`` are re-planned around the buildings and ranked on the planned duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import shapely

from uascma.errors import ConfigError
from uascma.hifi.contingency.config import FootprintSettings, default_landing_config
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.hifi.world.landing_sites import LandingSite


@dataclass(frozen=True)
class ReachLimits:
    """Acceleration (m/s^2) and speed (m/s) limits of the footprint model."""

    longitudinal_accel_m_s2: float
    lateral_accel_m_s2: float
    max_speed_m_s: float
    descent_speed_m_s: float
    climb_speed_m_s: float

    @staticmethod
    def from_settings(st: FootprintSettings) -> ReachLimits:
        """The limits of a ``[footprint]`` config table."""
        return ReachLimits(st.longitudinal_accel_m_s2, st.lateral_accel_m_s2, st.max_speed_m_s,
                           st.descent_speed_m_s, st.climb_speed_m_s)

    @staticmethod
    def default() -> ReachLimits:
        """The limits of the packaged landing config's ``[footprint]``."""
        return ReachLimits.from_settings(default_landing_config().footprint)


END_HOLD_S = 3.0  # every plan ends with a 3 s hold on its end point (trajectory.time_parametrize)


# ---- 1-D kernels ----------------------------------------------------------------------------

def reach_1d(v0: np.ndarray | float, accel: np.ndarray | float, v_max: float,
             t_s: np.ndarray | float) -> np.ndarray:
    """Position (m) at ``t_s`` of x'' = ``accel`` (signed, constant) from x = 0, x' = ``v0``,
    the speed held at ``v_max`` once reached in the direction of ``accel``.

    ``v0`` is clipped to [-v_max, v_max]. Broadcasts over all arguments.
    """
    v0 = np.clip(np.asarray(v0, dtype=float), -v_max, v_max)
    a = np.asarray(accel, dtype=float)
    t = np.asarray(t_s, dtype=float)
    sgn = np.where(a < 0, -1.0, 1.0)
    aa = np.abs(a)
    u0 = sgn * v0  # initial speed in the direction of the acceleration
    t_sat = (v_max - u0) / np.where(aa > 0, aa, 1.0)
    tc = np.where(aa > 0, np.minimum(t_sat, t), t)  # time spent accelerating
    return sgn * (u0 * tc + 0.5 * aa * tc**2 + np.where(aa > 0, v_max, u0) * (t - tc))


def min_time_1d(x_m: float, v0_m_s: float, accel_m_s2: float, v_max_m_s: float
                ) -> tuple[float, list[tuple[float, float]]]:
    """Minimum time (s) from (0, ``v0``) to rest at ``x_m`` with |a| <= accel, |v| <= v_max.

    Returns (time, phases) with phases [(duration s, acceleration m/s^2), ...]: bang-bang, with a
    coast at ``v_max`` when the peak speed would exceed it (the classical time-optimal control of
    a double integrator). ``v0`` is clipped to [-v_max, v_max].
    """
    a = float(accel_m_s2)
    vm = float(v_max_m_s)
    v0 = min(max(float(v0_m_s), -vm), vm)
    x = float(x_m)
    stop = v0 * abs(v0) / (2.0 * a)
    s = 1.0 if x >= stop else -1.0
    x, v0 = s * x, s * v0  # now x >= stopping distance: push towards +x first
    vp = math.sqrt(max(a * x + 0.5 * v0 * v0, 0.0))
    if vp <= vm:
        ph = [((vp - v0) / a, s * a), (vp / a, -s * a)]
    else:
        coast = (x - (vm * vm - v0 * v0) / (2.0 * a) - vm * vm / (2.0 * a)) / vm
        ph = [((vm - v0) / a, s * a), (coast, 0.0), (vm / a, -s * a)]
    ph = [(d, acc) for d, acc in ph if d > 1e-12]
    return float(sum(d for d, _ in ph)), ph


def min_time_1d_array(x_m: np.ndarray, v0_m_s: float, accel_m_s2: float, v_max_m_s: float
                      ) -> np.ndarray:
    """:func:`min_time_1d`'s time (s) for many targets ``x_m`` at once (same formulas)."""
    a = float(accel_m_s2)
    vm = float(v_max_m_s)
    v0 = min(max(float(v0_m_s), -vm), vm)
    x = np.asarray(x_m, dtype=float)
    s = np.where(x >= v0 * abs(v0) / (2.0 * a), 1.0, -1.0)
    xs, u = s * x, s * v0
    vp = np.sqrt(np.maximum(a * xs + 0.5 * u * u, 0.0))
    coast = (xs - (vm * vm - u * u) / (2.0 * a) - vm * vm / (2.0 * a)) / vm
    return np.where(vp <= vm, (2.0 * vp - u) / a, (2.0 * vm - u) / a + coast)


def _fixed_time_1d(x_m: float, v0: float, accel: float, v_max: float, t_s: float
                   ) -> list[tuple[float, float]]:
    """Phases reaching rest at ``x_m`` in about ``t_s`` >= the minimum time: the same profile
    with the acceleration lowered (bisection), so both axes arrive together."""
    t_min, ph = min_time_1d(x_m, v0, accel, v_max)
    if t_s <= t_min + 1e-9:
        return ph
    lo, hi = 1e-6, accel
    if min_time_1d(x_m, v0, lo, v_max)[0] < t_s:
        return ph
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if min_time_1d(x_m, v0, mid, v_max)[0] > t_s:
            lo = mid
        else:
            hi = mid
    return min_time_1d(x_m, v0, hi, v_max)[1]


def _sample_phases(v0: float, phases: list[tuple[float, float]], t: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration (m, m/s, m/s^2) at times ``t`` of a piecewise-constant
    acceleration profile from (0, ``v0``); held at rest after its end."""
    x = np.zeros_like(t)
    v = np.full_like(t, v0)
    acc = np.zeros_like(t)
    t0, x0, u0 = 0.0, 0.0, v0
    done = np.zeros(t.shape, dtype=bool)
    for d, a in phases:
        m = (~done) & (t <= t0 + d)
        tau = t[m] - t0
        x[m] = x0 + u0 * tau + 0.5 * a * tau**2
        v[m] = u0 + a * tau
        acc[m] = a
        done |= m
        x0, u0, t0 = x0 + u0 * d + 0.5 * a * d * d, u0 + a * d, t0 + d
    x[~done] = x0
    v[~done] = 0.0
    return x, v, acc


# ---- the footprint --------------------------------------------------------------------------

def _heading(v_xy: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    v_xy = np.asarray(v_xy, dtype=float)[:2]
    sp = float(np.hypot(v_xy[0], v_xy[1]))
    e_lon = v_xy / sp if sp > 1e-9 else np.array([1.0, 0.0])
    e_lat = np.array([-e_lon[1], e_lon[0]])
    return sp, e_lon, e_lat


def reach_curve(velocity_m_s: np.ndarray, t_s: float, limits: ReachLimits | None = None,
                n_directions: int | None = None) -> np.ndarray:
    """The reach curve C(t): horizontal positions (n_directions, 2) m, relative to the vehicle,
    reached at time ``t_s`` under the constant thrust directions phi = 2 pi k / n.

    The acceleration is a = (a_lon cos phi, a_lat sin phi) in the (longitudinal, lateral) frame
    of the current horizontal velocity v0, and the speed |v| is limited to ``max_speed_m_s``
    (a norm, like the planner's cruise speed). In closed form: constant acceleration until
    |v0 + a t| = v_max at t1; then the velocity stays on the speed circle and turns towards a,
    the angle theta between them obeying d theta / dt = -(|a| / v_max) sin theta, so
    tan(theta / 2) decays as exp(-|a| (t - t1) / v_max), and the position integrates to
    p1 + v_max [(tau - ln((1 + u1^2) / (1 + u^2)) / k) a_hat + ((theta1 - theta) / k) n_hat]
    with k = |a| / v_max, u = tan(theta / 2), tau = t - t1.
    """
    lim = limits or ReachLimits.default()
    vm = lim.max_speed_m_s
    sp, e_lon, e_lat = _heading(velocity_m_s)
    sp = min(sp, vm)
    if n_directions is None:
        n_directions = default_landing_config().footprint.n_directions
    phi = 2.0 * np.pi * np.arange(n_directions) / n_directions
    a = np.column_stack([lim.longitudinal_accel_m_s2 * np.cos(phi),
                         lim.lateral_accel_m_s2 * np.sin(phi)])  # (n, 2) lon/lat frame
    v0 = np.array([sp, 0.0])
    t = float(t_s)
    aa = np.einsum("ij,ij->i", a, a)
    b = 2.0 * a @ v0
    c = sp * sp - vm * vm
    t1 = (-b + np.sqrt(np.maximum(b * b - 4.0 * aa * c, 0.0))) / (2.0 * aa)
    before = t <= t1
    tt = np.where(before, t, t1)[:, None]
    p1 = v0[None, :] * tt + 0.5 * a * tt**2
    v1 = v0[None, :] + a * tt
    an = np.sqrt(aa)
    ah = a / an[:, None]
    along = np.einsum("ij,ij->i", v1, ah)
    perp = v1 - along[:, None] * ah
    pn = np.linalg.norm(perp, axis=1)
    nh = np.where(pn[:, None] > 1e-12, perp / np.maximum(pn, 1e-300)[:, None], 0.0)
    th1 = np.arctan2(pn, along)
    k = an / vm
    tau = np.maximum(t - t1, 0.0)
    u1 = np.tan(0.5 * th1)
    u = u1 * np.exp(-k * tau)
    th = 2.0 * np.arctan(u)
    s_a = tau - np.log((1.0 + u1 * u1) / (1.0 + u * u)) / k
    s_n = (th1 - th) / k
    after = p1 + vm * (s_a[:, None] * ah + s_n[:, None] * nh)
    rel = np.where(before[:, None], p1, after)
    return rel[:, 0:1] * e_lon[None, :] + rel[:, 1:2] * e_lat[None, :]


@dataclass
class Footprint:
    """The approximate reachable footprint: where the vehicle can be within ``t_eod_s``.

    ``polygon``: shapely polygon in the local frame (m); ``origin_m`` (2,), ``velocity_m_s`` (2,).
    """

    origin_m: np.ndarray
    velocity_m_s: np.ndarray
    t_eod_s: float
    polygon: shapely.Polygon
    limits: ReachLimits

    @property
    def area_m2(self) -> float:
        """Area (m^2)."""
        return float(self.polygon.area)

    def contains(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Boolean mask of the points (local frame, m) inside the footprint (boundary included)."""
        return shapely.intersects_xy(self.polygon, np.asarray(x_m, dtype=float),
                                     np.asarray(y_m, dtype=float))


def footprint(position_m: np.ndarray, velocity_m_s: np.ndarray, t_eod_s: float,
              limits: ReachLimits | None = None, n_directions: int | None = None) -> Footprint:
    """The footprint for an EOD time ``t_eod_s`` (s) from the current position and velocity:
    the convex hull of the reach curve C(t_EOD), in the local frame.

    The reachable set at a fixed time of a linear system under convex input and state
    constraints is convex, so the hull is the natural closure of the sampled curve.
    """
    lim = limits or ReachLimits.default()
    if not t_eod_s > 0.0 or not math.isfinite(t_eod_s):
        raise ValueError(f"t_eod_s must be positive and finite, got {t_eod_s}")
    p0 = np.asarray(position_m, dtype=float)[:2]
    v = np.asarray(velocity_m_s, dtype=float)[:2]
    cur = reach_curve(v, t_eod_s, lim, n_directions) + p0
    poly = shapely.convex_hull(shapely.multipoints(cur))
    return Footprint(p0, v, float(t_eod_s), poly, lim)


# ---- LandASAP -------------------------------------------------------------------------------

def landing_time_s(position_m: np.ndarray, velocity_m_s: np.ndarray, target_m: np.ndarray,
                   limits: ReachLimits | None = None, hold_s: float = 0.0) -> float | np.ndarray:
    """Minimum time (s) to come to rest above ``target_m`` ((3,) or (N, 3)) and descend (or
    climb) to it, ignoring obstacles: max of the per-axis minimum times, plus the vertical leg,
    plus ``hold_s`` (the settling hold at the end of every plan, :data:`END_HOLD_S`, to compare
    with trajectory durations)."""
    lim = limits or ReachLimits.default()
    p = np.asarray(position_m, dtype=float)
    q = np.asarray(target_m, dtype=float)
    sp, e_lon, e_lat = _heading(velocity_m_s)
    d = q[..., :2] - p[:2]
    t_lon = min_time_1d_array(d @ e_lon, sp, lim.longitudinal_accel_m_s2, lim.max_speed_m_s)
    t_lat = min_time_1d_array(d @ e_lat, 0.0, lim.lateral_accel_m_s2, lim.max_speed_m_s)
    dz = q[..., 2] - p[2]
    t_v = np.where(dz < 0, -dz / lim.descent_speed_m_s, dz / lim.climb_speed_m_s)
    t = np.maximum(t_lon, t_lat) + t_v + hold_s
    return float(t) if t.ndim == 0 else t


def min_time_trajectory(position_m: np.ndarray, velocity_m_s: np.ndarray, target_m: np.ndarray,
                        limits: ReachLimits | None = None, dt_s: float = 0.05,
                        yaw_rad: float = 0.0) -> Trajectory:
    """The obstacle-free minimum-time landing (kind ``emergency``): per-axis bang-coast-bang to
    rest above ``target_m`` (the faster axis slowed to arrive with the slower), then straight
    down (or up) at the descent (climb) speed, then a 3 s hold on the pad."""
    lim = limits or ReachLimits.default()
    p = np.asarray(position_m, dtype=float)
    q = np.asarray(target_m, dtype=float)
    sp, e_lon, e_lat = _heading(velocity_m_s)
    d = q[:2] - p[:2]
    xl, xt = float(d @ e_lon), float(d @ e_lat)
    t_lon = min_time_1d(xl, sp, lim.longitudinal_accel_m_s2, lim.max_speed_m_s)[0]
    t_lat = min_time_1d(xt, 0.0, lim.lateral_accel_m_s2, lim.max_speed_m_s)[0]
    th = max(t_lon, t_lat)
    ph_lon = _fixed_time_1d(xl, sp, lim.longitudinal_accel_m_s2, lim.max_speed_m_s, th)
    ph_lat = _fixed_time_1d(xt, 0.0, lim.lateral_accel_m_s2, lim.max_speed_m_s, th)
    dz = q[2] - p[2]
    vz = -lim.descent_speed_m_s if dz < 0 else lim.climb_speed_m_s
    tv = dz / vz if abs(dz) > 1e-9 else 0.0
    total = th + tv
    t = np.arange(0.0, total + dt_s, dt_s)
    t[-1] = min(t[-1], total)
    a_x, a_v, a_a = _sample_phases(sp, ph_lon, t)
    b_x, b_v, b_a = _sample_phases(0.0, ph_lat, t)
    s = np.zeros((len(t), 10))
    s[:, 0:2] = p[:2] + a_x[:, None] * e_lon + b_x[:, None] * e_lat
    s[:, 3:5] = a_v[:, None] * e_lon + b_v[:, None] * e_lat
    s[:, 6:8] = a_a[:, None] * e_lon + b_a[:, None] * e_lat
    down = t > th
    s[:, 2] = np.where(down, p[2] + vz * (t - th), p[2])
    s[:, 5] = np.where(down, vz, 0.0)
    s[-1, 0:3] = q
    s[-1, 3:9] = 0.0
    hold = np.zeros((int(END_HOLD_S / dt_s), 10))
    hold[:, 0:3] = q
    s = np.vstack([s, hold])
    s[:, 9] = yaw_rad
    return Trajectory(s, dt_s, kind="emergency", meta={"planner": "min-time double integrator"})


@dataclass
class LandASAPChoice:
    """LandASAP's answer: the site, its trajectory, flight time (s), RM, and what it considered.

    ``candidates``: (site, estimated time s, RM) of every site inside the footprint, best first
    (obstacle-free estimates, end hold included).
    """

    site: LandingSite
    trajectory: Trajectory
    flight_time_s: float
    reachability_margin: float
    footprint: Footprint
    candidates: list[tuple[LandingSite, float, float]] = field(default_factory=list)


class SiteTable(NamedTuple):
    """The landing sites' coordinates (m), altitudes (m) and risks as arrays, in their order
    (:func:`site_table`)."""

    x_m: np.ndarray
    y_m: np.ndarray
    altitude_m: np.ndarray
    risk: np.ndarray


def site_table(sites: list[LandingSite]) -> SiteTable:
    """The arrays :func:`plan_landasap` ranks ``sites`` by (the same numbers as the sites')."""
    return SiteTable(np.array([s.x_m for s in sites], dtype=float),
                     np.array([s.y_m for s in sites], dtype=float),
                     np.array([s.altitude_m for s in sites], dtype=float),
                     np.array([s.risk for s in sites], dtype=float))


def plan_landasap(position_m: np.ndarray, velocity_m_s: np.ndarray, t_eod_s: float,
                  sites: list[LandingSite], settings: FootprintSettings | None = None, *,
                  planner=None, touchdown_height_m: float | None = None,
                  sites_table: SiteTable | None = None) -> LandASAPChoice | None:
    """LandASAP from the vehicle's state and the battery's EOD time (s).

    The sites inside the footprint are ranked by RM = 1 - t / t_EOD with ``t`` the obstacle-free
    minimum time (:func:`landing_time_s`). Without ``planner`` the best one is returned with its
    :func:`min_time_trajectory`. With a :class:`uascma.hifi.world.planner.CityPlanner`, the best
    ``candidates_planned`` are planned around the buildings (landing site's building exempt), in
    order, stopping early once a planned RM is at least the next candidate's obstacle-free RM
    (an optimistic estimate), and the largest RM on the planned duration wins; sites the planner
    cannot reach are skipped. None if no site is inside the footprint (or none can be planned).
    ``sites_table``: :func:`site_table` of ``sites``, if the caller keeps it (it does not
    depend on the query; made here otherwise).
    """
    st = settings or default_landing_config().footprint
    if touchdown_height_m is None:
        touchdown_height_m = default_landing_config().sites.touchdown_height_m
    lim = ReachLimits.from_settings(st)
    p = np.asarray(position_m, dtype=float)
    v = np.asarray(velocity_m_s, dtype=float)
    fp = footprint(p, v, t_eod_s, lim, st.n_directions)
    if not sites:
        return None
    table = site_table(sites) if sites_table is None else sites_table
    if len(table.x_m) != len(sites):
        raise ValueError(f"sites_table has {len(table.x_m)} sites, sites {len(sites)}")
    xs, ys = table.x_m, table.y_m
    inside = np.flatnonzero(fp.contains(xs, ys))
    if not len(inside):
        return None
    alt = table.altitude_m[inside]
    risk = table.risk[inside]
    tgt = np.column_stack([xs[inside], ys[inside], alt + touchdown_height_m])
    # on the same footing as trajectory durations (RM of a plan = 1 - duration / t_EOD)
    times = np.atleast_1d(landing_time_s(p, v, tgt, lim, END_HOLD_S))
    rms = 1.0 - times / t_eod_s
    # best RM first, then lowest risk, then the sites' order (a stable sort)
    order = np.lexsort((risk, -rms))
    at = inside.tolist()
    cands = [(sites[at[k]], t, r)
             for k, t, r in zip(order.tolist(), times[order].tolist(), rms[order].tolist(),
                                strict=True)]
    if planner is None:
        s, _, _ = cands[0]
        tgt = s.position_m + np.array([0.0, 0.0, touchdown_height_m])
        traj = min_time_trajectory(p, v, tgt, lim)
        return LandASAPChoice(s, traj, traj.duration_s, 1.0 - traj.duration_s / t_eod_s, fp,
                              cands)
    best = None
    for s, _, rm_free in cands[: st.candidates_planned]:
        # the obstacle-free RM is an optimistic estimate: stop once a planned landing beats it
        if best is not None and best.reachability_margin >= rm_free:
            break
        tgt = s.position_m + np.array([0.0, 0.0, touchdown_height_m])
        try:
            traj = planner.plan(p, tgt, exempt_buildings=() if s.building is None
                                else (s.building,), initial_velocity_m_s=v, kind="emergency",
                                key_prefix="landasap")
        except ConfigError:
            continue
        rm = 1.0 - traj.duration_s / t_eod_s
        if best is None or rm > best.reachability_margin:
            best = LandASAPChoice(s, traj, traj.duration_s, rm, fp, cands)
    return best
