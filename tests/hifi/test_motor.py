"""Bearing spall prognostics: Paris law against its closed form, RUL, motor margin, the jam."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hifi_helpers import gnc

from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.faults import default_fault_config
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.airframe import load_airframe
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.flight import FlightSim
from uascma.hifi.vehicle.motor import (
    BearingSpallModel,
    SpallFault,
    cycles_to_size,
    delta_k,
    growth_rate_m_per_cycle,
    integrate_spall_numerically,
    load_cycle_rate_hz,
    motor_margin,
    spall_after_cycles,
    stress_range_mpa,
)
from uascma.hifi.vehicle.trajectory import Trajectory

P = default_fault_config().bearing  # the packaged [bearing]


@pytest.mark.parametrize("m", [2.0, 2.5, 3.0, 4.0])
def test_numerical_integration_matches_closed_form_constant_load(m):
    p = dataclasses.replace(P, paris_m=m, paris_c=1e-12 * 80.0 ** (3.0 - m))
    a0 = p.initial_spall_m
    n_f = float(cycles_to_size(p, a0, p.threshold_spall_m, p.stress_ref_mpa))
    for frac in (0.25, 0.5, 0.9, 1.0):
        exact = float(spall_after_cycles(p, a0, frac * n_f, p.stress_ref_mpa))
        num = integrate_spall_numerically(p, a0, frac * n_f, p.stress_ref_mpa, n_steps=4000)
        assert num == pytest.approx(exact, rel=1e-3)
    assert float(spall_after_cycles(p, a0, n_f, p.stress_ref_mpa)) == pytest.approx(
        p.threshold_spall_m, rel=1e-9)


def test_constant_delta_k_is_linear_growth():
    dk = 60.0  # MPa sqrt(m)
    n = 5000.0
    exact = P.initial_spall_m + P.paris_c * dk**P.paris_m * n
    num = integrate_spall_numerically(P, P.initial_spall_m, n, delta_k_fn=lambda a: dk)
    assert num == pytest.approx(exact, rel=1e-3)


def test_paris_law_pieces():
    # Delta K = Y sigma sqrt(pi a); da/dN = C dK^m; Hertz: sigma ~ F^(1/3); BPFO = n/2 (1 - d/D)
    assert float(delta_k(P, 1e-3, 100.0)) == pytest.approx(100.0 * math.sqrt(math.pi * 1e-3))
    assert float(growth_rate_m_per_cycle(P, 1e-3, 100.0)) == pytest.approx(
        P.paris_c * (100.0 * math.sqrt(math.pi * 1e-3)) ** 3)
    assert float(stress_range_mpa(P, 8 * P.load_ref_n)) == pytest.approx(2 * P.stress_ref_mpa)
    assert float(load_cycle_rate_hz(P, 2 * math.pi)) == pytest.approx(3.5 * 0.75)


def test_cycles_and_size_are_inverse():
    n = cycles_to_size(P, 0.6e-3, 1.5e-3, 1200.0)
    assert float(spall_after_cycles(P, 0.6e-3, n, 1200.0)) == pytest.approx(1.5e-3, rel=1e-10)


def _hover():
    w = math.sqrt(P.load_ref_n / 2.98e-5)
    return w, P.load_ref_n


def test_case_study_timescale_detection_to_jam():
    # calibration: from detection to jam in ~18 s at hover load (paper: 161 s -> 179 s)
    w, f = _hover()
    t = BearingSpallModel(P).time_of_event(P.initial_spall_m, [w], [f])
    assert 15.0 < t < 21.0


def test_time_of_event_piecewise_matches_fine_stepping():
    model = BearingSpallModel(P)
    rng = np.random.default_rng(1)
    w0, f0 = _hover()
    scale = rng.uniform(0.8, 1.3, 40)
    speed, thrust = w0 * np.sqrt(scale), f0 * scale
    t_rul = model.time_of_event(P.initial_spall_m, speed, thrust)
    # independent: RK4 in N second by second, then bisect inside the crossing second
    a, t = P.initial_spall_m, 0.0
    for k in range(len(speed)):
        n = float(load_cycle_rate_hz(P, speed[k]))
        s = float(stress_range_mpa(P, thrust[k]))
        a1 = integrate_spall_numerically(P, a, n, s, n_steps=400)
        if a1 >= P.threshold_spall_m:
            lo, hi = 0.0, 1.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if integrate_spall_numerically(P, a, n * mid, s, n_steps=400) >= \
                        P.threshold_spall_m:
                    hi = mid
                else:
                    lo = mid
            t += 0.5 * (lo + hi)
            break
        a, t = a1, t + 1.0
    assert t_rul == pytest.approx(t, rel=1e-3)


def test_rul_shrinks_monotonically_as_the_spall_grows():
    model = BearingSpallModel(P)
    w, f = _hover()
    speed = np.full(300, w) * np.linspace(1.0, 1.1, 300)
    thrust = np.full(300, f) * np.linspace(1.0, 1.2, 300)
    sizes = np.linspace(P.initial_spall_m, P.threshold_spall_m, 60)
    ruls = [model.time_of_event(a, speed, thrust) for a in sizes]
    assert all(r1 > r2 for r1, r2 in itertools.pairwise(ruls))
    assert ruls[-1] == 0.0


def test_higher_load_shortens_rul():
    model = BearingSpallModel(P)
    w, f = _hover()
    quad = model.time_of_event(P.initial_spall_m, [w * math.sqrt(1.5)], [1.5 * f])
    hexa = model.time_of_event(P.initial_spall_m, [w], [f])
    assert quad < hexa


def test_prognosis_distribution_is_centred_on_the_deterministic_rul():
    model = BearingSpallModel(P)
    w, f = _hover()
    samples = model.predict_time_of_event(P.initial_spall_m, [w], [f], n_samples=2000,
                                          rng=np.random.default_rng(3))
    t = model.time_of_event(P.initial_spall_m, [w], [f])
    assert np.median(samples) == pytest.approx(t, rel=0.03)
    assert samples.std() > 0.05 * t


def test_progpy_shape_and_event_state():
    model = BearingSpallModel(P)
    assert model.states == ("spall_m",) and model.events == ("jam",)
    assert set(model.default_parameters) >= {"paris_c", "paris_m", "threshold_spall_m"}
    x = model.initialize()
    assert model.event_state(x)["jam"] == 1.0
    assert not model.threshold_met(x)["jam"]
    w, f = _hover()
    es = []
    while not model.threshold_met(x)["jam"]:
        x = model.next_state(x, (w, f), 0.5)
        es.append(model.event_state(x)["jam"])
    assert es[-1] == 0.0 and all(0.0 <= e <= 1.0 for e in es)
    assert all(e1 >= e2 for e1, e2 in itertools.pairwise(es))
    assert model.output(x)[1] == pytest.approx(0.25 * math.pi * x * x)


def test_motor_margin_definition():
    assert motor_margin(100.0, 1000.0) == pytest.approx(0.9)
    assert motor_margin(100.0, 50.0) == pytest.approx(-1.0)
    assert motor_margin(100.0, 0.0) == float("-inf")
    # paper: a healthy motor has t_RUL >= 10 t_FlightTime, so MM >= 0.9 for a 340 s delivery
    assert P.healthy_rul_s >= 10 * 340.0
    assert 0.9 <= motor_margin(340.0, P.healthy_rul_s) < 1.0


def test_spall_fault_onset_growth_jam():
    w, f = _hover()
    fault = SpallFault(rotor=2, onset_s=5.0, model=BearingSpallModel(P))
    t, dt = 0.0, 0.1
    assert fault.rul_s([w], [f]) == P.healthy_rul_s
    jam_at = None
    while t < 60.0:
        t = round(t + dt, 9)
        if fault.advance(t, dt, w, f):
            jam_at = t
            break
        if fault.active:
            assert fault.rul_s([w], [f]) > 0.0
    assert jam_at is not None and 5.0 + 15.0 < jam_at < 5.0 + 21.0
    assert fault.rul_s([w], [f]) == 0.0
    assert not fault.advance(t + dt, dt, w, f)  # the jam is reported once


def test_jammed_rotor_gives_no_thrust():
    cfg = load_config()
    af = load_airframe()
    samples = np.zeros((200, 10))
    samples[:, 2] = 20.0
    plan = Trajectory(samples=samples, dt_s=0.05, kind="delivery")
    sim = FlightSim(af, Battery(list(cfg.packs)), plan, **gnc(cfg))
    sim.x[2] = 20.0
    jam = np.zeros(af.n_rotors)
    jam[3] = 1.0
    sim.set_rotor_health(jammed=jam)
    sim.run(max_time_s=0.5)
    w = sim.rotor_speeds_rad_s
    assert w[3] == 0.0 and np.all(np.delete(w, 3) > 0.0)
    tau = np.zeros(3)
    total = K.rotor_wrench(w, np.ones(af.n_rotors), sim._vp, af.rotor_xy_m, af.rotor_yaw_sign, tau)
    others = af.kt * float((np.delete(w, 3) ** 2).sum())
    assert total == pytest.approx(others, rel=1e-12)


def test_healthy_rul_below_ten_flight_times_is_refused():
    import dataclasses

    from uascma.errors import ConfigError
    from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan, load_fault_config

    fc = load_fault_config()
    fc = dataclasses.replace(fc, bearing=dataclasses.replace(fc.bearing, healthy_rul_s=50.0))
    cfg = load_config()
    samples = np.zeros((200, 10))
    samples[:, 2] = 20.0
    sim = FlightSim(cfg.airframe, Battery(list(cfg.packs)),
                    Trajectory(samples=samples, dt_s=0.05), hooks=[FaultMonitor(fc, FaultPlan())],
                    **gnc(cfg))
    with pytest.raises(ConfigError, match="10 x the flight time") as e:
        sim.run(max_time_s=1.0)
    assert e.value.key == "bearing.healthy_rul_s"
