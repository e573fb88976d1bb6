"""The IMM's kernels: the one source of the filter cycle and of the model matrices.

:func:`imm_cycle` is the whole cycle of :meth:`uascma.hifi.diagnosis.imm.IMM.step` - the combined
estimate, the model linearised about the measured attitude (:func:`model_matrices_kernel`, also
what :meth:`~uascma.hifi.diagnosis.imm.RotorFailureModel.matrices` returns), the interaction /
prediction / update of every mode (:func:`imm_step_kernel`) and the MAP declaration rule - over
flat arrays, so that both the Python-level filter object and the compiled flight loop
(:mod:`uascma.hifi.diagnosis.loop`) run the same code. Like the flight kernels, this file runs
compiled by numba or, loaded by :func:`uascma.hifi.vehicle.kernel_paths.interpreted_twin`, as plain
Python (``_USE_NUMBA``). The tests check it against an independent per-mode NumPy loop
(``tests/hifi/test_imm.py``). Equations and array layouts: :mod:`uascma.hifi.diagnosis.imm`.
"""

from __future__ import annotations

import math

import numpy as np

_USE_NUMBA = globals().get("_USE_NUMBA", True)

if _USE_NUMBA:
    from uascma.hifi.compiled_flight import jit as _njit
else:  # executed as plain Python (uascma.hifi.vehicle.kernel_paths.interpreted_twin)

    def _njit(*a, **k):
        return lambda f: f

#: indices of the filter's integer state (``IMM.dstate``)
DS_MAP_RUN = 0  # consecutive steps the MAP mode has been the same failure mode
DS_MAP_LAST = 1  # MAP mode of the last step
DS_DECLARED = 2  # 0: none; k: rotor k out (latched)
DS_N_STEPS = 3  # filter steps so far
DS_HAS_ZLAST = 4  # 1 once a measurement has been taken (z_last is valid)
DS_LEN = 5


