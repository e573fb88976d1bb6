"""Hot-loop kernels of the high-fidelity simulator: rigid body, motors, GNC, allocation, battery.

Everything here is scalar NumPy code over flat float arrays (no dicts, no objects), so that the
same source runs either compiled by numba or as plain Python.
:mod:`uascma.hifi.vehicle.kernel_paths` loads
this file twice: once compiled (the fast path used by flights) and once as plain Python (the
reference path used by tests and by the benchmark's ratio). Which one a module object is depends
on the global ``_USE_NUMBA`` that the loader sets before executing this file.

Frames and units: world frame ENU (x east, y north, z up, m); body frame FLU (x forward, y left,
z up); quaternions scalar-first ``(w, x, y, z)`` rotating body to world; SI units throughout.

Array layouts (index constants below are compile-time globals):

- vehicle state ``x`` (float64[13 + n]): position (3, m), velocity (3, m/s), quaternion (4),
  body rates (3, rad/s), rotor speeds (n, rad/s).
- vehicle parameters ``vp`` (float64[VP_LEN]), rotor geometry ``rotor_xy`` (float64[n, 2], m),
  ``rotor_yaw`` (float64[n], reaction-torque sign on the body about +z_b).
- control gains ``cg`` (float64[CG_LEN]); controller state ``integ`` (float64[3 + n]): position
  error integral (3, m s) and the modelled rotor speeds (n, rad/s) of the rotor-speed feedback;
  mixer ``mixer`` (float64[n, 4]) maps the wrench
  ``(thrust N, tau_x, tau_y, tau_z N m)`` to rotor thrusts (N); zero rows for rotors switched off.
- battery: per pack parameters ``bp`` (float64[n_packs, BP_LEN]) and state ``bs``
  (float64[n_packs, 3]: charge drawn (C), then the RC-pair voltages per cell (V): the Thevenin
  model uses one, the BatteryCircuit model two, Vcs and Vcp).
"""

from __future__ import annotations

import math

import numpy as np

from uascma.hifi.records import Work

_USE_NUMBA = globals().get("_USE_NUMBA", True)

if _USE_NUMBA:
    from uascma.hifi.compiled_flight import jit  # numba (cached on disk), or the built entries
else:

    def jit(f):
        """``f`` as it is: this copy of the file runs as plain Python."""
        return f

# ---- vehicle parameter indices (vp) ----
VP_MASS = 0  # kg
VP_JX = 1  # kg m^2
VP_JY = 2
VP_JZ = 3
VP_KT = 4  # N/(rad/s)^2
VP_KQ = 5  # N m/(rad/s)^2
VP_TAU_M = 6  # s, motor time constant
VP_WMIN = 7  # rad/s
VP_WMAX = 8  # rad/s
VP_CDX = 9  # kg/m, quadratic drag 0.5 rho Cd A along body x
VP_CDY = 10
VP_CDZ = 11
VP_G = 12  # m/s^2
VP_KP = 13  # W/(rad/s)^3, shaft power coefficient: P = kp w^3
VP_ETA = 14  # -, motor + ESC efficiency
VP_PAVI = 15  # W, avionics and payload power
VP_LEN = 16

# ---- control gain indices (cg) ----
CG_KPXY = 0  # 1/s^2
CG_KPZ = 1
CG_KDXY = 2  # 1/s
CG_KDZ = 3
CG_KIXY = 4  # 1/s^3
CG_KIZ = 5
CG_IMAX = 6  # m s, integral clamp
CG_AMAX_XY = 7  # m/s^2, horizontal acceleration command limit
CG_AMAX_Z = 8  # m/s^2, vertical acceleration command limit (both signs)
CG_TILT_MAX = 9  # rad
CG_KRXY = 10  # 1/s^2, attitude gain (angular acceleration per rad)
CG_KRZ = 11
CG_KWXY = 12  # 1/s, rate gain
CG_KWZ = 13
CG_YAW_FREE = 14  # 1.0: yaw is not controllable (rank-3 allocation), hold current heading
CG_RFB = 15  # 1.0: rotor-speed feedback compensates the wrench a rotor fails to deliver
CG_LEN = 16

# ---- battery pack parameter indices (bp), per pack ----
BP_NS = 0  # cells in series
BP_Q = 1  # C, cell capacity (after capacity fade)
BP_SOC0 = 2  # -, initial state of charge
BP_R0A = 3  # ohm, R0(s) = r0a exp(-r0b s) + r0c (per cell, after power fade)
BP_R0B = 4
BP_R0C = 5
BP_R1 = 6  # ohm, RC-pair resistance per cell
BP_C1 = 7  # F, RC-pair capacitance per cell
BP_OA = 8  # OCV(s) = -oa exp(-ob s) + oc + od s - oe s^2 + of s^3 (V per cell)
BP_OB = 9
BP_OC = 10
BP_OD = 11
BP_OE = 12
BP_OF = 13
BP_VCUT = 14  # V per cell, cut-off (end-of-discharge) voltage
BP_MODEL = 15  # cell model: 0 Thevenin LiPo (above), 1 ProgPy BatteryCircuit equations (below)
# BatteryCircuit (Daigle and Sankararaman 2013; the equations of NASA ProgPy's BatteryCircuit),
# per cell: Vb = qb / Cb(SOC), Cb = Cbp0 SOC^3 + Cbp1 SOC^2 + Cbp2 SOC + Cbp3; two RC pairs
# (Rs, Cs) and (Rcp(SOC) = Rcp0 + Rcp1 exp(Rcp2 (1 - SOC)), Ccp); parasitic Rp;
# v = Vb - Vcp - Vcs; SOC = (CMax - qMax + qb) / CMax. BP_Q holds CMax for this model.
BP_QMAX = 16  # C
BP_CBP0 = 17  # F
BP_CBP1 = 18
BP_CBP2 = 19
BP_CBP3 = 20
BP_RS = 21  # ohm
BP_CS = 22  # F
BP_RCP0 = 23  # ohm
BP_RCP1 = 24  # ohm
BP_RCP2 = 25  # -
BP_CCP = 26  # F
BP_RP = 27  # ohm
BP_LEN = 28
BS_LEN = 3  # battery state per pack: charge drawn (C), then two RC voltages per cell (V)

