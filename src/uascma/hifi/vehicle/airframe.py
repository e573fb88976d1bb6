"""Multirotor airframe: mass properties, rotor geometry, aerodynamics, and control allocation.

One params file per airframe (``configs/hexacopter.toml``), every number with its unit in the key.
The rotor count is the length of ``rotor_azimuth_deg``; nothing assumes four or six rotors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from uascma import validate
from uascma.configio import read_toml
from uascma.errors import ConfigError
from uascma.hifi.vehicle import kernels as K

_REQUIRED = {
    "name": str,
    "mass_kg": float,
    "inertia_kg_m2": list,
    "arm_length_m": float,
    "thrust_coefficient_n_per_rad2_s2": float,
    "torque_coefficient_nm_per_rad2_s2": float,
    "rotor_azimuth_deg": list,
    "rotor_yaw_sign": list,
    "motor_time_constant_s": float,
    "rotor_speed_min_rad_s": float,
    "rotor_speed_max_rad_s": float,
    "drag_coefficient_kg_per_m": list,
    "rotor_radius_m": float,
    "figure_of_merit": float,
    "air_density_kg_m3": float,
    "motor_esc_efficiency": float,
    "avionics_power_w": float,
    "gravity_m_s2": float,
}


def default_airframe_path() -> Path:
    """Path of the packaged hexacopter params file."""
    return Path(str(resources.files("uascma") / "configs" / "hexacopter.toml"))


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
        """The flat parameter vector ``vp`` of the kernels (layout ``_kernels.VP_*``)."""
        vp = np.zeros(K.VP_LEN)
        vp[K.VP_MASS] = self.mass_kg
        vp[K.VP_JX : K.VP_JZ + 1] = self.inertia_kg_m2
        vp[K.VP_KT] = self.kt
        vp[K.VP_KQ] = self.kq
        vp[K.VP_TAU_M] = self.motor_time_constant_s
        vp[K.VP_WMIN] = self.rotor_speed_min_rad_s
        vp[K.VP_WMAX] = self.rotor_speed_max_rad_s
        vp[K.VP_CDX : K.VP_CDZ + 1] = self.drag_coefficient_kg_per_m
        vp[K.VP_G] = self.gravity_m_s2
        vp[K.VP_KP] = self.power_coefficient
        vp[K.VP_ETA] = self.motor_esc_efficiency
        vp[K.VP_PAVI] = self.avionics_power_w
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


def _num(tab: dict[str, Any], key: str, path: str | None, lo: float, hi: float) -> float:
    return validate.number(tab[key], f"airframe.{key}", path=path, lo=lo, hi=hi)


def airframe_from_dict(data: dict[str, Any], path: str | None = None) -> Airframe:
    """Validate an ``[airframe]`` table and build the :class:`Airframe`; ConfigError if bad."""
    tab = data.get("airframe")
    if not isinstance(tab, dict):
        raise ConfigError("missing [airframe] table", key="airframe", path=path)
    for k in tab:
        if k not in _REQUIRED:
            raise ConfigError(f"unknown key {k!r}", key=f"airframe.{k}", path=path)
    for k in _REQUIRED:
        if k not in tab:
            raise ConfigError("missing key", key=f"airframe.{k}", path=path)
    az = tab["rotor_azimuth_deg"]
    ys = tab["rotor_yaw_sign"]
    if not isinstance(az, list) or not 3 <= len(az) <= 64:
        raise ConfigError("needs 3 to 64 rotors", key="airframe.rotor_azimuth_deg", path=path)
    for i, e in enumerate(az):
        validate.number(e, f"airframe.rotor_azimuth_deg[{i}]", path=path, lo=-360.0, hi=360.0)
    signs_ok = isinstance(ys, list) and all(s in (1, -1) for s in ys)
    if not signs_ok or len(ys) != len(az):
        raise ConfigError(
            f"must list +1 or -1 for each of the {len(az)} rotors", key="airframe.rotor_yaw_sign",
            path=path,
        )
    for key, ln in (("inertia_kg_m2", 3), ("drag_coefficient_kg_per_m", 3)):
        v = tab[key]
        if not isinstance(v, list) or len(v) != ln:
            raise ConfigError(f"must be {ln} non-negative numbers", key=f"airframe.{key}",
                              path=path)
        for i, e in enumerate(v):
            validate.number(e, f"airframe.{key}[{i}]", path=path, lo=0.0)
    if any(e <= 0 for e in tab["inertia_kg_m2"]):
        raise ConfigError("inertias must be positive", key="airframe.inertia_kg_m2", path=path)
    arm = _num(tab, "arm_length_m", path, 1e-3, 10.0)
    azr = np.radians(np.asarray(az, dtype=float))
    wmin = _num(tab, "rotor_speed_min_rad_s", path, 0.0, 1e4)
    wmax = _num(tab, "rotor_speed_max_rad_s", path, 1.0, 1e4)
    if wmax <= wmin:
        raise ConfigError("must exceed rotor_speed_min_rad_s", key="airframe.rotor_speed_max_rad_s",
                          path=path)
    af = Airframe(
        name=str(tab["name"]),
        mass_kg=_num(tab, "mass_kg", path, 1e-3, 1e3),
        inertia_kg_m2=np.asarray(tab["inertia_kg_m2"], dtype=float),
        rotor_xy_m=np.column_stack([arm * np.cos(azr), arm * np.sin(azr)]),
        rotor_yaw_sign=np.asarray(ys, dtype=float),
        kt=_num(tab, "thrust_coefficient_n_per_rad2_s2", path, 1e-12, 1.0),
        kq=_num(tab, "torque_coefficient_nm_per_rad2_s2", path, 1e-14, 1.0),
        motor_time_constant_s=_num(tab, "motor_time_constant_s", path, 1e-4, 5.0),
        rotor_speed_min_rad_s=wmin,
        rotor_speed_max_rad_s=wmax,
        drag_coefficient_kg_per_m=np.asarray(tab["drag_coefficient_kg_per_m"], dtype=float),
        rotor_radius_m=_num(tab, "rotor_radius_m", path, 1e-3, 10.0),
        figure_of_merit=_num(tab, "figure_of_merit", path, 0.05, 1.0),
        air_density_kg_m3=_num(tab, "air_density_kg_m3", path, 0.1, 2.0),
        motor_esc_efficiency=_num(tab, "motor_esc_efficiency", path, 0.05, 1.0),
        avionics_power_w=_num(tab, "avionics_power_w", path, 0.0, 1e4),
        gravity_m_s2=_num(tab, "gravity_m_s2", path, 0.1, 100.0),
    )
    if af.n_rotors * af.kt * wmax**2 <= af.weight_n:
        raise ConfigError("rotors cannot lift the weight at full speed",
                          key="airframe.rotor_speed_max_rad_s", path=path)
    return af


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Load an airframe params file (TOML); default: the packaged hexacopter."""
    p = Path(path) if path is not None else default_airframe_path()
    return airframe_from_dict(read_toml(p), str(p))