@_njit(cache=True, nogil=True)
def _wrap1(a: float) -> float:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@_njit(cache=True, nogil=True, boundscheck=False)
def imm_step_kernel(filt, model, u, z):
    """Interaction, per-mode prediction and update, and the new mode probabilities: updates
    ``x`` (M, 12), ``p`` (M, 12, 12), ``mu`` (M,) of ``filt`` (a
    :class:`uascma.hifi.records.ImmFilter`) in place and writes its log-likelihoods ``ll``
    (M,), with the model matrices ``f``, ``g``, ``c`` and the noise of ``model`` (a
    :class:`uascma.hifi.records.ImmModel`).

    Every sum runs in a fixed order; the loops are nested so that the innermost one runs over
    independent entries (the CPU overlaps them), and the symmetric mixed covariance is formed
    on its upper triangle and mirrored (each entry the same sum as the full product).
    """
    x, p, mu, pi, mask, ll_out = filt.x, filt.p, filt.mu, filt.pi, filt.mask, filt.ll
    f, g, c, r_diag, q_diag, meas_index = (model.f, model.g, model.c, model.r_diag,
                                           model.q_diag, model.meas_index)
    m = x.shape[0]
    ns = x.shape[1]
    nz = z.shape[0]
    nr = u.shape[0]
    cbar = np.zeros(m)
    for j in range(m):
        for i in range(m):
            cbar[j] += pi[i, j] * mu[i]
    # mixing weights w[i, j] = P(mode i before | mode j now); modes with the same column of
    # weights (bit for bit) have the same mixed mean and covariance: mix once, share
    w = np.zeros((m, m))
    for j in range(m):
        cj = max(cbar[j], 1e-300)
        for i in range(m):
            w[i, j] = pi[i, j] * mu[i] / cj
    wrep = np.zeros(m, dtype=np.int64)
    for j in range(m):
        wrep[j] = j
        for jj in range(j):
            if wrep[jj] != jj:
                continue
            same = True
            for i in range(m):
                if w[i, j] != w[i, jj]:
                    same = False
                    break
            if same:
                wrep[j] = jj
                break
    x0 = np.zeros((m, ns))
    p0 = np.zeros((m, ns, ns))
    d = np.zeros(ns)
    for j in range(m):
        if wrep[j] != j:
            jj = wrep[j]
            for a in range(ns):
                x0[j, a] = x0[jj, a]
            continue
        for i in range(m):
            wij = w[i, j]
            for a in range(ns):
                x0[j, a] += wij * x[i, a]
        for i in range(m):
            wij = w[i, j]
            if wij < 1e-15:
                continue  # a mode this improbable changes P0 by < 1e-15 of its spread
            for a in range(ns):
                d[a] = x[i, a] - x0[j, a]
            d[8] = _wrap1(d[8])
            for a in range(ns):
                da = d[a]
                for b in range(a, ns):
                    p0[j, a, b] += wij * (p[i, a, b] + da * d[b])
        for a in range(ns):
            for b in range(a + 1, ns):
                p0[j, b, a] = p0[j, a, b]
    hu = np.zeros((m, ns))
    for j in range(m):
        for a in range(ns):
            acc = c[a]
            for k in range(nr):
                acc += g[a, k] * mask[j, k] * u[k]
            hu[j, a] = acc
    lw = np.zeros(m)
    xp = np.zeros(ns)
    pp = np.zeros((ns, ns))
    tmp = np.zeros((ns, ns))
    s = np.zeros((nz, nz))
    y = np.zeros(nz)
    kgt = np.zeros((nz, ns))
    ph = np.zeros((ns, nz))
    ppi = np.zeros((nz, ns))
    coef = np.zeros(nz)
    lch = np.zeros((nz, nz))
    linv = np.zeros((nz, nz))
    f_nnz = np.zeros(ns, dtype=np.int64)
    f_col = np.zeros((ns, ns), dtype=np.int64)
    for a in range(ns):
        for b in range(ns):
            if f[a, b] != 0.0:
                f_col[a, f_nnz[a]] = b
                f_nnz[a] += 1
    # per mode: the covariance part of the update (it depends on the mode through P0 only)
    kg_m = np.zeros((m, ns, nz))
    s_inv_m = np.zeros((m, nz, nz))
    logdet_m = np.zeros(m)
    rep = np.zeros(m, dtype=np.int64)
    for j in range(m):
        # a mode whose mixed covariance is the same (bit for bit) as an earlier mode's has the
        # same predicted covariance, S, gain and updated covariance: reuse them. In nominal
        # flight the failure modes' probabilities underflow to 0 and all seven P0 are equal
        rj = j
        for jj in range(j):
            if wrep[j] != j:
                rj = rep[wrep[j]]  # the same mixing weights: the same P0 (not formed for j)
                break
            if rep[jj] != jj:
                continue
            same = True
            for a in range(ns):
                for b in range(ns):
                    if p0[j, a, b] != p0[jj, a, b]:
                        same = False
                        break
                if not same:
                    break
            if same:
                rj = jj
                break
        rep[j] = rj
        if rj == j:
            # pp = f p0 f^T + q
            # F is the identity plus a few kinematic entries: skip its zeros
            for a in range(ns):
                for b in range(ns):
                    tmp[a, b] = 0.0
                for k in range(ns):
                    fak = f[a, k]
                    if fak != 0.0:
                        for b in range(ns):
                            tmp[a, b] += fak * p0[j, k, b]
            for a in range(ns):
                for b in range(ns):
                    pp[a, b] = 0.0
            for b in range(ns):
                for k in range(ns):
                    fbk = f[b, k]
                    if fbk != 0.0:
                        for a in range(ns):
                            pp[a, b] += tmp[a, k] * fbk
            for a in range(ns):
                pp[a, a] += q_diag[a]
            for a in range(nz):
                for b in range(nz):
                    s[a, b] = pp[meas_index[a], meas_index[b]]
                s[a, a] += r_diag[a]
            # Cholesky S = L L^T by hand (no allocation, no LAPACK call per mode), then S^-1
            for a in range(nz):
                for b in range(a + 1):
                    acc = s[a, b]
                    for k in range(b):
                        acc -= lch[a, k] * lch[b, k]
                    if a == b:
                        lch[a, a] = np.sqrt(max(acc, 1e-300))
                    else:
                        lch[a, b] = acc / lch[b, b]
            # L^-1 (lower triangular), then S^-1 = L^-T L^-1
            for b in range(nz):
                for a in range(nz):
                    if a < b:
                        linv[a, b] = 0.0
                        continue
                    acc = 1.0 if a == b else 0.0
                    for k in range(b, a):
                        acc -= lch[a, k] * linv[k, b]
                    linv[a, b] = acc / lch[a, a]
            s_inv = s_inv_m[j]
            for a in range(nz):
                for b in range(a, nz):
                    acc = 0.0
                    for k in range(b, nz):
                        acc += linv[k, a] * linv[k, b]
                    s_inv[a, b] = acc
                    s_inv[b, a] = acc
            logdet = 0.0
            for a in range(nz):
                logdet += 2.0 * np.log(lch[a, a])
            logdet_m[j] = logdet
            # K = P H^T S^-1, each entry summed over k in order
            kg = kg_m[j]
            for a in range(ns):
                for k in range(nz):
                    ph[a, k] = pp[a, meas_index[k]]
                for b in range(nz):
                    kg[a, b] = 0.0
                for k in range(nz):
                    pak = ph[a, k]
                    for b in range(nz):
                        kg[a, b] += pak * s_inv[k, b]
            # Joseph form (I - K H) P (I - K H)^T + K R K^T with H a selection:
            # A = P - K P[idx, :], then A - A[:, idx] K^T
            for k in range(nz):
                for b in range(ns):
                    ppi[k, b] = pp[meas_index[k], b]
            for a in range(ns):
                for b in range(ns):
                    tmp[a, b] = pp[a, b]
                for k in range(nz):
                    kak = kg[a, k]
                    for b in range(ns):
                        tmp[a, b] -= kak * ppi[k, b]
            for a in range(ns):
                for k in range(nz):
                    kgt[k, a] = kg[a, k]
            for a in range(ns):
                for k in range(nz):
                    coef[k] = kg[a, k] * r_diag[k] - tmp[a, meas_index[k]]
                for b in range(a, ns):
                    p[j, a, b] = tmp[a, b]
                for k in range(nz):
                    ck = coef[k]
                    for b in range(a, ns):
                        p[j, a, b] += ck * kgt[k, b]
                for b in range(a, ns):
                    p[j, b, a] = p[j, a, b]
        else:
            for a in range(ns):
                for b in range(ns):
                    p[j, a, b] = p[rj, a, b]
        s_inv = s_inv_m[rj]
        kg = kg_m[rj]
        # the mode's own state: prediction (F's zeros skipped: adding 0 x changes no sum),
        # innovation, likelihood, update
        for a in range(ns):
            acc = hu[j, a]
            for q in range(f_nnz[a]):
                b = f_col[a, q]
                acc += f[a, b] * x0[j, b]
            xp[a] = acc
        for a in range(nz):
            y[a] = z[a] - xp[meas_index[a]]
        y[5] = _wrap1(y[5])
        maha = 0.0
        for a in range(nz):
            for b in range(nz):
                maha += y[a] * s_inv[a, b] * y[b]
        ll_out[j] = -0.5 * (maha + logdet_m[rj] + nz * np.log(2.0 * np.pi))
        for a in range(ns):
            acc = xp[a]
            for b in range(nz):
                acc += kg[a, b] * y[b]
            x[j, a] = acc
        x[j, 8] = _wrap1(x[j, 8])
        lw[j] = ll_out[j] + np.log(max(cbar[j], 1e-300))
    mx = lw.max()
    tot = 0.0
    for j in range(m):
        mu[j] = np.exp(lw[j] - mx)
        tot += mu[j]
    for j in range(m):
        mu[j] /= tot