# ---- battery output indices (bo) ----
BO_V = 0  # V, terminal voltage
BO_I = 1  # A, total current
BO_SOC = 2  # -, mean state of charge
BO_ETERM = 3  # J, integral of V I dt
BO_ELOSS = 4  # J, integral of resistive losses
BO_OK = 5  # 1.0 if the power could be delivered and the filtered V > cut-off
BO_VF = 6  # V, terminal voltage low-pass filtered with CUTOFF_FILTER_S (what the cut-off acts on)
BO_COLLAPSE = 7  # 1.0 if the power demanded exceeds what the packs can deliver (voltage collapse)
BO_LEN = 8

# Time constant (s) of the low-pass filter on the terminal voltage that the cut-off check uses:
# like the low-voltage cut-off of an ESC or BMS, it ignores sub-second sags from control
# transients and acts on the sustained voltage.
CUTOFF_FILTER_S = 1.0

# ---- per-step log columns ----
LG_T = 0
LG_P = 1  # 3 columns
LG_V = 4  # 3
LG_Q = 7  # 4
LG_PREF = 11  # 3
LG_ERR = 14
LG_VOLT = 15
LG_CURR = 16
LG_SOC = 17
LG_POWER = 18
LG_WIND = 19  # 3
LG_W = 22  # n rotor speeds follow

# ---- exit codes of run_chunk ----
ST_RUNNING = 0
ST_COMPLETED = 1
ST_UNSTABLE = 2
ST_BATTERY = 3
ST_COLLISION = 4
ST_NAN = 5


