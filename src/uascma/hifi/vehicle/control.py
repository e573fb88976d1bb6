"""GNC gains: cascaded position loop and geometric attitude loop at the GNC rate (200 Hz).

The control law itself is :func:`uascma.hifi.vehicle.kernels.position_attitude_control` (Lee, Leok
and
McClamroch 2010, "Geometric tracking control of a quadrotor UAV on SE(3)", with a PID position
loop), and the allocation over the working rotors with prioritised saturation is
:func:`uascma.hifi.vehicle.kernels.allocate`; the mixer for a set of working rotors comes from
:meth:`uascma.hifi.vehicle.airframe.Airframe.mixer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uascma.hifi.vehicle import kernels as K


@dataclass(frozen=True)
class ControlGains:
    """Gains and limits of the GNC loops (units in the names; ``[control]`` of ``hifi.toml``).

    Position loop natural frequency 1.6 rad/s horizontally (2.0 vertically), damping ~1; the
    attitude loop at 12 rad/s is ~5x faster than the position loop and ~2.4x slower than the
    motors (1/0.035 s), the usual separation for a cascade.

    ``rotor_speed_feedback``: compare the measured rotor speeds (ESC telemetry) with the motor
    model driven by the commands and add the wrench the rotors fail to deliver to the demand
    (an incremental, INDI-type correction). It changes nothing while every motor follows its
    model; after a jam it lets the vehicle ride out the time until the fault is detected and
    the allocation is reconfigured (docs/hifi.md, "Jam before detection").
    """

    kp_xy_per_s2: float
    kp_z_per_s2: float
    kd_xy_per_s: float
    kd_z_per_s: float
    ki_xy_per_s3: float
    ki_z_per_s3: float
    integral_limit_m_s: float
    accel_limit_xy_m_s2: float
    accel_limit_z_m_s2: float
    tilt_limit_rad: float
    k_att_xy_per_s2: float
    k_att_z_per_s2: float
    k_rate_xy_per_s: float
    k_rate_z_per_s: float
    rotor_speed_feedback: bool

    def vector(self, yaw_free: bool = False) -> np.ndarray:
        """The flat gain vector ``cg`` of the kernels (layout ``_kernels.CG_*``)."""
        cg = np.zeros(K.CG_LEN)
        cg[K.CG_KPXY] = self.kp_xy_per_s2
        cg[K.CG_KPZ] = self.kp_z_per_s2
        cg[K.CG_KDXY] = self.kd_xy_per_s
        cg[K.CG_KDZ] = self.kd_z_per_s
        cg[K.CG_KIXY] = self.ki_xy_per_s3
        cg[K.CG_KIZ] = self.ki_z_per_s3
        cg[K.CG_IMAX] = self.integral_limit_m_s
        cg[K.CG_AMAX_XY] = self.accel_limit_xy_m_s2
        cg[K.CG_AMAX_Z] = self.accel_limit_z_m_s2
        cg[K.CG_TILT_MAX] = self.tilt_limit_rad
        cg[K.CG_KRXY] = self.k_att_xy_per_s2
        cg[K.CG_KRZ] = self.k_att_z_per_s2
        cg[K.CG_KWXY] = self.k_rate_xy_per_s
        cg[K.CG_KWZ] = self.k_rate_z_per_s
        cg[K.CG_YAW_FREE] = 1.0 if yaw_free else 0.0
        cg[K.CG_RFB] = 1.0 if self.rotor_speed_feedback else 0.0
        return cg
