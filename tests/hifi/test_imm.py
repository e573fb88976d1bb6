"""The 7-mode IMM: its matrices, its three implementations, filterpy, and detection statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter

from uascma.hifi.diagnosis.faults import detection_trial, load_fault_config
from uascma.hifi.diagnosis.imm import (
    IMM,
    ImmParams,
    RotorFailureModel,
    SensorNoise,
    imm_step_per_mode,
    initial_state,
    measure,
    mode_transition_matrix,
    quat_to_euler,
)
from uascma.hifi.vehicle.airframe import load_airframe


@pytest.fixture(scope="module")
def model():
    return RotorFailureModel.from_airframe(load_airframe(), ImmParams().dt_s)


def test_mode_transition_matrix_is_pmpc_imm_normalised():
    pi = mode_transition_matrix(6)
    assert pi.shape == (7, 7)
    assert np.allclose(pi.sum(axis=1), 1.0) and np.all(pi >= 0)
    # PMPC_IMM's nominal row (0.88, 6 x 0.03) sums to 1.06 and is normalised
    assert pi[0, 0] == pytest.approx(0.88 / 1.06)
    assert pi[0, 1] == pytest.approx(0.03 / 1.06)
    assert pi[3, 3] == pytest.approx(0.97)
    assert pi[3, 5] == pytest.approx(0.005)
    assert pi[3, 0] == pytest.approx(0.005)


def test_model_matrices_predict_a_rotor_out_torque(model):
    # hover, level: losing rotor k removes its thrust and its torque, nothing else
    af = load_airframe()
    f, g, c = model.matrices(np.zeros(3), np.zeros(3))
    u = np.full(6, af.weight_n / 6)
    x = np.zeros(12)
    xn = f @ x + g @ u + c
    assert np.allclose(xn[3:6], 0.0, atol=1e-12)  # hover: no acceleration
    x1 = f @ x + g @ (model.mask[1] * u) + c
    dt = model.dt
    alpha = (af.allocation_matrix()[1:4, 0] * -u[0]) / af.inertia_kg_m2
    assert np.allclose(x1[9:12], dt * alpha)
    assert x1[5] == pytest.approx(-dt * u[0] / af.mass_kg)


def _random_sequence(model, n=40, seed=0, noise=None, failed_mode=3):
    """Measurements of the linear model itself: nominal, then 2 steps of mode ``failed_mode``
    (rotor 3 out by default); inputs near hover."""
    rng = np.random.default_rng(seed)
    af = load_airframe()
    noise = noise or SensorNoise()
    xs = np.zeros(19)
    xs[6] = 1.0
    xs[2] = 30.0
    x = initial_state(xs)
    f, g, c = model.matrices(np.zeros(3), np.zeros(3))
    out = []
    for k in range(n):
        u = np.full(6, af.weight_n / 6) + 0.002 * rng.standard_normal(6)
        mode = failed_mode if k >= n - 2 else 0  # open loop: few steps, small tilt
        x = f @ x + g @ (model.mask[mode] * u) + c
        z = x[[0, 1, 2, 6, 7, 8, 9, 10, 11]] + noise.sigmas() * rng.standard_normal(9)
        out.append((u, z))
    return xs, out


def test_compiled_cycle_and_per_mode_loop_agree(model):
    xs, seq = _random_sequence(model)
    a = IMM(model, x0=initial_state(xs))
    c = IMM(model, x0=initial_state(xs))
    for u, z in seq:
        a.step(u, z)
        imm_step_per_mode(c, u, z)
        assert np.allclose(a.mu, c.mu, atol=1e-9)
        assert np.allclose(a.x, c.x, atol=1e-8)
        assert np.allclose(a.p, c.p, atol=1e-10)
    assert a.map_mode == 3 and a.declared_mode == 3 and c.declared_mode == 3


def test_compiled_cycle_matches_the_oracle_with_spread_mode_probabilities(model):
    # mode probabilities spread over several modes (every mode its own mixed covariance), on
    # the nominal mode alone and on three modes (modes sharing the covariance update), through
    # the yaw wrap-around
    rng = np.random.default_rng(11)
    for _ in range(20):
        a = IMM(model)
        a.x[:] = rng.standard_normal(a.x.shape)
        a.x[:, 8] = rng.uniform(3.0, 3.14, a.x.shape[0]) * rng.choice([-1, 1], a.x.shape[0])
        q = rng.standard_normal(a.p.shape)
        a.p[:] = 0.05 * q @ np.swapaxes(q, 1, 2) + 0.01 * np.eye(12)
        a.mu[:] = rng.dirichlet(np.ones(a.mu.shape[0]))
        if _ % 4 == 1:  # nominal flight: failure modes at probability 0 share one update
            a.mu[:] = np.eye(a.mu.shape[0])[0]
        elif _ % 4 == 2:  # after a reconfiguration: some modes at 0, sharing their weights
            a.mu[[1, 3, 4, 6]] = 0.0
            a.mu /= a.mu.sum()
        c = IMM(model)
        c.x[:], c.p[:], c.mu[:] = a.x, a.p, a.mu
        u = np.full(6, 3.0) + rng.standard_normal(6)
        z = rng.standard_normal(9)
        z[5] = 3.1
        a.step(u, z, np.array([2.0, -1.0, 0.0]))
        imm_step_per_mode(c, u, z, np.array([2.0, -1.0, 0.0]))
        assert np.allclose(a.mu, c.mu, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.x, c.x, rtol=1e-9, atol=1e-9)
        assert np.allclose(a.p, c.p, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.log_likelihood, c.log_likelihood, rtol=1e-9)


def test_filterpy_imm_cross_check(model, monkeypatch):
    # wide sensor noise and a small fault so that no mode likelihood underflows: filterpy clamps
    # each likelihood to the smallest float, our filter works with log-likelihoods
    wide = SensorNoise(position_xy_m=5.0, position_z_m=5.0, attitude_rp_rad=2.0,
                       attitude_yaw_rad=2.0, gyro_rad_s=20.0)
    xs, seq = _random_sequence(model, seed=4, noise=wide, n=12)
    ours = IMM(model, ImmParams(noise=wide), x0=initial_state(xs))
    # freeze the linearisation point so both filters run the same LTI model
    f, g, c = model.matrices(np.zeros(3), np.zeros(3))
    ours.z_last = None
    h = np.zeros((9, 12))
    h[np.arange(9), [0, 1, 2, 6, 7, 8, 9, 10, 11]] = 1.0
    filters = []
    for j in range(model.n_modes):
        kf = KalmanFilter(dim_x=12, dim_z=9, dim_u=7)
        kf.x = initial_state(xs).reshape(12, 1).copy()
        kf.P = ours.p[j].copy()
        kf.F = f.copy()
        kf.B = np.hstack([g * model.mask[j][None, :], c[:, None]])
        kf.Q = ours.q.copy()
        kf.R = ours.r.copy()
        kf.H = h
        filters.append(kf)
    est = IMMEstimator(filters, ours.mu.copy(), ours.pi.copy())
    # our filter's equations with the same frozen matrices: the per-mode oracle with the model's
    # matrices patched (undone after the test: the model is shared by the module)
    monkeypatch.setattr(ours.model, "matrices", lambda e, v: (f, g, c))
    for u, z in seq:
        z = z.copy()
        z[5] = 0.0  # no yaw wrap-around in this comparison
        imm_step_per_mode(ours, u, z)
        est.predict(u=np.append(u, 1.0).reshape(7, 1))
        est.update(z.reshape(9, 1))
        # the same equations in another order: measured 7e-15 (mu), 3e-13 (x), 1e-12 (P)
        assert np.allclose(est.mu, ours.mu, rtol=0, atol=1e-9)
        for j, kf in enumerate(est.filters):
            assert np.allclose(kf.x[:, 0], ours.x[j], rtol=0, atol=1e-9)
            assert np.allclose(kf.P, ours.p[j], rtol=0, atol=1e-9)
    assert ours.mu[0] < 0.5  # the two rotor-3-out steps moved the probability off nominal


def test_measurement_noise_is_as_documented():
    rng = np.random.default_rng(0)
    noise = SensorNoise()
    x = np.zeros(19)
    x[6] = 1.0
    z = np.array([measure(x, noise, rng) for _ in range(4000)])
    assert np.allclose(z.std(axis=0), noise.sigmas(), rtol=0.06)
    q = np.array([math.cos(0.15), math.sin(0.15), 0.0, 0.0])  # roll 0.3 rad
    assert quat_to_euler(q) == pytest.approx([0.3, 0.0, 0.0])


def test_nominal_hover_keeps_nominal_mode(model):
    af = load_airframe()
    rng = np.random.default_rng(2)
    xs = np.zeros(19)
    xs[6] = 1.0
    imm = IMM(model, x0=initial_state(xs))
    for _ in range(200):
        imm.step(np.full(6, af.weight_n / 6), measure(xs, SensorNoise(), rng))
        assert imm.map_mode == 0
    assert imm.declared_mode == 0 and imm.mu[0] > 0.99


def _check_detection(n_fail: int, n_nominal: int, nominal_s: float):
    fc = load_fault_config()
    fails = [detection_trial(s, 1 + s % 6, fault_cfg=fc) for s in range(n_fail)]
    ok = [t.correct_within(1.0) for t in fails]
    assert sum(ok) >= math.ceil(0.99 * n_fail), [t for t in fails if not t.correct_within()]
    assert {t.jammed_rotor for t in fails} == set(range(1, 7))
    nominal = [detection_trial(1000 + s, None, fault_cfg=fc, duration_s=nominal_s)
               for s in range(n_nominal)]
    assert all(t.detected_rotor is None for t in nominal)
    assert all(t.exit_status == "running" for t in nominal)


def test_detection_small():
    """Default-suite version: 12 windy jams (2 per rotor), 3 nominal windy 30 s flights."""
    _check_detection(12, 3, 30.0)


@pytest.mark.slow
def test_detection_statistics_full():
    """Issue bar: >= 200 windy jams over every rotor identified within 1 s in >= 99 %; no false
    jam over >= 100 nominal windy flights (60 s each)."""
    _check_detection(210, 100, 60.0)