@jit
def quat_to_rot(q: np.ndarray, r: np.ndarray) -> None:
    """Fill the 3x3 rotation matrix ``r`` (body to world) from unit quaternion ``q`` (w,x,y,z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@jit
def rigid_body_deriv(
    s: np.ndarray,
    f_body_z: float,
    tau: np.ndarray,
    wind: np.ndarray,
    vp: np.ndarray,
    r: np.ndarray,
    ds: np.ndarray,
) -> None:
    """Time derivative ``ds`` (13) of the rigid-body state ``s`` (13: p, v, q, omega).

    Newton-Euler equations: m dv/dt = R [0, 0, T] + F_drag - m g e_z, with quadratic body drag
    F_drag = -R (c * |v_b| v_b), v_b = R^T (v - wind); dq/dt = q (x) (0, omega) / 2;
    J domega/dt = tau - omega x J omega (J diagonal).
    """
    quat_to_rot(s[6:10], r)
    m = vp[VP_MASS]
    vrx = s[3] - wind[0]
    vry = s[4] - wind[1]
    vrz = s[5] - wind[2]
    vbx = r[0, 0] * vrx + r[1, 0] * vry + r[2, 0] * vrz
    vby = r[0, 1] * vrx + r[1, 1] * vry + r[2, 1] * vrz
    vbz = r[0, 2] * vrx + r[1, 2] * vry + r[2, 2] * vrz
    sp = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)
    fbx = -vp[VP_CDX] * sp * vbx
    fby = -vp[VP_CDY] * sp * vby
    fbz = -vp[VP_CDZ] * sp * vbz + f_body_z
    ds[0] = s[3]
    ds[1] = s[4]
    ds[2] = s[5]
    ds[3] = (r[0, 0] * fbx + r[0, 1] * fby + r[0, 2] * fbz) / m
    ds[4] = (r[1, 0] * fbx + r[1, 1] * fby + r[1, 2] * fbz) / m
    ds[5] = (r[2, 0] * fbx + r[2, 1] * fby + r[2, 2] * fbz) / m - vp[VP_G]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    ds[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    ds[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    ds[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    ds[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = vp[VP_JX], vp[VP_JY], vp[VP_JZ]
    ds[10] = (tau[0] - (wy * jz * wz - wz * jy * wy)) / jx
    ds[11] = (tau[1] - (wz * jx * wx - wx * jz * wz)) / jy
    ds[12] = (tau[2] - (wx * jy * wy - wy * jx * wx)) / jz


@jit
def rotor_wrench(
    w: np.ndarray,
    thrust_scale: np.ndarray,
    vp: np.ndarray,
    rotor_xy: np.ndarray,
    rotor_yaw: np.ndarray,
    tau: np.ndarray,
) -> float:
    """Total thrust (N, along +z_b) and body torque ``tau`` (3, N m) from rotor speeds ``w``.

    Each rotor gives f_i = s_i k_T w_i^2 (s_i the health thrust scale) at (x_i, y_i):
    tau = sum (y_i f_i, -x_i f_i, yaw_i (k_Q / k_T) f_i).
    """
    kt = vp[VP_KT]
    kq = vp[VP_KQ]
    ft = 0.0
    tau[0] = 0.0
    tau[1] = 0.0
    tau[2] = 0.0
    for i in range(w.shape[0]):
        fi = thrust_scale[i] * kt * w[i] * w[i]
        ft += fi
        tau[0] += rotor_xy[i, 1] * fi
        tau[1] -= rotor_xy[i, 0] * fi
        tau[2] += rotor_yaw[i] * thrust_scale[i] * kq * w[i] * w[i]
    return ft


@jit
def allocate(
    wrench: np.ndarray,
    mixer: np.ndarray,
    working: np.ndarray,
    fmin: float,
    fmax: float,
    f_out: np.ndarray,
) -> None:
    """Rotor thrusts ``f_out`` (n, N) for a desired wrench with prioritised saturation.

    Priority: collective thrust first (scaled down if no rotor set can give it), then roll/pitch
    torque (scaled by the largest factor in [0, 1] that keeps every working rotor in
    [fmin, fmax]), then yaw torque likewise; a final clip guards round-off. Rotors with
    ``working[i] == 0`` get zero.
    """
    n = mixer.shape[0]
    # 1. collective thrust alone must fit
    ts = 1.0
    for i in range(n):
        if working[i] > 0.5:
            ft = mixer[i, 0] * wrench[0]
            if ft > fmax and ft > 0.0:
                ts = min(ts, fmax / ft)
    # 2. largest roll/pitch and then yaw scale that fit
    s_rp = 1.0
    for i in range(n):
        if working[i] > 0.5:
            base = mixer[i, 0] * wrench[0] * ts
            d = mixer[i, 1] * wrench[1] + mixer[i, 2] * wrench[2]
            if base + d > fmax and d > 0.0:
                s_rp = min(s_rp, max(0.0, (fmax - base) / d))
            elif base + d < fmin and d < 0.0:
                s_rp = min(s_rp, max(0.0, (fmin - base) / d))
    s_y = 1.0
    for i in range(n):
        if working[i] > 0.5:
            base = mixer[i, 0] * wrench[0] * ts + s_rp * (
                mixer[i, 1] * wrench[1] + mixer[i, 2] * wrench[2]
            )
            d = mixer[i, 3] * wrench[3]
            if base + d > fmax and d > 0.0:
                s_y = min(s_y, max(0.0, (fmax - base) / d))
            elif base + d < fmin and d < 0.0:
                s_y = min(s_y, max(0.0, (fmin - base) / d))
    for i in range(n):
        if working[i] > 0.5:
            fi = (
                mixer[i, 0] * wrench[0] * ts
                + s_rp * (mixer[i, 1] * wrench[1] + mixer[i, 2] * wrench[2])
                + s_y * mixer[i, 3] * wrench[3]
            )
            f_out[i] = min(fmax, max(fmin, fi))
        else:
            f_out[i] = 0.0


@jit
def position_attitude_control(
    s: np.ndarray,
    pref: np.ndarray,
    vref: np.ndarray,
    aref: np.ndarray,
    yaw_ref: float,
    integ: np.ndarray,
    dt: float,
    vp: np.ndarray,
    cg: np.ndarray,
    r: np.ndarray,
    wrench: np.ndarray,
) -> None:
    """Cascaded position and geometric attitude control on SO(3) (Lee, Leok, McClamroch 2010).

    Position loop: a_cmd = a_ref - Kp e_p - Kd e_v - Ki int(e_p), limited; desired force
    F = m (a_cmd + g e_z) with a tilt limit; thrust T = F . b3. Attitude loop:
    e_R = vee(R_d^T R - R^T R_d) / 2, tau = J (-K_R e_R - K_w w) + w x J w. With
    ``cg[CG_YAW_FREE] == 1`` the desired heading is the current one (rank-3 allocation).
    Writes ``wrench`` = (T N, tau_x, tau_y, tau_z N m) and updates the integral ``integ[0:3]``
    (m s).
    """
    quat_to_rot(s[6:10], r)
    m = vp[VP_MASS]
    g = vp[VP_G]
    ex = s[0] - pref[0]
    ey = s[1] - pref[1]
    ez = s[2] - pref[2]
    imax = cg[CG_IMAX]
    integ[0] = min(imax, max(-imax, integ[0] + ex * dt))
    integ[1] = min(imax, max(-imax, integ[1] + ey * dt))
    integ[2] = min(imax, max(-imax, integ[2] + ez * dt))
    ax = aref[0] - cg[CG_KPXY] * ex - cg[CG_KDXY] * (s[3] - vref[0]) - cg[CG_KIXY] * integ[0]
    ay = aref[1] - cg[CG_KPXY] * ey - cg[CG_KDXY] * (s[4] - vref[1]) - cg[CG_KIXY] * integ[1]
    az = aref[2] - cg[CG_KPZ] * ez - cg[CG_KDZ] * (s[5] - vref[2]) - cg[CG_KIZ] * integ[2]
    axy = math.sqrt(ax * ax + ay * ay)
    amax = cg[CG_AMAX_XY]
    if axy > amax:
        ax *= amax / axy
        ay *= amax / axy
    amz = cg[CG_AMAX_Z]
    az = min(amz, max(-amz, az))
    fx = m * ax
    fy = m * ay
    fz = m * (az + g)
    if fz < 0.1 * m * g:
        fz = 0.1 * m * g
    fxy = math.sqrt(fx * fx + fy * fy)
    tmax = math.tan(cg[CG_TILT_MAX])
    if fxy > tmax * fz:
        fx *= tmax * fz / fxy
        fy *= tmax * fz / fxy
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3x, b3y, b3z = fx / fn, fy / fn, fz / fn
    thrust = fx * r[0, 2] + fy * r[1, 2] + fz * r[2, 2]
    if thrust < 0.0:
        thrust = 0.0
    if cg[CG_YAW_FREE] > 0.5:
        psi = math.atan2(r[1, 0], r[0, 0])
    else:
        psi = yaw_ref
    c1x, c1y = math.cos(psi), math.sin(psi)
    # b2 = b3 x c1 / |.|, b1 = b2 x b3
    b2x = b3y * 0.0 - b3z * c1y
    b2y = b3z * c1x - b3x * 0.0
    b2z = b3x * c1y - b3y * c1x
    nb2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x /= nb2
    b2y /= nb2
    b2z /= nb2
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    # E = R_d^T R (only the skew part is needed)
    # R_d columns: b1, b2, b3
    e01 = b1x * r[0, 1] + b1y * r[1, 1] + b1z * r[2, 1]
    e10 = b2x * r[0, 0] + b2y * r[1, 0] + b2z * r[2, 0]
    e02 = b1x * r[0, 2] + b1y * r[1, 2] + b1z * r[2, 2]
    e20 = b3x * r[0, 0] + b3y * r[1, 0] + b3z * r[2, 0]
    e12 = b2x * r[0, 2] + b2y * r[1, 2] + b2z * r[2, 2]
    e21 = b3x * r[0, 1] + b3y * r[1, 1] + b3z * r[2, 1]
    # e_R = vee(E - E^T)/2
    erx = 0.5 * (e21 - e12)
    ery = 0.5 * (e02 - e20)
    erz = 0.5 * (e10 - e01)
    wx, wy, wz = s[10], s[11], s[12]
    jx, jy, jz = vp[VP_JX], vp[VP_JY], vp[VP_JZ]
    wrench[0] = thrust
    wrench[1] = jx * (-cg[CG_KRXY] * erx - cg[CG_KWXY] * wx) + (wy * jz * wz - wz * jy * wy)
    wrench[2] = jy * (-cg[CG_KRXY] * ery - cg[CG_KWXY] * wy) + (wz * jx * wx - wx * jz * wz)
    wrench[3] = jz * (-cg[CG_KRZ] * erz - cg[CG_KWZ] * wz) + (wx * jy * wy - wy * jx * wx)


@jit
def ocv_cell(bp: np.ndarray, j: int, soc: float) -> float:
    """Open-circuit voltage of one cell (V) at state of charge ``soc`` (Chen & Rincon-Mora 2006)."""
    return (
        -bp[j, BP_OA] * math.exp(-bp[j, BP_OB] * soc)
        + bp[j, BP_OC]
        + bp[j, BP_OD] * soc
        - bp[j, BP_OE] * soc * soc
        + bp[j, BP_OF] * soc * soc * soc
    )


@jit
def r0_cell(bp: np.ndarray, j: int, soc: float) -> float:
    """Series resistance of one cell (ohm) at state of charge ``soc``."""
    return bp[j, BP_R0A] * math.exp(-bp[j, BP_R0B] * soc) + bp[j, BP_R0C]


@jit
def pack_cutoff_voltage(bp: np.ndarray) -> float:
    """The parallel packs' cut-off terminal voltage (V): the highest n_s times cell cut-off."""
    vcut = 0.0
    for j in range(bp.shape[0]):
        vcut = max(vcut, bp[j, BP_NS] * bp[j, BP_VCUT])
    return vcut


