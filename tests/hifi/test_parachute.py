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
