"""Multirotor airframe: mass properties, rotor geometry, aerodynamics, and control allocation.

One params file per airframe (``configs/hexacopter.toml``), every number with its unit in the key,
checked against :data:`SCHEMA` (:mod:`uascma.schema`; every key required).
The rotor count is the length of ``rotor_azimuth_deg``; nothing assumes four or six rotors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uascma import schema
from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ConfigError
from uascma.hifi.vehicle import kernels as K


def _n(doc: str, unit: str, lo: float, hi: float) -> schema.Num:
    return schema.Num(doc=doc, unit=unit, ge=lo, le=hi)


#: The schema of an airframe params file (every key required; sources in the file's comments).
SCHEMA = schema.Table(fields={"airframe": schema.Table(fields={
    "name": schema.Str(doc="name of the airframe", nonempty=True),
    "mass_kg": _n("take-off mass", "kg", 1e-3, 1e3),
    "inertia_kg_m2": schema.List(doc="diagonal inertia Jx, Jy, Jz", min_len=3, max_len=3,
                                 item=schema.Num(unit="kg m^2", gt=0.0)),
    "arm_length_m": _n("hub to rotor axis", "m", 1e-3, 10.0),
    "thrust_coefficient_n_per_rad2_s2": _n("kT, f = kT w^2", "N/(rad/s)^2", 1e-12, 1.0),
    "torque_coefficient_nm_per_rad2_s2": _n("kQ, reaction torque q = kQ w^2", "N m/(rad/s)^2",
                                            1e-14, 1.0),
    "rotor_azimuth_deg": schema.List(doc="rotor azimuths from body +x towards +y; the rotor "
                                     "count is the length", min_len=3, max_len=64,
                                     item=schema.Num(unit="deg", ge=-360.0, le=360.0)),
    "rotor_yaw_sign": schema.List(doc="sign of each rotor's reaction torque about +z_b, one per "
                                  "rotor", min_len=3, max_len=64,
                                  item=schema.Num(unit="-", ge=-1.0, le=1.0)),
    "motor_time_constant_s": _n("first-order motor lag", "s", 1e-4, 5.0),
    "rotor_speed_min_rad_s": _n("lowest rotor speed", "rad/s", 0.0, 1e4),
    "rotor_speed_max_rad_s": _n("highest rotor speed (> rotor_speed_min_rad_s)", "rad/s", 1.0,
                                1e4),
    "drag_coefficient_kg_per_m": schema.List(doc="quadratic body drag 0.5 rho Cd A along body "
                                             "x, y, z", min_len=3, max_len=3,
                                             item=schema.Num(unit="kg/m", ge=0.0)),
    "rotor_radius_m": _n("rotor radius", "m", 1e-3, 10.0),
    "figure_of_merit": _n("rotor figure of merit", "-", 0.05, 1.0),
    "air_density_kg_m3": _n("air density", "kg/m^3", 0.1, 2.0),
    "motor_esc_efficiency": _n("motor times ESC efficiency", "-", 0.05, 1.0),
    "avionics_power_w": _n("avionics and payload power", "W", 0.0, 1e4),
    "gravity_m_s2": _n("gravity", "m/s^2", 0.1, 100.0),
})})


def default_airframe_path() -> Path:
    """Path of the packaged hexacopter params file."""
    return packaged_config_path("hexacopter.toml")


#: where :meth:`Airframe.vehicle_params` puts each attribute in ``vp`` (an index, or a slice
#: for a vector)
_VP_LAYOUT: tuple[tuple[int | slice, str], ...] = (
    (K.VP_MASS, "mass_kg"), (slice(K.VP_JX, K.VP_JZ + 1), "inertia_kg_m2"), (K.VP_KT, "kt"),
    (K.VP_KQ, "kq"), (K.VP_TAU_M, "motor_time_constant_s"), (K.VP_WMIN, "rotor_speed_min_rad_s"),
    (K.VP_WMAX, "rotor_speed_max_rad_s"), (slice(K.VP_CDX, K.VP_CDZ + 1),
                                           "drag_coefficient_kg_per_m"),
    (K.VP_G, "gravity_m_s2"), (K.VP_KP, "power_coefficient"), (K.VP_ETA, "motor_esc_efficiency"),
    (K.VP_PAVI, "avionics_power_w"))


@dataclass(frozen=True)
class Airframe:
    """A multirotor airframe (SI units; see the params file for sources).

    Attributes: ``mass_kg``; ``inertia_kg_m2`` (3,) diagonal; ``rotor_xy_m`` (n, 2) rotor hub
    positions in the body frame; ``rotor_yaw_sign`` (n,) sign of the reaction torque about +z_b;
    ``kt`` N/(rad/s)^2; ``kq`` N m/(rad/s)^2; the rest as named.
    """

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    rotor_xy_m: np.ndarray
    rotor_yaw_sign: np.ndarray
    kt: float
    kq: float
    motor_time_constant_s: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    drag_coefficient_kg_per_m: np.ndarray
    rotor_radius_m: float
    figure_of_merit: float
    air_density_kg_m3: float
    motor_esc_efficiency: float
    avionics_power_w: float
    gravity_m_s2: float

    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return int(self.rotor_xy_m.shape[0])

    @property
    def weight_n(self) -> float:
        """Weight m g (N)."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def rotor_disk_area_m2(self) -> float:
        """Disk area of one rotor (m^2)."""
        return math.pi * self.rotor_radius_m**2

    @property
    def power_coefficient(self) -> float:
        """kp (W/(rad/s)^3) with shaft power P = kp w^3 = (kT w^2)^1.5 / (FM sqrt(2 rho A))."""
        return self.kt**1.5 / (
            self.figure_of_merit * math.sqrt(2.0 * self.air_density_kg_m3 * self.rotor_disk_area_m2)
        )

    def rotor_power_w(self, thrust_n: np.ndarray | float) -> np.ndarray:
        """Shaft power (W) of a rotor giving ``thrust_n`` (N), by momentum theory with FM."""
        t = np.maximum(np.asarray(thrust_n, dtype=float), 0.0)
        return t**1.5 / (
            self.figure_of_merit * math.sqrt(2.0 * self.air_density_kg_m3 * self.rotor_disk_area_m2)
        )

    def electrical_power_w(self, rotor_thrust_n: np.ndarray) -> np.ndarray:
        """Battery power (W) for rotor thrusts ``rotor_thrust_n`` (..., n) N.

        Shaft power over the motor and ESC efficiency, plus the avionics power.
        """
        return (
            self.rotor_power_w(rotor_thrust_n).sum(axis=-1) / self.motor_esc_efficiency
            + self.avionics_power_w
        )

    def hover_rotor_speed(self, n_working: int | None = None) -> float:
        """Rotor speed (rad/s) at which ``n_working`` equal rotors carry the weight."""
        nw = self.n_rotors if n_working is None else n_working
        return math.sqrt(self.weight_n / (nw * self.kt))

    def vehicle_params(self) -> np.ndarray:
        """The flat parameter vector ``vp`` of the kernels (layout ``kernels.VP_*``)."""
        vp = np.zeros(K.VP_LEN)
        for where, name in _VP_LAYOUT:
            vp[where] = getattr(self, name)
        return vp

    def allocation_matrix(self) -> np.ndarray:
        """B (4, n): wrench (T N, tau_x, tau_y, tau_z N m) = B f for rotor thrusts f (N)."""
        b = np.empty((4, self.n_rotors))
        b[0] = 1.0
        b[1] = self.rotor_xy_m[:, 1]
        b[2] = -self.rotor_xy_m[:, 0]
        b[3] = self.rotor_yaw_sign * self.kq / self.kt
        return b

    def mixer(self, working: np.ndarray) -> tuple[np.ndarray, bool]:
        """Control allocation over the working rotors.

        ``working`` (n,) bool. Returns the mixer M (n, 4) with f = M w (zero rows for rotors off)
        and ``yaw_free``: True when the working set cannot command yaw independently (rank 3:
        e.g. a PNPNPN hexacopter with rotors k and k+3 off). Then the yaw torque is replaced by
        the value the rank-3 set forces (projection along the left null vector), so that thrust,
        roll and pitch are met exactly and the heading is left free.
        """
        working = np.asarray(working, dtype=bool)
        if working.shape != (self.n_rotors,):
            raise ValueError(f"working must have shape ({self.n_rotors},)")
        b = self.allocation_matrix()[:, working]
        u, sv, _ = np.linalg.svd(b)
        rank = int((sv > 1e-9 * sv[0]).sum())
        proj = np.eye(4)
        yaw_free = False
        if rank < 4:
            if rank < 3:
                raise ValueError("working rotors cannot control thrust, roll and pitch")
            y = u[:, 3]  # left null vector: y^T B = 0
            if abs(y[3]) < 1e-9:
                raise ValueError("working rotors cannot control thrust, roll and pitch")
            # tau_z := -(y0 T + y1 tau_x + y2 tau_y) / y3, i.e. w' = (I - e4 y^T / y3) w
            proj = np.eye(4) - np.outer(np.eye(4)[3], y) / y[3]
            yaw_free = True
        m = np.zeros((self.n_rotors, 4))
        m[working] = np.linalg.pinv(b) @ proj
        return m, yaw_free


