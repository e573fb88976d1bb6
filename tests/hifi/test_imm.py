"""The 7-mode IMM: its matrices, its one source (compiled and interpreted) against an independent
per-mode NumPy oracle and filterpy, and detection statistics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter

from uascma.hifi.diagnosis import imm_kernels as IK
from uascma.hifi.diagnosis.faults import default_fault_config, load_fault_config
from uascma.hifi.diagnosis.imm import (
    IMM,
    RotorFailureModel,
    SensorNoise,
    initial_state,
    measure,
    mode_transition_matrix,
    quat_to_euler,
)
from uascma.hifi.fault_flights import detection_trial
from uascma.hifi.vehicle.airframe import load_airframe

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

# ---- the oracle: the IMM cycle written independently of imm_kernels, one mode at a time ----

_YAW_STATE, _YAW_MEAS = 8, 5
MEAS = [0, 1, 2, 6, 7, 8, 9, 10, 11]


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def numpy_matrices(model, euler, v_air_m_s):
    """The model's F, G, c in NumPy (the equations of uascma.hifi.diagnosis.imm's docstring),
    written apart from imm_kernels.model_matrices_kernel."""
    dt = model.dt
    phi, theta, psi = euler
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # third column of R = Rz Ry Rx: body z axis in world
    b3 = np.array([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf])
    ct = ct if abs(ct) > 1e-3 else math.copysign(1e-3, ct)
    tm = np.array([[1.0, sf * st / ct, cf * st / ct],
                   [0.0, cf, -sf],
                   [0.0, sf / ct, cf / ct]])
    f = np.eye(12)
    f[0:3, 3:6] = dt * np.eye(3)
    f[6:9, 9:12] = dt * tm
    ang = model.inv_j[:, None] * model.alloc[1:4]  # (3, n): angular acceleration per N
    lin = np.outer(b3, model.alloc[0]) / model.mass_kg  # (3, n): acceleration per N
    g = np.zeros((12, model.n_rotors))
    g[0:3] = 0.5 * dt * dt * lin
    g[3:6] = dt * lin
    g[6:9] = 0.5 * dt * dt * (tm @ ang)
    g[9:12] = dt * ang
    # body-frame quadratic drag at the air-relative velocity, as a known acceleration
    # the rotation with the true cos(pitch): the guard above is the Euler-rate matrix's only
    # (the NumPy model of 47d94c1 used the guarded value here, a 1e-3 error within 0.06 deg of
    # +-90 deg pitch that the compiled kernel never had)
    c0 = math.cos(theta)
    r = np.array([[cp * c0, cp * st * sf - sp * cf, b3[0]],
                  [sp * c0, sp * st * sf + cp * cf, b3[1]],
                  [-st, c0 * sf, b3[2]]])
    vb = r.T @ v_air_m_s
    a = r @ (-model.drag * np.linalg.norm(vb) * vb) / model.mass_kg
    a[2] -= model.g
    c = np.zeros(12)
    c[0:3] = 0.5 * dt * dt * a
    c[3:6] = dt * a
    return f, g, c


def per_mode_step(imm, u_n, z, wind_mean_m_s=None, matrices=numpy_matrices):
    """Test oracle of :meth:`IMM.step`: a plain NumPy loop over the modes (Bar-Shalom, Li and
    Kirubarajan 2001, ch. 11.6), one Kalman filter at a time, then the MAP declaration rule."""
    mdl = imm.model
    m = mdl.n_modes
    mu, pi = imm.mu, imm.pi
    cbar = np.array([sum(pi[i, j] * mu[i] for i in range(m)) for j in range(m)])
    x0 = np.zeros_like(imm.x)
    p0 = np.zeros_like(imm.p)
    for j in range(m):
        for i in range(m):
            wij = pi[i, j] * mu[i] / max(cbar[j], 1e-300)
            x0[j] += wij * imm.x[i]
        for i in range(m):
            wij = pi[i, j] * mu[i] / max(cbar[j], 1e-300)
            d = imm.x[i] - x0[j]
            d[_YAW_STATE] = _wrap(d[_YAW_STATE])
            p0[j] += wij * (imm.p[i] + np.outer(d, d))
    est = sum(cbar[j] * x0[j] for j in range(m))
    wind = np.zeros(3) if wind_mean_m_s is None else wind_mean_m_s
    att = est[6:9] if imm.z_last is None else imm.z_last[3:6]
    f, g, c = matrices(mdl, att, est[3:6] - wind)
    h = np.zeros((9, 12))
    h[np.arange(9), MEAS] = 1.0
    ll = np.zeros(m)
    for j in range(m):
        xp = f @ x0[j] + g @ (mdl.mask[j] * u_n) + c
        pp = f @ p0[j] @ f.T + imm.q
        y = z - h @ xp
        y[_YAW_MEAS] = _wrap(y[_YAW_MEAS])
        s = h @ pp @ h.T + imm.r
        kg = pp @ h.T @ np.linalg.inv(s)
        imm.x[j] = xp + kg @ y
        imm.x[j, _YAW_STATE] = _wrap(imm.x[j, _YAW_STATE])
        ikh = np.eye(12) - kg @ h
        pn = ikh @ pp @ ikh.T + kg @ imm.r @ kg.T
        imm.p[j] = 0.5 * (pn + pn.T)
        ll[j] = -0.5 * (y @ np.linalg.solve(s, y) + np.linalg.slogdet(s)[1]
                        + 9 * math.log(2.0 * math.pi))
    imm.log_likelihood = ll
    lw = ll + np.log(np.maximum(cbar, 1e-300))
    lw -= lw.max()
    mu_new = np.exp(lw)
    imm.mu = mu_new / mu_new.sum()
    imm.dstate[IK.DS_N_STEPS] += 1
    imm.z_last = z.copy()
    # the declaration rule: the same failure mode MAP on confirm_steps consecutive steps
    d = imm.dstate
    k = imm.map_mode
    if k != 0 and k == d[IK.DS_MAP_LAST]:
        d[IK.DS_MAP_RUN] += 1
    else:
        d[IK.DS_MAP_RUN] = 1 if k != 0 else 0
    d[IK.DS_MAP_LAST] = k
    if d[IK.DS_DECLARED] == 0 and k != 0 and d[IK.DS_MAP_RUN] >= imm.params.confirm_steps:
        d[IK.DS_DECLARED] = k
    return k


PARAMS = default_fault_config().imm  # the packaged [imm]


@pytest.fixture(scope="module")
def model():
    return RotorFailureModel.from_airframe(load_airframe(), PARAMS.dt_s)


def test_mode_transition_matrix_is_pmpc_imm_normalised():
    pi = mode_transition_matrix(6, PARAMS)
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


def test_model_matrices_are_the_numpy_equations(model):
    # the kernel's F, G, c (the one build) against the NumPy oracle at tilted, yawed attitudes
    # and air speeds up to cruise, through the Euler-rate matrix's near-singular pitch guard
    rng = np.random.default_rng(3)
    for k in range(50):
        euler = rng.uniform(-0.6, 0.6, 3) * [1, 1, 5]
        if k == 0:
            euler[1] = math.pi / 2 - 1e-5
        v = rng.uniform(-12.0, 12.0, 3)
        for ours, oracle in zip(model.matrices(euler, v), numpy_matrices(model, euler, v),
                                strict=True):
            np.testing.assert_allclose(ours, oracle, rtol=1e-12, atol=1e-15)


def test_the_interpreted_cycle_is_the_compiled_one(model):
    # one source, two paths (kernel_paths.interpreted_twin): the same steps to rounding
    xs, seq = _random_sequence(model)
    a = IMM(model, PARAMS, x0=initial_state(xs))
    b = IMM(model, PARAMS, x0=initial_state(xs), compiled=False)
    for u, z in seq:
        assert a.step(u, z) == b.step(u, z)
        np.testing.assert_allclose(a.mu, b.mu, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a.p, b.p, rtol=1e-10, atol=1e-15)
    assert a.declared_mode == b.declared_mode == 3


def _random_sequence(model, n=40, seed=0, noise=None, failed_mode=3):
    """Measurements of the linear model itself: nominal, then 2 steps of mode ``failed_mode``
    (rotor 3 out by default); inputs near hover."""
    rng = np.random.default_rng(seed)
    af = load_airframe()
    noise = noise or PARAMS.noise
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
    a = IMM(model, PARAMS, x0=initial_state(xs))
    c = IMM(model, PARAMS, x0=initial_state(xs))
    for u, z in seq:
        a.step(u, z)
        per_mode_step(c, u, z)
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
        a = IMM(model, PARAMS)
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
        c = IMM(model, PARAMS)
        c.x[:], c.p[:], c.mu[:] = a.x, a.p, a.mu
        u = np.full(6, 3.0) + rng.standard_normal(6)
        z = rng.standard_normal(9)
        z[5] = 3.1
        a.step(u, z, np.array([2.0, -1.0, 0.0]))
        per_mode_step(c, u, z, np.array([2.0, -1.0, 0.0]))
        assert np.allclose(a.mu, c.mu, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.x, c.x, rtol=1e-9, atol=1e-9)
        assert np.allclose(a.p, c.p, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.log_likelihood, c.log_likelihood, rtol=1e-9)


def test_filterpy_imm_cross_check(model):
    # wide sensor noise and a small fault so that no mode likelihood underflows: filterpy clamps
    # each likelihood to the smallest float, our filter works with log-likelihoods
    wide = SensorNoise(position_xy_m=5.0, position_z_m=5.0, attitude_rp_rad=2.0,
                       attitude_yaw_rad=2.0, gyro_rad_s=20.0)
    xs, seq = _random_sequence(model, seed=4, noise=wide, n=12)
    params = dataclasses.replace(PARAMS, noise=wide)
    ours = IMM(model, params, x0=initial_state(xs))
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
    for u, z in seq:
        z = z.copy()
        z[5] = 0.0  # no yaw wrap-around in this comparison
        # our filter's equations with the same frozen matrices: the per-mode oracle
        per_mode_step(ours, u, z, matrices=lambda mdl, e, v, _f=f, _g=g, _c=c: (_f, _g, _c))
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
    noise = PARAMS.noise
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
    imm = IMM(model, PARAMS, x0=initial_state(xs))
    for _ in range(200):
        imm.step(np.full(6, af.weight_n / 6), measure(xs, PARAMS.noise, rng))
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