@jit
def thevenin_pack(bp: np.ndarray, bs: np.ndarray, j: int) -> tuple[float, float]:
    """(E_j V, R_j ohm) of Thevenin pack j in state ``bs``: E_j = n_s (OCV(s_j) - v_rc,j),
    R_j = n_s R0(s_j) (see :func:`thevenin_step`)."""
    soc = bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
    ns = bp[j, BP_NS]
    return ns * (ocv_cell(bp, j, soc) - bs[j, 1]), ns * r0_cell(bp, j, soc)


@jit
def parallel_draw(e_sum: float, g_sum: float, power: float) -> tuple[float, float, bool]:
    """(current I A, terminal voltage V, collapsed) when Thevenin packs in parallel, with
    ``e_sum`` = sum(E_j/R_j) and ``g_sum`` = sum(1/R_j), deliver ``power`` (W): V I = P with
    V = E_eq - R_eq I; collapsed when no real current delivers it (then the current at the
    discriminant's zero)."""
    e_eq = e_sum / g_sum
    r_eq = 1.0 / g_sum
    disc = e_eq * e_eq - 4.0 * r_eq * power
    collapsed = False
    if disc < 0.0:
        disc = 0.0
        collapsed = True
    i_tot = (e_eq - math.sqrt(disc)) / (2.0 * r_eq)
    return i_tot, e_eq - r_eq * i_tot, collapsed


@jit
def battery_outputs(bo: np.ndarray, v: float, i_tot: float, soc_sum: float, loss: float,
                    ok: float, vcut: float, dt: float, npk: int) -> None:
    """Write ``bo`` at the end of a battery step of ``dt`` (s) (see :func:`battery_step`):
    terminal voltage ``v``, current ``i_tot``, the packs' mean SOC (``soc_sum`` over ``npk``),
    the energies, the filtered voltage and the flags; ``ok`` 0 (a voltage collapse) or 1, and 0
    as well when the filtered voltage is below ``vcut``."""
    collapse = 1.0 - ok
    af = 1.0 - math.exp(-dt / CUTOFF_FILTER_S)
    vf = bo[BO_VF] + (v - bo[BO_VF]) * af
    if vf < vcut:
        ok = 0.0
    bo[BO_V] = v
    bo[BO_I] = i_tot
    bo[BO_SOC] = soc_sum / npk
    bo[BO_ETERM] += v * i_tot * dt
    bo[BO_ELOSS] += loss
    bo[BO_OK] = ok
    bo[BO_VF] = vf
    bo[BO_COLLAPSE] = collapse


@jit
def load_at(load_w: np.ndarray, t: float, dt_load: float) -> float:
    """The predicted load (W) at ``t`` (s): ``load_w`` sampled every ``dt_load`` s, its last
    value held past its end (0 when it is empty)."""
    nl = load_w.shape[0]
    k = int(t / dt_load)
    if k >= nl:
        k = nl - 1
    return load_w[k] if nl > 0 else 0.0


@jit
def cutoff_time(t: float, dt: float, v_prev: float, v: float, vcut: float) -> float:
    """When a prediction step of ``dt`` from ``t`` (s) that took the voltage from ``v_prev`` to
    ``v`` crossed the cut-off ``vcut``: linear inside the step when it crossed it from above,
    ``t`` otherwise (a collapse, or already below)."""
    if v_prev > vcut and v < vcut and v_prev - v > 1e-12:
        return t + dt * (v_prev - vcut) / (v_prev - v)
    return t


@jit
def battery_step(power: float, dt: float, bp: np.ndarray, bs: np.ndarray, bo: np.ndarray) -> None:
    """Advance the parallel packs by ``dt`` (s) under electrical load ``power`` (W).

    Dispatches on the cell model of the packs (``bp[:, BP_MODEL]``, the same for all packs).
    Writes ``bo`` (BO_*). ``bo[BO_OK] = 0`` if the power cannot be delivered (voltage collapse)
    or the filtered terminal voltage ``bo[BO_VF]`` (time constant CUTOFF_FILTER_S) is below
    cut-off. ``predict_eod`` acts on the unfiltered voltage.
    """
    if bp[0, BP_MODEL] > 0.5:
        circuit_step(power, dt, bp, bs, bo)
    else:
        thevenin_step(power, dt, bp, bs, bo)


