"""LandASAP footprint: double-integrator reach against closed forms and an LP, the footprint's
shape (symmetric at rest, asymmetric at 9 m/s and low EOD, growing with EOD), site choice."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from uascma.hifi.contingency.config import default_landing_config, load_landing_config
from uascma.hifi.contingency.footprint import (
    ReachLimits,
    footprint,
    landing_time_s,
    min_time_1d,
    min_time_1d_array,
    min_time_trajectory,
    plan_landasap,
    reach_1d,
    reach_curve,
)
from uascma.hifi.world.landing_sites import CastagnoSites, LandingSite, RoofSites, usable_sites

LIM = ReachLimits(2.0, 3.0, 9.0, 2.0, 3.0)


def _euler_reach(v0, a, vmax, t, dt=1e-4):
    x, v = 0.0, min(max(v0, -vmax), vmax)
    for _ in range(round(t / dt)):
        v_new = min(max(v + a * dt, -vmax), vmax)
        x += 0.5 * (v + v_new) * dt
        v = v_new
    return x


@pytest.mark.parametrize("v0,a,t", [(0.0, 2.0, 3.0), (0.0, 2.0, 8.0), (9.0, -2.0, 1.0),
                                    (9.0, -2.0, 20.0), (4.0, 3.0, 5.0), (-3.0, -1.5, 2.0),
                                    (5.0, 0.0, 4.0)])
def test_reach_1d_matches_integration(v0, a, t):
    assert reach_1d(v0, a, 9.0, t) == pytest.approx(_euler_reach(v0, a, 9.0, t), abs=2e-3)


def test_reach_1d_closed_form():
    # unsaturated: x = v0 t + a t^2 / 2; saturated: accelerate to v_max then cruise
    assert reach_1d(1.0, 2.0, 9.0, 3.0) == pytest.approx(1.0 * 3 + 0.5 * 2 * 9)
    t_sat = (9.0 - 1.0) / 2.0
    assert reach_1d(1.0, 2.0, 9.0, 10.0) == pytest.approx(
        1.0 * t_sat + 0.5 * 2 * t_sat**2 + 9.0 * (10.0 - t_sat))


def _lp_feasible(x_target, v0, a, vmax, t_total, n=240):
    """Is there a piecewise-constant acceleration on n steps reaching rest at x_target?"""
    dt = t_total / n
    # v_k = v0 + dt * sum_{j<k} a_j ; x_n = v0 T + sum_j a_j dt (T - (j + 0.5) dt)
    low = np.tril(np.ones((n, n))) * dt  # v_{k+1} - v0
    a_eq = np.vstack([np.full(n, dt), dt * (t_total - (np.arange(n) + 0.5) * dt)])
    b_eq = np.array([-v0, x_target - v0 * t_total])
    a_ub = np.vstack([low, -low])
    b_ub = np.concatenate([np.full(n, vmax - v0), np.full(n, vmax + v0)])
    r = linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                bounds=[(-a, a)] * n, method="highs")
    return r.status == 0


@pytest.mark.parametrize("x,v0,a", [(100.0, 9.0, 2.0), (-50.0, 9.0, 2.0), (10.0, 9.0, 2.0),
                                    (30.0, 0.0, 3.0), (-200.0, 0.0, 3.0), (5.0, -4.0, 2.0)])
def test_min_time_1d_is_the_lp_minimum(x, v0, a):
    t, phases = min_time_1d(x, v0, a, 9.0)
    assert _lp_feasible(x, v0, a, 9.0, 1.03 * t)
    assert not _lp_feasible(x, v0, a, 9.0, 0.97 * t)
    # the phases integrate to rest at x
    xx, vv = 0.0, v0
    for d, acc in phases:
        xx += vv * d + 0.5 * acc * d * d
        vv += acc * d
    assert xx == pytest.approx(x, abs=1e-9) and vv == pytest.approx(0.0, abs=1e-9)


def test_vectorised_min_time_agrees_with_the_scalar_one():
    rng = np.random.default_rng(5)
    x = rng.uniform(-400, 400, 200)
    for v0 in (-9.0, -2.0, 0.0, 4.0, 9.0, 12.0):
        want = [min_time_1d(xi, v0, 2.0, 9.0)[0] for xi in x]
        assert np.allclose(min_time_1d_array(x, v0, 2.0, 9.0), want, rtol=1e-12, atol=1e-12)


def _integrated_curve(v0, t, lim, n=72, dt=1e-3):
    """Brute force: constant thrust direction, small steps, speed clipped to v_max."""
    phi = 2 * np.pi * np.arange(n) / n
    a = np.column_stack([lim.longitudinal_accel_m_s2 * np.cos(phi),
                         lim.lateral_accel_m_s2 * np.sin(phi)])
    p = np.zeros((n, 2))
    v = np.tile([v0, 0.0], (n, 1))
    for _ in range(round(t / dt)):
        vn = v + a * dt
        sp = np.linalg.norm(vn, axis=1, keepdims=True)
        vn = np.where(sp > lim.max_speed_m_s, vn * lim.max_speed_m_s / sp, vn)
        p += 0.5 * (v + vn) * dt
        v = vn
    return p


@pytest.mark.parametrize("v0,t", [(9.0, 1.0), (9.0, 6.0), (9.0, 20.0), (4.0, 10.0),
                                  (0.0, 12.0)])
def test_reach_curve_matches_brute_force_integration(v0, t):
    got = reach_curve([v0, 0.0], t, LIM)
    want = _integrated_curve(v0, t, LIM)
    assert np.abs(got - want).max() < 0.02 * max(1.0, t)


def test_reach_curve_at_rest_is_the_1d_reach_along_each_thrust_direction():
    phi = 2 * np.pi * np.arange(72) / 72
    a = np.hypot(2.0 * np.cos(phi), 3.0 * np.sin(phi))
    for t in (1.0, 3.0, 20.0):
        r = np.linalg.norm(reach_curve([0.0, 0.0], t, LIM), axis=1)
        assert np.allclose(r, reach_1d(0.0, a, 9.0, t), rtol=1e-9)


def test_footprint_at_9_m_s_matches_the_closed_form_reach():
    for t in (1.0, 3.0, 20.0):
        fp = footprint([0.0, 0.0], [9.0, 0.0], t, LIM, 360)
        x0, y0, x1, y1 = fp.polygon.bounds
        assert x1 == pytest.approx(9.0 * t, rel=1e-9)  # already at v_max
        assert x0 == pytest.approx(_euler_reach(9.0, -2.0, 9.0, t), abs=2e-3)
        # laterally it can do no better than a 1-D start from rest, and not much worse
        box = reach_1d(0.0, 3.0, 9.0, t)
        assert 0.8 * box < y1 <= box + 1e-9 and y0 == pytest.approx(-y1)


def test_footprint_is_symmetric_at_zero_speed():
    for t in (1.0, 5.0, 20.0):
        fp = footprint([10.0, -5.0], [0.0, 0.0], t, LIM)
        poly = shapely.affinity.translate(fp.polygon, -10.0, 5.0)
        for fx, fy in ((-1, 1), (1, -1), (-1, -1)):
            m = shapely.affinity.scale(poly, fx, fy, origin=(0, 0))
            assert poly.symmetric_difference(m).area < 1e-6 * poly.area
        assert fp.contains(np.array([10.0]), np.array([-5.0]))[0]


def test_footprint_is_asymmetric_at_low_eod_and_high_speed():
    fp1 = footprint([0.0, 0.0], [9.0, 0.0], 1.0, LIM)
    # at 1 s it cannot brake and turn: all of it lies ahead, 8 to 9 m out, 3 m wide
    x0, _, x1, _ = fp1.polygon.bounds
    assert x0 == pytest.approx(8.0) and x1 == pytest.approx(9.0)
    assert not fp1.contains(np.array([0.0]), np.array([0.0]))[0]
    fp20 = footprint([0.0, 0.0], [9.0, 0.0], 20.0, LIM)
    x0, _, x1, _ = fp20.polygon.bounds
    assert fp20.contains(np.array([0.0]), np.array([0.0]))[0]
    assert x1 > 1.5 * -x0 > 0  # reaches farther ahead than behind
    # the heading follows the velocity: rotating the velocity rotates the footprint
    th = math.radians(37.0)
    rot = footprint([0.0, 0.0], [9 * math.cos(th), 9 * math.sin(th)], 20.0, LIM)
    back = shapely.affinity.rotate(rot.polygon, -37.0, origin=(0, 0))
    assert back.symmetric_difference(fp20.polygon).area < 1e-6 * fp20.area_m2


@pytest.mark.parametrize("speed", [0.0, 4.5, 9.0])
def test_footprint_grows_with_eod(speed):
    areas = [footprint([0, 0], [speed, 0], t, LIM).area_m2 for t in np.linspace(0.5, 60, 40)]
    assert np.all(np.diff(areas) > 0)
    # once the vehicle can stop and turn back, each footprint contains the smaller ones
    big = [footprint([0, 0], [speed, 0], t, LIM).polygon for t in (20.0, 30.0, 45.0)]
    assert big[1].buffer(1e-6).contains(big[0]) and big[2].buffer(1e-6).contains(big[1])


def test_min_time_trajectory_respects_the_limits():
    p0 = np.array([5.0, -3.0, 80.0])
    v0 = np.array([6.0, 6.0, 0.0])
    tgt = np.array([-60.0, 40.0, 21.0])
    tr = min_time_trajectory(p0, v0, tgt, LIM)
    s = tr.samples
    assert np.allclose(s[0, 0:3], p0) and np.allclose(s[0, 3:6], v0, atol=1e-9)
    assert np.allclose(s[-1, 0:3], tgt)
    e_lon = v0[:2] / np.linalg.norm(v0[:2])
    e_lat = np.array([-e_lon[1], e_lon[0]])
    acc = s[:, 6:8]
    assert np.abs(acc @ e_lon).max() <= 2.0 + 1e-9 and np.abs(acc @ e_lat).max() <= 3.0 + 1e-9
    vel = s[:, 3:5]
    assert np.abs(vel @ e_lon).max() <= 9.0 + 1e-9 and np.abs(vel @ e_lat).max() <= 9.0 + 1e-9
    assert s[:, 5].min() >= -2.0 - 1e-9
    # velocity integrates to the positions (consistent reference for the GNC)
    steps = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * tr.dt_s, axis=0)
    integ = p0[:2] + np.vstack([[0.0, 0.0], steps])
    assert np.abs(integ - s[:, 0:2]).max() < 0.05
    assert tr.duration_s == pytest.approx(landing_time_s(p0, v0, tgt, LIM, 3.0), abs=0.06)


def _site(i, x, y, alt=20.0, risk=0.3):
    return LandingSite(f"t{i}", x, y, alt, 5.0, risk, None, "test")


def test_landasap_picks_the_largest_rm_inside_the_footprint():
    rng = np.random.default_rng(1)
    sites = [_site(i, *rng.uniform(-300, 300, 2), alt=rng.uniform(10, 60)) for i in range(300)]
    p = np.array([0.0, 0.0, 80.0])
    v = np.array([9.0, 0.0, 0.0])
    st = default_landing_config().footprint
    for t_eod in (8.0, 30.0, 90.0):
        ch = plan_landasap(p, v, t_eod, sites, st)
        fp = footprint(p, v, t_eod, ReachLimits.from_settings(st))
        inside = [s for s in sites if fp.contains(np.array([s.x_m]), np.array([s.y_m]))[0]]
        if not inside:
            assert ch is None
            continue
        assert ch.site in inside
        up = np.array([0, 0, 1.0])
        best = max(1 - (landing_time_s(p, v, s.position_m + up) + 3.0) / t_eod
                   for s in inside)
        assert ch.candidates[0][2] == pytest.approx(best)
        assert {c[0] for c in ch.candidates} == set(inside)
        assert ch.reachability_margin == pytest.approx(1 - ch.flight_time_s / t_eod)
    assert plan_landasap(p, v, 1.0, [_site(0, -20.0, 0.0)], st) is None  # behind: not reachable


def test_landasap_ranks_every_candidate_by_rm_then_risk_then_input_order():
    rng = np.random.default_rng(5)
    sites = [_site(i, *rng.uniform(-200, 200, 2), alt=rng.uniform(10, 60)) for i in range(200)]
    # copies on the same pads with other risks: equal RM, ranked by risk, then input order
    sites += [LandingSite(f"r{i}", s.x_m, s.y_m, s.altitude_m, s.radius_m, float(risk), None,
                          "test")
              for i, (s, risk) in enumerate(zip(sites[:40], rng.choice([0.1, 0.9], 40),
                                                strict=True))]
    sites += [LandingSite(f"d{i}", s.x_m, s.y_m, s.altitude_m, s.radius_m, s.risk, None, "test")
              for i, s in enumerate(sites[:20])]
    p, v = np.array([0.0, 0.0, 80.0]), np.array([6.0, 2.0, 0.0])
    st = default_landing_config().footprint
    ch = plan_landasap(p, v, 60.0, sites, st)
    up = np.array([0, 0, default_landing_config().sites.touchdown_height_m])
    ref = []
    for k, s in enumerate(sites):  # one site at a time, Python's sort on (-RM, risk, index)
        if ch.footprint.contains(np.array([s.x_m]), np.array([s.y_m]))[0]:
            t = landing_time_s(p, v, s.position_m + up, hold_s=3.0)
            ref.append((-(1.0 - t / 60.0), s.risk, k, s, t))
    ref.sort(key=lambda r: r[:3])
    assert len(ref) > 100
    assert [c[0] for c in ch.candidates] == [r[3] for r in ref]
    np.testing.assert_allclose([c[1] for c in ch.candidates], [r[4] for r in ref], rtol=1e-12)
    np.testing.assert_allclose([c[2] for c in ch.candidates], [-r[0] for r in ref], rtol=1e-12)


def test_landasap_with_the_city_planner_clears_the_geofences(mission):
    cfg = load_landing_config()
    city = mission.city
    off = cfg.sites.castagno_datum_offset_m
    sites = usable_sites(CastagnoSites(mission.frame, city, datum_offset_m=off).sites()
                         + RoofSites(city, cfg.roof_sites).sites(), city, cfg.sites, 5.0, 5.0)
    plan = mission.plan
    k = int(200.0 / plan.dt_s)  # cruise, 200 s into the delivery
    p, v = plan.samples[k, 0:3], plan.samples[k, 3:6]
    ch = plan_landasap(p, v, 60.0, sites, cfg.footprint, planner=mission.city_planner)
    assert ch is not None
    assert ch.footprint.contains(np.array([ch.site.x_m]), np.array([ch.site.y_m]))[0]
    bad = city.geofence_violations(ch.trajectory.positions, 5.0, 5.0,
                                   exempt=(ch.site.building,))
    assert len(bad) == 0
    assert np.allclose(ch.trajectory.positions[-1],
                       ch.site.position_m + np.array([0, 0, cfg.sites.touchdown_height_m]))
    assert ch.trajectory.kind == "emergency"


def test_figures_are_written(tmp_path, mission):
    from uascma.report.landing import figure_footprint_cone, figure_landasap_map

    p = figure_footprint_cone(tmp_path / "cone.png", 9.0, (1.0, 10.0, 20.0), LIM)
    assert p.stat().st_size > 10_000
    plan = mission.plan
    k = int(180.0 / plan.dt_s)
    pos, vel = plan.samples[k, 0:3], plan.samples[k, 3:6]
    sites = [_site(i, pos[0] + dx, pos[1] + dy, alt=30.0)
             for i, (dx, dy) in enumerate([(60, 20), (-40, 80), (150, -10)])]
    ch = plan_landasap(pos, vel, 40.0, sites)
    assert ch is not None
    q = figure_landasap_map(tmp_path / "map.png", mission.city, sites, ch, pos, vel,
                            plan.positions[:, :2])
    assert q.stat().st_size > 10_000


def test_landasap_in_a_flight_lands_on_the_chosen_roof(mission, cfg):
    """A 1 Hz decision hook at 200 s runs LandASAP from the vehicle's state with the flight's
    own EOD, swaps the plan in; the flight ends LANDED on the chosen roof."""
    from uascma.hifi.mission import build_flight
    from uascma.hifi.vehicle.flight import ExitStatus

    lc = load_landing_config()
    city = mission.city
    off = lc.sites.castagno_datum_offset_m
    sites = usable_sites(CastagnoSites(mission.frame, city, datum_offset_m=off).sites()
                         + RoofSites(city, lc.roof_sites).sites(), city, lc.sites, 5.0, 5.0)
    got = {}

    def decide(sim, t_s):
        if abs(t_s - 200.0) < 1e-9:
            ch = plan_landasap(sim.position_m, sim.velocity_m_s, sim.t_eod_s, sites,
                               lc.footprint, planner=mission.city_planner)
            got["choice"] = ch
            sim.set_plan(ch.trajectory)

    sim = build_flight(cfg.with_overrides(wind_speed_m_s=0.0), mission, decision=decide)
    rec = sim.run()
    ch = got["choice"]
    assert rec.exit_status is ExitStatus.LANDED, rec.reason
    end = rec.log[-1, 1:4]
    assert np.hypot(end[0] - ch.site.x_m, end[1] - ch.site.y_m) < min(ch.site.radius_m, 2.0)
    assert city.building_at(end[0], end[1], end[2] - 2.0) == ch.site.building
    assert ch.reachability_margin > 0
    assert rec.flight_time_s < 200.0 + ch.flight_time_s + 1.0


@pytest.mark.parametrize("v0,t", [(9.0, 5.0), (9.0, 20.0), (0.0, 10.0), (5.0, 8.0)])
def test_random_admissible_controls_end_near_or_inside_the_footprint(v0, t):
    """The footprint is an approximation (constant thrust direction): trajectories with random
    switched thrust directions on the acceleration ellipse, speed clipped, end inside it or
    within 2 % of its size (measured: at most 1 %; docs/landing.md)."""
    rng = np.random.default_rng(11)
    n, dt = 800, 0.02
    fp = footprint([0.0, 0.0], [v0, 0.0], t, LIM, 360).polygon
    p = np.zeros((n, 2))
    v = np.tile([v0, 0.0], (n, 1))
    switch = np.sort(rng.uniform(0, t, (n, 2)), axis=1)
    phase = rng.uniform(0, 2 * np.pi, (n, 3))
    for k in range(round(t / dt)):
        j = (k * dt > switch[:, 0]).astype(int) + (k * dt > switch[:, 1]).astype(int)
        f = phase[np.arange(n), j]
        vn = v + np.column_stack([2.0 * np.cos(f), 3.0 * np.sin(f)]) * dt
        sp = np.linalg.norm(vn, axis=1, keepdims=True)
        vn = np.where(sp > 9.0, vn * 9.0 / sp, vn)
        p += 0.5 * (v + vn) * dt
        v = vn
    inside = shapely.contains_xy(fp, p[:, 0], p[:, 1])
    dist = shapely.distance(fp.exterior, shapely.points(p[~inside]))
    assert inside.mean() > 0.85
    assert (dist.max() if len(dist) else 0.0) < 0.02 * math.sqrt(fp.area)


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.5, 9.0), t=st.floats(0.2, 30.0), heading=st.floats(0, 2 * math.pi))
def test_the_start_is_inside_once_the_vehicle_can_brake_and_come_back(speed, t, heading):
    """Braking at a_lon from v0 returns to the start at T* = 2 v0 / a_lon (closed form): the
    start is inside the footprint exactly for T >= T*, whatever the heading."""
    t_star = 2.0 * speed / LIM.longitudinal_accel_m_s2
    assume(abs(t - t_star) > 0.02 * t_star + 0.01)
    v = speed * np.array([math.cos(heading), math.sin(heading)])
    fp = footprint([3.0, -7.0], v, t, LIM, 180)
    assert fp.contains(np.array([3.0]), np.array([-7.0]))[0] == (t > t_star)