def airframe_from_dict(data: dict[str, Any], path: str | None = None) -> Airframe:
    """Validate an ``[airframe]`` table and build the :class:`Airframe`; ConfigError if bad."""
    tab = schema.check(SCHEMA, data, path)["airframe"]
    az = tab["rotor_azimuth_deg"]
    ys = tab["rotor_yaw_sign"]
    if len(ys) != len(az) or any(s not in (1.0, -1.0) for s in ys):
        raise ConfigError(
            f"must list +1 or -1 for each of the {len(az)} rotors", key="airframe.rotor_yaw_sign",
            path=path,
        )
    arm = tab["arm_length_m"]
    azr = np.radians(np.asarray(az, dtype=float))
    wmin = tab["rotor_speed_min_rad_s"]
    wmax = tab["rotor_speed_max_rad_s"]
    if wmax <= wmin:
        raise ConfigError("must exceed rotor_speed_min_rad_s", key="airframe.rotor_speed_max_rad_s",
                          path=path)
    af = Airframe(
        name=tab["name"],
        mass_kg=tab["mass_kg"],
        inertia_kg_m2=np.asarray(tab["inertia_kg_m2"], dtype=float),
        rotor_xy_m=np.column_stack([arm * np.cos(azr), arm * np.sin(azr)]),
        rotor_yaw_sign=np.asarray(ys, dtype=float),
        kt=tab["thrust_coefficient_n_per_rad2_s2"],
        kq=tab["torque_coefficient_nm_per_rad2_s2"],
        motor_time_constant_s=tab["motor_time_constant_s"],
        rotor_speed_min_rad_s=wmin,
        rotor_speed_max_rad_s=wmax,
        drag_coefficient_kg_per_m=np.asarray(tab["drag_coefficient_kg_per_m"], dtype=float),
        rotor_radius_m=tab["rotor_radius_m"],
        figure_of_merit=tab["figure_of_merit"],
        air_density_kg_m3=tab["air_density_kg_m3"],
        motor_esc_efficiency=tab["motor_esc_efficiency"],
        avionics_power_w=tab["avionics_power_w"],
        gravity_m_s2=tab["gravity_m_s2"],
    )
    if af.n_rotors * af.kt * wmax**2 <= af.weight_n:
        raise ConfigError("rotors cannot lift the weight at full speed",
                          key="airframe.rotor_speed_max_rad_s", path=path)
    return af


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Load an airframe params file (TOML); default: the packaged hexacopter."""
    p = Path(path) if path is not None else default_airframe_path()
    return airframe_from_dict(read_toml(p), str(p))