@jit
def thevenin_step(power: float, dt: float, bp: np.ndarray, bs: np.ndarray, bo: np.ndarray
                  ) -> None:
    """Battery step for Thevenin LiPo cells (see :func:`battery_step`).

    Pack j (n_s cells in series, Thevenin cell model): V = E_j - R_j I_j with
    E_j = n_s (OCV(s_j) - v_rc,j) and R_j = n_s R0(s_j). Packs in parallel share V, so
    E_eq = sum(E_j/R_j) / sum(1/R_j), R_eq = 1 / sum(1/R_j), and V I = P gives
    I = (E_eq - sqrt(E_eq^2 - 4 R_eq P)) / (2 R_eq). The RC pair is discretised exactly:
    v_rc' = v_rc e^(-dt/tau) + R1 I_j (1 - e^(-dt/tau)), tau = R1 C1; charge drawn
    q_j' = q_j + I_j dt.
    """
    # the pack's E_j, R_j and the parallel solve are written out here, not called
    # (:func:`thevenin_pack`, :func:`parallel_draw`): compiled, the calls made this step, which
    # every GNC step runs, a fifth slower (benchmarks/bench_hifi.py, the stepped EOD prediction)
    npk = bp.shape[0]
    g_sum = 0.0
    e_sum = 0.0
    vcut = 0.0
    for j in range(npk):
        soc = bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
        ns = bp[j, BP_NS]
        e = ns * (ocv_cell(bp, j, soc) - bs[j, 1])
        rj = ns * r0_cell(bp, j, soc)
        g_sum += 1.0 / rj
        e_sum += e / rj
        vcut = max(vcut, ns * bp[j, BP_VCUT])
    e_eq = e_sum / g_sum
    r_eq = 1.0 / g_sum
    disc = e_eq * e_eq - 4.0 * r_eq * power
    ok = 1.0
    if disc < 0.0:
        disc = 0.0
        ok = 0.0
    i_tot = (e_eq - math.sqrt(disc)) / (2.0 * r_eq)
    v = e_eq - r_eq * i_tot
    loss = 0.0
    soc_mean = 0.0
    for j in range(npk):
        soc = bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
        ns = bp[j, BP_NS]
        e = ns * (ocv_cell(bp, j, soc) - bs[j, 1])
        rj = ns * r0_cell(bp, j, soc)
        ij = (e - v) / rj
        r1 = bp[j, BP_R1]
        a = math.exp(-dt / (r1 * bp[j, BP_C1]))
        vrc0 = bs[j, 1]
        vrc1 = vrc0 * a + r1 * ij * (1.0 - a)
        # resistive loss: I^2 R0 plus the RC-pair resistor (mean of v_rc^2 / R1 over the step)
        loss += (ij * ij * rj + ns * 0.5 * (vrc0 * vrc0 + vrc1 * vrc1) / r1) * dt
        bs[j, 1] = vrc1
        bs[j, 0] += ij * dt
        soc_mean += bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
    battery_outputs(bo, v, i_tot, soc_mean, loss, ok, vcut, dt, npk)


@jit
def circuit_cell_voltages(bp: np.ndarray, bs: np.ndarray, j: int) -> tuple[float, float]:
    """(terminal voltage of one cell V, SOC) of pack j under the BatteryCircuit model."""
    soc = bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
    qb = bp[j, BP_QMAX] - bp[j, BP_Q] * (1.0 - soc)
    cb = bp[j, BP_CBP0] * soc**3 + bp[j, BP_CBP1] * soc**2 + bp[j, BP_CBP2] * soc + bp[j, BP_CBP3]
    return qb / cb - bs[j, 1] - bs[j, 2], soc


@jit
def circuit_step(power: float, dt: float, bp: np.ndarray, bs: np.ndarray, bo: np.ndarray
                 ) -> None:
    """Battery step for BatteryCircuit cells (see :func:`battery_step` and BP_QMAX...).

    The terminal voltage is a function of the state only (no series resistor), so each pack
    delivers an equal share of the power at its own voltage, I_j = P / (n_packs V_j). Cell
    current ib = I_j + v / Rp (parasitic drain); dqb/dt = -ib; each RC pair is discretised
    exactly with its resistance at the start of the step,
    V' = V e^(-dt/tau) + R ib (1 - e^(-dt/tau)).
    """
    npk = bp.shape[0]
    ok = 1.0
    i_tot = 0.0
    loss = 0.0
    soc_mean = 0.0
    for j in range(npk):
        ns = bp[j, BP_NS]
        vc, soc = circuit_cell_voltages(bp, bs, j)
        if vc <= 0.0:
            ok = 0.0
            vc = 1e-9
        ij = power / (npk * ns * vc)
        ib = ij + vc / bp[j, BP_RP]
        i_tot += ij
        rs = bp[j, BP_RS]
        rcp = bp[j, BP_RCP0] + bp[j, BP_RCP1] * math.exp(bp[j, BP_RCP2] * (1.0 - soc))
        a_s = math.exp(-dt / (rs * bp[j, BP_CS]))
        a_p = math.exp(-dt / (rcp * bp[j, BP_CCP]))
        vs0 = bs[j, 1]
        vp0 = bs[j, 2]
        bs[j, 1] = vs0 * a_s + rs * ib * (1.0 - a_s)
        bs[j, 2] = vp0 * a_p + rcp * ib * (1.0 - a_p)
        bs[j, 0] += ib * dt
        loss += ns * (0.5 * (vs0 * vs0 + bs[j, 1] ** 2) / rs
                      + 0.5 * (vp0 * vp0 + bs[j, 2] ** 2) / rcp + vc * vc / bp[j, BP_RP]) * dt
        soc_mean += bp[j, BP_SOC0] - bs[j, 0] / bp[j, BP_Q]
    v = power / i_tot if i_tot > 0.0 else 0.0
    if i_tot <= 0.0:
        # no load: report the mean open-circuit-side voltage
        v = 0.0
        for j in range(npk):
            vc, _ = circuit_cell_voltages(bp, bs, j)
            v += bp[j, BP_NS] * vc / npk
    battery_outputs(bo, v, i_tot, soc_mean, loss, ok, pack_cutoff_voltage(bp), dt, npk)


