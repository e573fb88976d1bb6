"""Physics checks of the vehicle, rotors and battery (compiled kernels; one test checks the
interpreted ones)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hifi_helpers import gnc, hover_plan, make_battery, square_plan
from scipy.integrate import quad

from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.battery import Battery, PackParams, ocv_cell_v
from uascma.hifi.vehicle.flight import FlightSim


def test_hover_thrust_equals_weight(airframe):
    sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=8.0), **gnc())
    rec = sim.run(max_time_s=8.0)
    w = sim.rotor_speeds_rad_s
    assert w.shape == (airframe.n_rotors,)
    thrust = airframe.kt * np.sum(w**2)
    assert thrust == pytest.approx(airframe.weight_n, rel=0.01)
    np.testing.assert_allclose(w, airframe.hover_rotor_speed(), rtol=0.01)
    assert rec.max_tracking_error_m < 0.01


def test_hover_power_matches_momentum_theory(airframe):
    """Ideal momentum-theory power n (W/n)^1.5 / sqrt(2 rho A) equals FM x the simulated shaft
    power within 1 % (the figure of merit is the documented non-ideality, 0.6 here)."""
    sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=8.0), **gnc())
    rec = sim.run(max_time_s=8.0)
    p_el = rec.column("power_w")[-20:].mean()
    p_shaft = (p_el - airframe.avionics_power_w) * airframe.motor_esc_efficiency
    n = airframe.n_rotors
    t = airframe.weight_n / n
    p_ideal = n * t**1.5 / math.sqrt(2 * airframe.air_density_kg_m3 * airframe.rotor_disk_area_m2)
    assert p_ideal == pytest.approx(airframe.figure_of_merit * p_shaft, rel=0.01)
    # and the figure is physical: the real rotor needs more than the ideal power
    assert p_shaft > p_ideal


def test_battery_energy_balance():
    """Energy at the terminals (integral of V I dt) equals the chemical energy released
    (integral of OCV dq, by quadrature of the OCV curve) minus resistive losses minus the energy
    left in the RC capacitors, within 0.5 %."""
    pack = PackParams(4, 1.2, 0.012, 0.006, 30.0, 3.3, 1.0)
    bat = Battery([pack, pack])
    rng = np.random.default_rng(1)
    dt = 0.005
    loads = np.repeat(rng.uniform(150.0, 350.0, 60), int(5.0 / dt))  # 300 s, steps every 5 s
    e_load = 0.0
    for p in loads:
        assert bat.step(p, dt)
        e_load += p * dt
    e_term = bat.out[K.BO_ETERM]
    assert e_term == pytest.approx(e_load, rel=1e-9)
    q = bat.params[0, K.BP_Q]
    soc1 = 1.0 - bat.state[0, 0] / q
    e_chem = 2 * 4 * quad(lambda s: float(ocv_cell_v(s)), soc1, 1.0)[0] * q
    c1 = bat.params[0, K.BP_C1]
    e_cap = 2 * 4 * 0.5 * c1 * bat.state[0, 1] ** 2
    assert e_term == pytest.approx(e_chem - bat.out[K.BO_ELOSS] - e_cap, rel=0.005)


@pytest.mark.parametrize("power_w", [200.0, 300.0])
def test_eod_prediction_matches_simulated_cutoff(power_w):
    """EOD predicted at 1 s steps under a constant load matches the 200 Hz time to cut-off (2 %)."""
    bat = Battery([PackParams(4, 1.2, 0.012, 0.006, 30.0, 3.3, 1.0)] * 2)
    bat.step(power_w, 0.005)
    t_pred = bat.time_to_eod_s(np.array([power_w]), 1.0, 1.0, 7200.0) + 0.005
    dt = 0.005
    t = 0.005
    while bat.out[K.BO_V] >= bat.cutoff_v:
        bat.step(power_w, dt)
        t += dt
        assert t < 7200.0
    assert t_pred == pytest.approx(t, rel=0.02)


def test_eod_prediction_in_flight_is_consistent(airframe):
    """In a hover the EOD falls by about one second per second."""
    sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=30.0), **gnc())
    rec = sim.run(max_time_s=30.0)
    eod = rec.second("t_eod_s")
    slope = np.polyfit(rec.second("t_s")[5:], eod[5:], 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.05)


@pytest.mark.parametrize("k", [0, 1, 2])
def test_quadrotor_with_rotors_k_and_k_plus_3_off_tracks(airframe, k):
    """Rotors k and k+3 jammed and switched off from the start: the remaining four fly the route."""
    plan = square_plan()
    sim = FlightSim(airframe, make_battery(), plan, **gnc())
    working = np.ones(airframe.n_rotors, dtype=bool)
    working[[k, k + 3]] = False
    sim.set_rotor_health(jammed=~working)
    sim.set_working_rotors(working)
    rec = sim.run()
    assert rec.exit_status.value == "completed", rec.reason
    assert rec.max_tracking_error_m < 2.0
    assert np.all(rec.log[:, -airframe.n_rotors:][:, [k, k + 3]] == 0.0)


def test_quadrotor_draws_more_current_than_hexacopter(airframe):
    """The paper's mechanism: after reconfiguration the same flight needs more current."""
    runs = []
    for quadrotor in (False, True):
        sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=10.0), **gnc())
        if quadrotor:
            w = np.ones(airframe.n_rotors, dtype=bool)
            w[[1, 4]] = False
            sim.set_rotor_health(jammed=~w)
            sim.set_working_rotors(w)
        rec = sim.run(max_time_s=10.0)
        runs.append((rec.column("current_a")[-20:].mean(), rec.second("t_eod_s")[-1]))
    assert runs[1][0] > 1.1 * runs[0][0]
    assert runs[1][1] < runs[0][1]


