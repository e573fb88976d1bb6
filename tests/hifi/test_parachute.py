"""Terminate's parachute descent: terminal velocity, drift with a steady wind, touchdown."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uascma.hifi.contingency.config import ParachuteSettings, load_landing_config
from uascma.hifi.contingency.parachute import (
    canopy_drag_kg_per_m,
    parachute_descent,
    terminal_velocity_m_s,
    touchdown_kinetic_energy_j,
)
from uascma.hifi.vehicle.flight import HeightMap

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

ST = load_landing_config().parachute


def test_terminal_velocity_is_the_closed_form(airframe):
    af = airframe
    area = math.pi * ST.canopy_diameter_m**2 / 4
    vt = math.sqrt(2 * af.mass_kg * af.gravity_m_s2
                   / (af.air_density_kg_m3 * ST.canopy_drag_coefficient * area))
    assert terminal_velocity_m_s(af.mass_kg, af.gravity_m_s2, af.air_density_kg_m3,
                                 ST.canopy_drag_coefficient, area) == pytest.approx(vt)
    assert 4.0 < vt < 6.5  # a usual drone-parachute descent rate
    d = parachute_descent([0, 0, 120.0], [0, 0, 0], af, ST, include_body_drag=False)
    assert -d.touchdown_velocity_m_s[2] == pytest.approx(vt, rel=1e-6)
    # with the body's vertical drag in parallel: sqrt(m g / (k + c_z))
    d2 = parachute_descent([0, 0, 120.0], [0, 0, 0], af, ST)
    k = canopy_drag_kg_per_m(ST, af.air_density_kg_m3)
    vt2 = math.sqrt(af.mass_kg * af.gravity_m_s2 / (k + af.drag_coefficient_kg_per_m[2]))
    assert -d2.touchdown_velocity_m_s[2] == pytest.approx(vt2, rel=1e-6)
    assert touchdown_kinetic_energy_j(d2, af.mass_kg) == pytest.approx(
        0.5 * af.mass_kg * vt2**2, rel=1e-5)


def test_free_fall_during_the_deployment_delay(airframe):
    st = ParachuteSettings(1.5, 0.85, 1.0, 0.001)
    d = parachute_descent([0, 0, 10.0], [0, 0, 0], airframe, st, include_body_drag=False)
    i = int(np.argmin(np.abs(d.t_s - 1.0)))
    assert d.positions_m[i, 2] == pytest.approx(10.0 - 0.5 * airframe.gravity_m_s2, abs=1e-3)
    assert d.velocities_m_s[i, 2] == pytest.approx(-airframe.gravity_m_s2, abs=2e-3)


@pytest.mark.parametrize("speed,from_deg", [(5.0, 240.0), (10.0, 0.0), (2.0, 90.0)])
def test_drift_is_wind_times_descent_time_in_steady_wind(airframe, speed, from_deg):
    th = math.radians(from_deg)
    w = -speed * np.array([math.sin(th), math.cos(th), 0.0])  # blowing from from_deg
    # drifting with the wind already: the horizontal relative air speed stays zero
    d = parachute_descent([10.0, -4.0, 90.0], w, airframe, ST, wind_m_s=w)
    drift = d.touchdown_m[:2] - np.array([10.0, -4.0])
    assert np.allclose(drift, w[:2] * d.descent_time_s, atol=1e-9)
    # from hover: it lags the wind by about v_t / g at the start, then drifts with it
    d0 = parachute_descent([10.0, -4.0, 90.0], [0, 0, 0], airframe, ST, wind_m_s=w)
    drift0 = d0.touchdown_m[:2] - np.array([10.0, -4.0])
    full = w[:2] * d0.descent_time_s
    assert np.linalg.norm(drift0 - full) < speed * 2.0
    assert np.dot(drift0, w[:2]) / (np.linalg.norm(drift0) * speed) > 0.999
    assert np.allclose(d0.velocities_m_s[-1, :2], w[:2], atol=0.05)


def test_touchdown_on_a_roof_and_from_cruise(airframe):
    hm = np.zeros((100, 100))
    hm[40:60, :] = 30.0  # a 20 m wide block 30 m tall, x in [40, 60)
    height = HeightMap(hm, 0.0, 0.0, 1.0)
    d = parachute_descent([50.0, 50.0, 80.0], [0, 0, 0], airframe, ST, heightmap=height)
    assert d.touchdown_m[2] == pytest.approx(30.0)
    # from 9 m/s cruise: it carries on some metres before the canopy stops it
    d2 = parachute_descent([0.0, 0.0, 80.0], [9.0, 0.0, 0.0], airframe, ST)
    assert 9.0 < d2.touchdown_m[0] < 40.0 and abs(d2.touchdown_m[1]) < 1e-9
    assert d2.touchdown_m[2] == 0.0 and d2.descent_time_s > 80.0 / 6.5


def test_terminate_in_a_flight_and_the_touchdown(mission, cfg):
    """A 1 Hz hook terminates the flight at 150 s; the descent from the vehicle's state drifts
    with the mean wind and lands on the ground or a roof of the flight's height map."""
    from uascma.hifi.mission import build_flight
    from uascma.hifi.vehicle.flight import ExitStatus

    got = {}

    def decide(sim, t_s):
        if abs(t_s - 150.0) < 1e-9:
            got["descent"] = parachute_descent(sim.position_m, sim.velocity_m_s, sim.airframe,
                                               ST, wind_m_s=sim.wind_mean_m_s,
                                               heightmap=sim.heightmap)
            got["p"] = sim.position_m
            sim.terminate("Terminate: parachute")

    rec = build_flight(cfg, mission, decision=decide).run()
    assert rec.exit_status is ExitStatus.TERMINATED
    d = got["descent"]
    td = d.touchdown_m
    ground = mission.heightmap.height_at(np.array([td[0]]), np.array([td[1]]))[0]
    assert td[2] == pytest.approx(ground, abs=1e-9)
    drift = td[:2] - got["p"][:2]
    w = cfg.wind.mean_m_s[:2]
    assert np.dot(drift, w) > 0  # carried downwind
    assert d.touchdown_speed_m_s < 8.0