@jit
def predict_eod(
    bp: np.ndarray,
    bs: np.ndarray,
    load_w: np.ndarray,
    dt_load: float,
    dt_pred: float,
    horizon_s: float,
) -> float:
    """Time (s) until the terminal voltage reaches cut-off under a predicted load.

    ``load_w`` (W) is sampled every ``dt_load`` s from now on; past its end the last value holds.
    The battery equations of :func:`battery_step` are integrated with step ``dt_pred`` (s) on a
    copy of the state ``bs`` until the unfiltered terminal voltage reaches cut-off; the crossing
    is interpolated linearly inside the last step.
    Returns ``horizon_s`` if cut-off is not reached within it.
    """
    if bp[0, BP_MODEL] < 0.5:
        return _predict_eod_thevenin(bp, bs, load_w, dt_load, dt_pred, horizon_s)
    return predict_eod_stepped(bp, bs, load_w, dt_load, dt_pred, horizon_s)


@jit
def predict_eod_stepped(bp: np.ndarray, bs: np.ndarray, load_w: np.ndarray, dt_load: float,
                        dt_pred: float, horizon_s: float) -> float:
    """:func:`predict_eod`'s general path for any cell model: :func:`battery_step` stepped on a
    copy of ``bs`` (the Thevenin fast path gives the same numbers; ``benchmarks/bench_hifi.py``
    times the two)."""
    bsc = bs.copy()
    bo = np.zeros(BO_LEN)
    t = 0.0
    vcut = pack_cutoff_voltage(bp)
    v_prev = -1.0
    while t < horizon_s:
        battery_step(load_at(load_w, t, dt_load), dt_pred, bp, bsc, bo)
        v = bo[BO_V]
        if v < vcut or bo[BO_COLLAPSE] > 0.5:
            return cutoff_time(t, dt_pred, v_prev, v, vcut)
        v_prev = v
        t += dt_pred
    return horizon_s


@jit
def _predict_eod_thevenin(bp: np.ndarray, bs: np.ndarray, load_w: np.ndarray, dt_load: float,
                          dt_pred: float, horizon_s: float) -> float:
    """:func:`predict_eod` for Thevenin cells: :func:`thevenin_step`'s voltage equations with
    what is constant over the prediction (the RC pairs' decay over a step, the cut-off) computed
    once and each pack's EMF and resistance once per step (the same expressions in the same
    order, so the same numbers); the energy and filter outputs nothing here reads are skipped."""
    npk = bp.shape[0]
    bsc = bs.copy()
    a_rc = np.empty(npk)
    e_j = np.empty(npk)
    r_j = np.empty(npk)
    vcut = pack_cutoff_voltage(bp)
    for j in range(npk):
        a_rc[j] = math.exp(-dt_pred / (bp[j, BP_R1] * bp[j, BP_C1]))
    t = 0.0
    v_prev = -1.0
    while t < horizon_s:
        g_sum = 0.0
        e_sum = 0.0
        for j in range(npk):
            e, rj = thevenin_pack(bp, bsc, j)
            e_j[j] = e
            r_j[j] = rj
            g_sum += 1.0 / rj
            e_sum += e / rj
        _, v, collapse = parallel_draw(e_sum, g_sum, load_at(load_w, t, dt_load))
        for j in range(npk):
            ij = (e_j[j] - v) / r_j[j]
            r1 = bp[j, BP_R1]
            a = a_rc[j]
            bsc[j, 1] = bsc[j, 1] * a + r1 * ij * (1.0 - a)
            bsc[j, 0] += ij * dt_pred
        if v < vcut or collapse:
            return cutoff_time(t, dt_pred, v_prev, v, vcut)
        v_prev = v
        t += dt_pred
    return horizon_s


@jit
def reference_at(ref: np.ndarray, ref_dt: float, t_plan: float, pref: np.ndarray,
                 vref: np.ndarray, aref: np.ndarray) -> float:
    """The plan's reference at plan time ``t_plan`` (s; held at the first sample before the plan
    starts and at the last after it ends): position, velocity and acceleration linearly
    interpolated between the samples ``ref`` (every ``ref_dt`` s) into ``pref``, ``vref``,
    ``aref``; returns the yaw of the sample before (held, not interpolated)."""
    nref = ref.shape[0]
    tp = t_plan / ref_dt
    if tp < 0.0:
        tp = 0.0
    i0 = int(tp)
    if i0 >= nref - 1:
        i0 = nref - 1
        fr = 0.0
    else:
        fr = tp - i0
    i1 = min(i0 + 1, nref - 1)
    for c in range(3):
        pref[c] = ref[i0, c] * (1.0 - fr) + ref[i1, c] * fr
        vref[c] = ref[i0, 3 + c] * (1.0 - fr) + ref[i1, 3 + c] * fr
        aref[c] = ref[i0, 6 + c] * (1.0 - fr) + ref[i1, 6 + c] * fr
    return ref[i0, 9]


@jit
def rotor_speed_feedback(wrench: np.ndarray, integ: np.ndarray, w: np.ndarray, vp: np.ndarray,
                         rotor_xy: np.ndarray, rotor_yaw: np.ndarray) -> None:
    """Rotor-speed feedback (ESC telemetry): a rotor slower than the motor model says (e.g.
    seized) leaves a wrench deficit; add it to the demand ``wrench`` so the other rotors make it
    up, like incremental (INDI-type) allocation. ``integ[3:]``: the modelled rotor speeds,
    ``w``: the measured ones (rad/s). Zero when every motor follows its model, so nominal flight
    is unchanged."""
    kt = vp[VP_KT]
    for i in range(rotor_xy.shape[0]):
        df = kt * (integ[3 + i] * integ[3 + i] - w[i] * w[i])
        wrench[0] += df
        wrench[1] += rotor_xy[i, 1] * df
        wrench[2] -= rotor_xy[i, 0] * df
        wrench[3] += rotor_yaw[i] * vp[VP_KQ] / kt * df


