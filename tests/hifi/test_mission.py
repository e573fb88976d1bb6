"""The delivery mission over Manhattan: plan, geofences, calm and windy flights, hooks."""

from __future__ import annotations

import numpy as np
import pytest

from uascma.hifi.mission import build_flight, fly
from uascma.hifi.vehicle.flight import ExitStatus, PeriodicHook
from uascma.hifi.vehicle.trajectory import time_parametrize

# Documented bound (docs/hifi.md): tracking error with the default wind (5 m/s steady, Dryden
# turbulence, 1-cosine gusts of up to 3 m/s).
WINDY_TRACKING_BOUND_M = 2.0


def test_plan_is_long_enough_and_under_the_ceiling(mission, cfg):
    plan = mission.plan
    assert 2000.0 < plan.length_m < 3500.0
    assert plan.duration_s > 200.0  # room for a spall at ~161 s and a jam at ~179 s
    assert plan.positions[:, 2].max() <= cfg.planner.ceiling_m + 1e-9
    speed = np.linalg.norm(plan.samples[:, 3:6], axis=1)
    assert speed.max() == pytest.approx(cfg.planner.cruise_speed_m_s, rel=0.05)


def test_plan_is_not_a_straight_line_through_buildings(mission):
    """The straight segment between start and destination at cruise height crosses buildings
    taller than the ceiling allows; the plan does not."""
    a = mission.start_m.copy()
    b = mission.destination_m.copy()
    a[2] = b[2] = 90.0
    s = np.linspace(0, 1, 2000)[:, None]
    line = a * (1 - s) + b * s
    assert len(mission.city.geofence_violations(line, 5.0, 5.0)) > 0
    assert len(mission.city.geofence_violations(mission.plan.positions, 5.0, 5.0)) == 0


def test_calm_delivery_completes_within_1m_and_outside_geofences(cfg, mission):
    rec = fly(cfg, wind_speed_m_s=0.0)
    assert rec.exit_status is ExitStatus.COMPLETED, rec.reason
    assert rec.max_tracking_error_m < 1.0
    flown = rec.log[:, 1:4]
    assert len(mission.city.geofence_violations(flown, cfg.planner.clearance_m,
                                                cfg.planner.vertical_clearance_m)) == 0
    assert rec.distance_m == pytest.approx(mission.plan.length_m, rel=0.02)
    assert 0.0 < rec.final_soc < 1.0


def test_windy_delivery_completes_within_documented_bound(cfg):
    for seed in range(10):
        rec = fly(cfg, seed=seed)
        assert rec.exit_status is ExitStatus.COMPLETED, rec.reason
        assert rec.max_tracking_error_m < WINDY_TRACKING_BOUND_M
        wind = rec.log[:, 19:22]
        assert np.std(wind[:, 0]) > 0.05  # the turbulence is there


@pytest.mark.slow
@pytest.mark.parametrize("wind_m_s", [5.0, 10.0])
def test_many_windy_deliveries(cfg, wind_m_s):
    """50 seeds at the default and at twice the default wind: all complete within the bound."""
    for seed in range(50):
        rec = fly(cfg, seed=seed, wind_speed_m_s=wind_m_s)
        assert rec.exit_status is ExitStatus.COMPLETED, (seed, rec.reason)
        assert rec.max_tracking_error_m < WINDY_TRACKING_BOUND_M, seed


def test_same_seed_same_flight(cfg):
    a = fly(cfg, seed=3)
    b = fly(cfg, seed=3)
    np.testing.assert_array_equal(a.log, b.log)
    c = fly(cfg, seed=4)
    assert not np.array_equal(a.log, c.log)


def test_battery_health_orders_the_margin(cfg):
    rm = {}
    for bh in "GMP":
        rec = fly(cfg, battery=bh, wind_speed_m_s=0.0)
        rm[bh] = rec.second("reachability_margin")[0]
    assert rm["G"] > 0.3  # comfortable
    assert 0.0 < rm["M"] < 0.25  # thin
    assert rm["P"] < rm["M"]


def test_decision_hook_runs_at_1hz_and_can_swap_the_plan(cfg, mission):
    """A 1 Hz hook switches to an emergency landing plan at t = 20 s; the flight ends LANDED."""
    calls = []

    def decide(sim, t):
        calls.append(t)
        if abs(t - 20.0) < 1e-9:
            p = sim.position_m
            v = sim.velocity_m_s
            speed = float(np.linalg.norm(v))
            stop = p + v / speed * (speed**2 / (2 * 2.0) + 5.0)  # straight on, then up 5 m
            up = stop + np.array([0.0, 0.0, 5.0])
            pts = np.array([p, stop, up])
            plan = time_parametrize(pts, 9.0, 3.0, 2.0, 2.0, 3.0, initial_speed_m_s=speed)
            plan.kind = "emergency"
            sim.set_plan(plan)

    sim = build_flight(cfg.with_overrides(wind_speed_m_s=0.0), mission,
                       hooks=(PeriodicHook(decide, 1.0),))
    rec = sim.run()
    assert rec.exit_status is ExitStatus.LANDED, rec.reason
    assert np.allclose(np.diff(calls), 1.0)
    assert calls[0] == pytest.approx(1.0)
    assert any("emergency" in e for _, e in rec.events)
    assert rec.second("t_remaining_s")[-2] < 10.0