@_njit(cache=True, nogil=True)
def model_matrices_kernel(euler, v_air, mass, inv_j, alloc, drag, grav, dt, f, g, c):
    """The model matrices of :meth:`RotorFailureModel.matrices`: fills ``f`` (12, 12), ``g``
    (12, n), ``c`` (12) for the attitude ``euler`` and the air-relative velocity ``v_air``."""
    phi, theta, psi = euler[0], euler[1], euler[2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct0, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    r = np.empty((3, 3))
    r[0, 0] = cp * ct0
    r[0, 1] = cp * st * sf - sp * cf
    r[0, 2] = cp * st * cf + sp * sf
    r[1, 0] = sp * ct0
    r[1, 1] = sp * st * sf + cp * cf
    r[1, 2] = sp * st * cf - cp * sf
    r[2, 0] = -st
    r[2, 1] = ct0 * sf
    r[2, 2] = ct0 * cf
    ct = ct0
    if abs(ct) < 1e-3:
        ct = 1e-3 if ct >= 0 else -1e-3
    tm = np.empty((3, 3))
    tm[0, 0] = 1.0
    tm[0, 1] = sf * st / ct
    tm[0, 2] = cf * st / ct
    tm[1, 0] = 0.0
    tm[1, 1] = cf
    tm[1, 2] = -sf
    tm[2, 0] = 0.0
    tm[2, 1] = sf / ct
    tm[2, 2] = cf / ct
    n = alloc.shape[1]
    for a in range(12):
        for b in range(12):
            f[a, b] = 1.0 if a == b else 0.0
    for a in range(3):
        f[a, 3 + a] = dt
        for b in range(3):
            f[6 + a, 9 + b] = dt * tm[a, b]
    for k in range(n):
        for a in range(3):
            lin = r[a, 2] * alloc[0, k] / mass
            g[a, k] = 0.5 * dt * dt * lin
            g[3 + a, k] = dt * lin
            g[9 + a, k] = dt * inv_j[a] * alloc[1 + a, k]
        for a in range(3):
            acc = 0.0
            for b in range(3):
                acc += tm[a, b] * inv_j[b] * alloc[1 + b, k]
            g[6 + a, k] = 0.5 * dt * dt * acc
    vb = np.empty(3)
    for a in range(3):
        vb[a] = r[0, a] * v_air[0] + r[1, a] * v_air[1] + r[2, a] * v_air[2]
    sp_ = np.sqrt(vb[0] * vb[0] + vb[1] * vb[1] + vb[2] * vb[2])
    for a in range(12):
        c[a] = 0.0
    for a in range(3):
        acc = 0.0
        for b in range(3):
            acc += r[a, b] * (-drag[b] * sp_ * vb[b])
        acc /= mass
        if a == 2:
            acc -= grav
        c[a] = 0.5 * dt * dt * acc
        c[3 + a] = dt * acc


@_njit(cache=True, nogil=True)
def quat_to_euler_kernel(q0: float, q1: float, q2: float, q3: float, out: np.ndarray) -> None:
    """ZYX Euler angles (roll, pitch, yaw) rad of the unit quaternion (w, x, y, z) into ``out``
    (the same operations as :func:`uascma.hifi.diagnosis.imm.quat_to_euler`)."""
    out[0] = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    out[1] = math.asin(max(-1.0, min(1.0, 2.0 * (q0 * q2 - q3 * q1))))
    out[2] = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))