@jit
def commanded_thrusts(x: np.ndarray, integ: np.ndarray, ref: np.ndarray, ref_dt: float,
                      t_plan: float, dt: float, gnc, f_out: np.ndarray) -> None:
    """The GNC's rotor-thrust command (N) at state ``x`` and plan time ``t_plan`` into
    ``f_out``: the control law, rotor-speed feedback and allocation of :func:`run_steps` on a
    copy of the controller state ``integ`` (nothing is changed); ``gnc`` a
    :class:`uascma.hifi.records.Gnc`."""
    vp, cg, mixer, working, rotor_xy, rotor_yaw = gnc
    ref3 = np.empty((3, 3))
    yaw_ref = reference_at(ref, ref_dt, t_plan, ref3[0], ref3[1], ref3[2])
    s = x[:13].copy()
    ig = integ.copy()
    r = np.zeros((3, 3))
    wrench = np.zeros(4)
    position_attitude_control(s, ref3[0], ref3[1], ref3[2], yaw_ref, ig, dt, vp, cg, r, wrench)
    n = rotor_xy.shape[0]
    if cg[CG_RFB] > 0.5 and ig.shape[0] >= 3 + n:
        rotor_speed_feedback(wrench, ig, x[13:], vp, rotor_xy, rotor_yaw)
    kt = vp[VP_KT]
    allocate(wrench, mixer, working, kt * vp[VP_WMIN] * vp[VP_WMIN],
             kt * vp[VP_WMAX] * vp[VP_WMAX], f_out)


@jit
def run_chunk(loop, step0: int, n_steps: int, log_i0: int) -> int:
    """Advance the closed loop (GNC, motors, rigid body, battery) by ``n_steps`` steps of ``dt``.

    ``thrust_acc`` (float64[n + 1]) accumulates, per step, the thrust (N) each rotor gives if
    it follows the GNC's motor model (``kt`` times the modelled speed squared), and the step count
    in its last entry: the input of the fault detector (uascma.hifi.diagnosis), which resets it.

    ``step0`` is the global step index at the start (time = step0 dt), so that time and the log
    grid do not depend on how the flight is cut into chunks.

    ``ref`` (float64[K, 10]): plan samples every ``ref_dt`` s from plan time 0 = sim time
    ``ref_t0``: position (3), velocity (3), acceleration (3), yaw (rad); linear interpolation,
    held after the end. ``wind`` (float64[W, 3], m/s): wind velocity every ``wind_dt`` s from
    t = 0. ``hmap`` (float64[nx, ny], m): building roof height raster (collision if z below it).
    ``log`` rows are written at global steps that are multiples of ``log_every``, from row
    ``log_i0``; ``stats``: [0] max tracking error (m), [1] rows logged so far, [2] global step
    index reached,
    [3] min filtered voltage (V), [4] distance flown (m), [5] mechanical energy of the rotors (J).
    Returns an exit code ST_*.

    The loop's arrays and settings are the fields of ``loop``, a
    :class:`uascma.hifi.records.Loop` (:mod:`uascma.hifi.records`).
    """
    n = loop.rotor_xy.shape[0]
    return run_steps(loop, step0, n_steps, log_i0, Work(
        np.zeros(13), np.zeros(n), np.zeros((3, 3)), np.zeros((5, 13)), np.zeros(3),
        np.zeros(4), np.zeros(n), np.zeros((4, 3))))