def _numpy_descent(p, v, af, st, wind, heightmap):
    """An independent form of the descent: RK4 on NumPy 3-vectors (the module's loop before it
    was compiled), stopping at the interpolated crossing of the height map."""
    m, g = af.mass_kg, af.gravity_m_s2
    k_chute = canopy_drag_kg_per_m(st, af.air_density_kg_m3)
    c = np.asarray(af.drag_coefficient_kg_per_m, dtype=float)

    def ground(q):
        return float(heightmap.height_at(np.array([q[0]]), np.array([q[1]]))[0])

    def accel(u, k):
        rel = u - wind
        return np.array([0.0, 0.0, -g]) - (c + k) * float(np.linalg.norm(rel)) * rel / m

    dt = st.integration_step_s
    p, v = np.array(p, dtype=float), np.array(v, dtype=float)
    ts, ps = [0.0], [p]
    for i in range(10**6):
        t = i * dt
        k = k_chute if t >= st.deployment_delay_s - 1e-9 else 0.0
        k1v = accel(v, k)
        k2v = accel(v + dt / 2 * k1v, k)
        k3v = accel(v + dt / 2 * k2v, k)
        k4v = accel(v + dt * k3v, k)
        p_new = p + dt / 6 * (v + 2 * (v + dt / 2 * k1v) + 2 * (v + dt / 2 * k2v) + (v + dt * k3v))
        v_new = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        h_old, h_new = p[2] - ground(p), p_new[2] - ground(p_new)
        if h_new <= 0.0:
            fr = h_old / (h_old - h_new) if h_old > h_new else 1.0
            td = p + fr * (p_new - p)
            td[2] = ground(td)
            return np.array([*ts, t + fr * dt]), np.array([*ps, td])
        p, v = p_new, v_new
        ts.append(t + dt)
        ps.append(p)
    raise AssertionError("no touchdown")


def test_compiled_descent_is_the_numpy_descent_and_its_own_python_source(mission, airframe):
    rng = np.random.default_rng(11)
    b0 = mission.heightmap
    lo = np.array([b0.x0_m, b0.y0_m])
    hi = lo + b0.res_m * np.array(b0.heights_m.shape)
    for k in range(6):
        p = np.array([*rng.uniform(lo, hi), rng.uniform(60.0, 120.0)])
        v = rng.normal(size=3) * 4.0
        w = np.array([*rng.normal(size=2) * 4.0, 0.0])
        t_ref, p_ref = _numpy_descent(p, v, airframe, ST, w, b0)
        d = parachute_descent(p, v, airframe, ST, wind_m_s=w, heightmap=b0)
        np.testing.assert_allclose(d.t_s, t_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(d.positions_m, p_ref, rtol=1e-12, atol=1e-12)
        if k < 2:  # the same source run as plain Python (slow): the same numbers, bit for bit
            dp = parachute_descent(p, v, airframe, ST, wind_m_s=w, heightmap=b0, compiled=False)
            np.testing.assert_array_equal(dp.positions_m, d.positions_m)
            np.testing.assert_array_equal(dp.velocities_m_s, d.velocities_m_s)
    # calm, on flat ground, starting on it: one row
    d = parachute_descent([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], airframe, ST)
    assert len(d.t_s) == 1 and d.descent_time_s == 0.0