@_njit(cache=True, nogil=True)
def imm_cycle(filt, model, u, z) -> int:
    """One IMM cycle (:meth:`uascma.hifi.diagnosis.imm.IMM.step`) on flat arrays, in place.

    ``filt`` (a :class:`uascma.hifi.records.ImmFilter`): ``x`` (M, 12), ``p`` (M, 12, 12),
    ``mu`` (M,) the filter state; ``z_last`` (9) the previous measurement (valid when
    ``dstate[DS_HAS_ZLAST]``), overwritten with ``z``; ``dstate`` (DS_LEN, int64) the
    declaration rule's counters. ``model`` (a :class:`uascma.hifi.records.ImmModel`): ``wind``
    (3) the forecast wind the drag is evaluated against; ``f``, ``g``, ``c`` scratch for the
    model matrices. ``u`` (n, N) the rotor thrusts over the step just ended, ``z`` (9) the
    measurement at its end. Returns the MAP mode (0 nominal, k rotor k out).
    """
    x, mu, z_last, dstate, confirm_steps = (filt.x, filt.mu, filt.z_last, filt.dstate,
                                            filt.confirm_steps)
    wind, mass, inv_j, alloc, drag, grav, dt, f, g, c = (
        model.wind, model.mass, model.inv_j, model.alloc, model.drag, model.grav, model.dt,
        model.f, model.g, model.c)
    m = x.shape[0]
    ns = x.shape[1]
    # the combined estimate (= sum_j cbar_j x0_j, the rows of pi summing to 1): the
    # linearisation point on the first step, and the velocity the drag is evaluated at
    est = np.zeros(ns)
    for j in range(m):
        for a in range(ns):
            est[a] += mu[j] * x[j, a]
    att = np.empty(3)
    v_air = np.empty(3)
    for a in range(3):
        att[a] = z_last[3 + a] if dstate[DS_HAS_ZLAST] else est[6 + a]
        v_air[a] = est[3 + a] - wind[a]
    model_matrices_kernel(att, v_air, mass, inv_j, alloc, drag, grav, dt, f, g, c)
    imm_step_kernel(filt, model, u, z)
    for a in range(z.shape[0]):
        z_last[a] = z[a]
    dstate[DS_HAS_ZLAST] = 1
    dstate[DS_N_STEPS] += 1
    # declaration: the MAP mode the same failure mode on confirm_steps consecutive steps
    k = 0
    for j in range(1, m):
        if mu[j] > mu[k]:
            k = j
    if k != 0 and k == dstate[DS_MAP_LAST]:
        dstate[DS_MAP_RUN] += 1
    else:
        dstate[DS_MAP_RUN] = 1 if k != 0 else 0
    dstate[DS_MAP_LAST] = k
    if dstate[DS_DECLARED] == 0 and k != 0 and dstate[DS_MAP_RUN] >= confirm_steps:
        dstate[DS_DECLARED] = k
    return k