@jit
def run_steps(loop, step0: int, n_steps: int, log_i0: int, work) -> int:
    """:func:`run_chunk` with its work arrays given (a loop that calls it often, as the
    compiled fault layer does every filter step, allocates them once): ``s`` (13), ``w`` (n),
    ``r`` (3, 3), ``ds`` (5, 13), ``tau`` (3), ``wrench`` (4), ``fcmd`` (n), ``ref3`` (4, 3),
    the fields of ``work`` (a :class:`uascma.hifi.records.Work`). The records are unpacked
    first: the loop is the code it was with one argument each."""
    (x, integ, dt, vp, cg, rotor_xy, rotor_yaw, mixer, working, thrust_scale, power_scale,
     jammed, ref, ref_dt, ref_t0, wind, wind_dt, bp, bs, bo, hmap, hmap_x0, hmap_y0, hmap_res,
     err_max_m, done_tol_m, log, log_every, stats, thrust_acc) = loop
    s, w, r, ds, tau, wrench, fcmd, ref3 = work
    n = rotor_xy.shape[0]
    for c in range(13):
        s[c] = x[c]
    for i in range(n):
        w[i] = x[13 + i]
    ds1 = ds[0]
    ds2 = ds[1]
    ds3 = ds[2]
    ds4 = ds[3]
    st = ds[4]
    pref = ref3[0]
    vref = ref3[1]
    aref = ref3[2]
    wv = ref3[3]
    nref = ref.shape[0]
    nw = wind.shape[0]
    kt = vp[VP_KT]
    fmin = kt * vp[VP_WMIN] * vp[VP_WMIN]
    fmax = kt * vp[VP_WMAX] * vp[VP_WMAX]
    a_m = math.exp(-dt / vp[VP_TAU_M])
    nx = hmap.shape[0]
    ny = hmap.shape[1]
    t_end_plan = ref_t0 + (nref - 1) * ref_dt
    status = ST_RUNNING
    t = step0 * dt
    li = log_i0
    steps = step0
    for k in range(n_steps):
        yaw_ref = reference_at(ref, ref_dt, t - ref_t0, pref, vref, aref)
        # --- wind ---
        tw = t / wind_dt
        j0 = int(tw)
        if j0 >= nw - 1:
            j0 = nw - 1
            fw = 0.0
        else:
            fw = tw - j0
        j1 = min(j0 + 1, nw - 1)
        for c in range(3):
            wv[c] = wind[j0, c] * (1.0 - fw) + wind[j1, c] * fw
        # --- GNC (200 Hz): position/attitude control and allocation over working rotors ---
        position_attitude_control(s, pref, vref, aref, yaw_ref, integ, dt, vp, cg, r, wrench)
        if cg[CG_RFB] > 0.5:
            rotor_speed_feedback(wrench, integ, w, vp, rotor_xy, rotor_yaw)
        allocate(wrench, mixer, working, fmin, fmax, fcmd)
        # --- motors: first-order lag towards the commanded speed, exact over the step ---
        pmech = 0.0
        for i in range(n):
            wc = math.sqrt(fcmd[i] / kt) if fcmd[i] > 0.0 else 0.0
            we = wc + (integ[3 + i] - wc) * a_m
            integ[3 + i] = min(vp[VP_WMAX], max(0.0, we))
            thrust_acc[i] += kt * integ[3 + i] * integ[3 + i]
            if jammed[i] > 0.5:
                w[i] = 0.0
            else:
                w[i] = wc + (w[i] - wc) * a_m
                w[i] = min(vp[VP_WMAX], max(0.0, w[i]))
            pmech += power_scale[i] * vp[VP_KP] * w[i] * w[i] * w[i]
        thrust_acc[n] += 1.0
        # --- rigid body: RK4 with the rotor wrench held over the step ---
        ft = rotor_wrench(w, thrust_scale, vp, rotor_xy, rotor_yaw, tau)
        rigid_body_deriv(s, ft, tau, wv, vp, r, ds1)
        for c in range(13):
            st[c] = s[c] + 0.5 * dt * ds1[c]
        rigid_body_deriv(st, ft, tau, wv, vp, r, ds2)
        for c in range(13):
            st[c] = s[c] + 0.5 * dt * ds2[c]
        rigid_body_deriv(st, ft, tau, wv, vp, r, ds3)
        for c in range(13):
            st[c] = s[c] + dt * ds3[c]
        rigid_body_deriv(st, ft, tau, wv, vp, r, ds4)
        px0, py0, pz0 = s[0], s[1], s[2]
        for c in range(13):
            s[c] += dt * (ds1[c] + 2.0 * ds2[c] + 2.0 * ds3[c] + ds4[c]) / 6.0
        qn = math.sqrt(s[6] * s[6] + s[7] * s[7] + s[8] * s[8] + s[9] * s[9])
        for c in range(6, 10):
            s[c] /= qn
        stats[4] += math.sqrt((s[0] - px0) ** 2 + (s[1] - py0) ** 2 + (s[2] - pz0) ** 2)
        stats[5] += pmech * dt
        # --- battery ---
        pel = pmech / vp[VP_ETA] + vp[VP_PAVI]
        battery_step(pel, dt, bp, bs, bo)
        steps = step0 + k + 1
        t = steps * dt
        err = math.sqrt((s[0] - pref[0]) ** 2 + (s[1] - pref[1]) ** 2 + (s[2] - pref[2]) ** 2)
        if err > stats[0]:
            stats[0] = err
        if bo[BO_VF] < stats[3]:
            stats[3] = bo[BO_VF]
        # --- log ---
        if steps % log_every == 0 and li < log.shape[0]:
            log[li, LG_T] = t
            for c in range(3):
                log[li, LG_P + c] = s[c]
                log[li, LG_V + c] = s[3 + c]
                log[li, LG_PREF + c] = pref[c]
                log[li, LG_WIND + c] = wv[c]
            for c in range(4):
                log[li, LG_Q + c] = s[6 + c]
            log[li, LG_ERR] = err
            log[li, LG_VOLT] = bo[BO_V]
            log[li, LG_CURR] = bo[BO_I]
            log[li, LG_SOC] = bo[BO_SOC]
            log[li, LG_POWER] = pel
            for i in range(n):
                log[li, LG_W + i] = w[i]
            li += 1
        # --- exit conditions ---
        bad = False
        for c in range(13):
            if not math.isfinite(s[c]):
                bad = True
        if bad:
            status = ST_NAN
            break
        if err > err_max_m:
            status = ST_UNSTABLE
            break
        if bo[BO_OK] < 0.5:
            status = ST_BATTERY
            break
        ix = int((s[0] - hmap_x0) / hmap_res)
        iy = int((s[1] - hmap_y0) / hmap_res)
        if s[2] < 0.0:
            status = ST_COLLISION
            break
        if 0 <= ix < nx and 0 <= iy < ny and s[2] < hmap[ix, iy]:
            status = ST_COLLISION
            break
        if t >= t_end_plan and err < done_tol_m:
            sp = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
            if sp < 0.5:
                status = ST_COMPLETED
                break
    # element loops, not slice assignments: numba compiles a slice assignment's shape-mismatch
    # error path (string formatting), a tenth of this kernel's first compile
    for c in range(13):
        x[c] = s[c]
    for i in range(n):
        x[13 + i] = w[i]
    stats[1] = li
    stats[2] = steps
    return status


@jit
def linear_filter_run(phi: np.ndarray, lq: np.ndarray, c: np.ndarray, x0: np.ndarray,
                      noise: np.ndarray, out: np.ndarray) -> None:
    """Run x' = Phi x + Lq n_k, y_k = c . x_k over the rows of ``noise`` (K, n); ``out`` (K,)."""
    n = x0.shape[0]
    x = x0.copy()
    xn = np.zeros(n)
    for k in range(noise.shape[0]):
        y = 0.0
        for i in range(n):
            y += c[i] * x[i]
        out[k] = y
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += phi[i, j] * x[j] + lq[i, j] * noise[k, j]
            xn[i] = acc
        for i in range(n):
            x[i] = xn[i]