def test_jam_at_cruise_detected_one_second_late_is_survived(cfg, mission):
    """A rotor seizes at 179 s; the allocation is reconfigured (rotors k and k+3 off) 1 s later.
    The vehicle rides out the undetected second (rotor-speed feedback), then flies on as a
    quadrotor: the current jumps and the EOD drops, the paper's case-study mechanism."""
    k = 1

    def fault(sim, t):
        if abs(t - 179.0) < 1e-9:
            jam = np.zeros(6)
            jam[k] = 1.0
            sim.set_rotor_health(jammed=jam)
        if abs(t - 180.0) < 1e-9:
            w = np.ones(6, dtype=bool)
            w[[k, k + 3]] = False
            sim.set_working_rotors(w)

    sim = build_flight(cfg.with_overrides(wind_speed_m_s=0.0), mission,
                       hooks=(PeriodicHook(fault, 1.0),))
    rec = sim.run()
    assert rec.exit_status is ExitStatus.COMPLETED, rec.reason
    assert rec.max_tracking_error_m < 2.0
    t = rec.column("t_s")
    cur = rec.column("current_a")
    before = cur[(t > 170) & (t < 178)].mean()
    after = cur[(t > 185) & (t < 195)].mean()
    assert after > 1.1 * before
    ts = rec.second("t_s")
    eod = rec.second("t_eod_s")
    drop = eod[np.searchsorted(ts, 179.0)] - eod[np.searchsorted(ts, 181.0)]
    assert drop > 10.0  # far more than the 2 s that pass
    assert rec.second("n_working_rotors")[-1] == 4


def test_flight_does_not_depend_on_the_hook_periods(cfg, mission):
    """Hooks at 50 Hz and every 0.3 s cut the flight into other chunks; the flight, its 10 Hz
    log and its 1 Hz EOD rows are the same, and the config's decision slot runs at 1 Hz."""
    base = fly(cfg, seed=2)
    calls = {"fast": 0, "odd": [], "decision": []}

    def fast(sim, t):
        calls["fast"] += 1

    def odd(sim, t):
        calls["odd"].append(t)

    sim = build_flight(cfg.with_overrides(seed=2), mission,
                       hooks=(PeriodicHook(fast, 0.02), PeriodicHook(odd, 0.3)),
                       decision=lambda sim, t: calls["decision"].append(t))
    rec = sim.run()
    np.testing.assert_array_equal(rec.log, base.log)
    np.testing.assert_array_equal(rec.seconds, base.seconds)
    assert np.allclose(np.diff(rec.column("t_s")), 0.1)
    assert calls["fast"] == pytest.approx(rec.flight_time_s / 0.02, abs=2)
    assert np.allclose(np.diff(calls["odd"]), 0.3)
    assert np.allclose(np.diff(calls["decision"]), 1.0)


def test_emergency_landing_on_a_rooftop_from_mid_flight(cfg, mission):
    """At 200 s a hook plans, from the vehicle's position and velocity, a landing on the roof of a
    nearby building (its own geofence exempt) and swaps it in: the flight ends LANDED on the roof,
    and the emergency trajectory clears every other geofence."""
    import shapely

    from uascma.errors import ConfigError

    planner = mission.city_planner
    city = mission.city
    got = {}

    def land(sim, t):
        if abs(t - 200.0) < 1e-9:
            p = sim.position_m
            for b in city._tree.query(shapely.Point(p[0], p[1]).buffer(300.0)):
                poly, h = city.polygons[b], city.heights_m[b]
                if not (15.0 < h < 80.0 and poly.area > 600.0):
                    continue
                q = poly.representative_point()
                try:
                    plan = planner.plan(p, np.array([q.x, q.y, h + 1.0]), exempt_buildings=(b,),
                                        initial_velocity_m_s=sim.velocity_m_s, kind="emergency")
                except ConfigError:
                    continue
                got.update(building=int(b), plan=plan)
                sim.set_plan(plan)
                return

    sim = build_flight(cfg.with_overrides(wind_speed_m_s=0.0), mission, decision=land)
    rec = sim.run()
    assert "plan" in got
    assert rec.exit_status is ExitStatus.LANDED, rec.reason
    b = got["building"]
    end = rec.log[-1, 1:4]
    assert city.building_at(end[0], end[1], end[2] - 2.0) == b  # on that roof
    viol = city.geofence_violations(got["plan"].positions, cfg.planner.clearance_m,
                                    cfg.planner.vertical_clearance_m, exempt=(b,))
    assert len(viol) == 0
    assert rec.max_tracking_error_m < 1.5