def test_interpreted_and_compiled_paths_agree(airframe):
    plan = square_plan(side_m=20.0, z_m=10.0)
    recs = []
    for compiled in (True, False):
        sim = FlightSim(airframe, make_battery(), plan, compiled=compiled, **gnc())
        recs.append(sim.run(max_time_s=3.0))
    assert recs[0].log.shape == recs[1].log.shape
    np.testing.assert_allclose(recs[0].log, recs[1].log, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize(
    ("azimuths", "signs"),
    [
        ([45.0, 135.0, 225.0, 315.0], [1.0, -1.0, 1.0, -1.0]),  # quadrotor X
        ([22.5 + 45.0 * k for k in range(8)], [1.0, -1.0] * 4),  # octocopter
    ],
)
def test_other_rotor_counts_fly_from_the_params_file(tmp_path, azimuths, signs):
    """Nothing assumes six rotors: a quadrotor and an octocopter from their params files hover
    with thrust = weight and fly the square."""
    from uascma.hifi.vehicle.airframe import default_airframe_path, load_airframe

    text = default_airframe_path().read_text()
    text = text.replace("rotor_azimuth_deg = [30.0, 90.0, 150.0, 210.0, 270.0, 330.0]",
                        f"rotor_azimuth_deg = {azimuths}")
    text = text.replace("rotor_yaw_sign = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0]",
                        f"rotor_yaw_sign = {signs}")
    p = tmp_path / "frame.toml"
    p.write_text(text)
    af = load_airframe(p)
    assert af.n_rotors == len(azimuths)
    sim = FlightSim(af, make_battery(), hover_plan(duration_s=8.0), **gnc())
    sim.run(max_time_s=8.0)
    w = sim.rotor_speeds_rad_s
    assert af.kt * np.sum(w**2) == pytest.approx(af.weight_n, rel=0.01)
    rec = FlightSim(af, make_battery(), square_plan(), **gnc()).run()
    assert rec.exit_status.value == "completed", rec.reason
    assert rec.max_tracking_error_m < 1.0
    assert rec.log.shape[1] == 22 + af.n_rotors
