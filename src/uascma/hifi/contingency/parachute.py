"""Terminate: motors off, parachute, a descent drifting with the wind to a touchdown point.

Paper, "Action Space Description", Terminate: "deployment of a parachute and cutting motor
power ... renders the UAS inoperable" and it "lands uncontrollably". Model (point mass, ENU):

    m dv/dt = -m g e_z - c_body * |v - w| (v - w) - k(t) |v - w| (v - w)

with ``w`` the wind, ``c_body`` the airframe's quadratic drag (per axis, kg/m, as in the flight
model) and the canopy's k = rho Cd A / 2 (A = pi D^2 / 4) once it is deployed,
``deployment_delay_s`` after the command (ejection plus filling time; before that the vehicle
falls with its body drag only). Integrated with RK4 at ``integration_step_s`` until the height
falls to the ground or the roof below (a :class:`HeightMap`); the crossing is interpolated
within the last step. The loop is compiled (:mod:`uascma.hifi.contingency.parachute_kernels`;
a Terminate in a campaign flight costs about a millisecond instead of 0.2 s in Python).

Under the canopy the vertical speed tends to the terminal velocity sqrt(2 m g / (rho Cd A))
(body drag adds its vertical coefficient to k), and the horizontal velocity relaxes to the wind
with time constant about v_t / g, so in steady wind the drift approaches wind x descent time.
Numbers and sources: ``[parachute]`` of ``configs/landing.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uascma.hifi.contingency import parachute_kernels as _kernels
from uascma.hifi.contingency.config import ParachuteSettings, default_landing_config
from uascma.hifi.records import Chute, Ground, Track
from uascma.hifi.vehicle import kernel_paths
from uascma.hifi.vehicle.airframe import Airframe
from uascma.hifi.vehicle.flight import HeightMap


def canopy_drag_kg_per_m(settings: ParachuteSettings, air_density_kg_m3: float) -> float:
    """k = rho Cd A / 2 (kg/m) of the deployed canopy."""
    area = math.pi * settings.canopy_diameter_m**2 / 4.0
    return 0.5 * air_density_kg_m3 * settings.canopy_drag_coefficient * area


def terminal_velocity_m_s(mass_kg: float, gravity_m_s2: float, air_density_kg_m3: float,
                          drag_coefficient: float, area_m2: float) -> float:
    """sqrt(2 m g / (rho Cd A)) (m/s)."""
    return math.sqrt(2.0 * mass_kg * gravity_m_s2
                     / (air_density_kg_m3 * drag_coefficient * area_m2))


@dataclass
class ParachuteDescent:
    """The descent: times (N,) s, positions (N, 3) m, velocities (N, 3) m/s, the touchdown point
    (3,) m, the descent time (s) and the touchdown velocity (3,) m/s."""

    t_s: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray
    touchdown_m: np.ndarray
    descent_time_s: float
    touchdown_velocity_m_s: np.ndarray

    @property
    def touchdown_speed_m_s(self) -> float:
        """|v| at touchdown (m/s)."""
        return float(np.linalg.norm(self.touchdown_velocity_m_s))


def touchdown_kinetic_energy_j(descent: ParachuteDescent, mass_kg: float) -> float:
    """m |v|^2 / 2 at touchdown (J)."""
    return 0.5 * mass_kg * descent.touchdown_speed_m_s**2


def parachute_descent(position_m: np.ndarray, velocity_m_s: np.ndarray, airframe: Airframe,
                      settings: ParachuteSettings | None = None, *,
                      wind_m_s: np.ndarray | None = None,
                      heightmap: HeightMap | None = None, include_body_drag: bool = True,
                      max_time_s: float = 1800.0,
                      compiled: bool | None = None) -> ParachuteDescent:
    """The parachute descent from the state at the Terminate command to the touchdown.

    ``wind_m_s``: the steady wind (3,) m/s; None is calm. ``heightmap``: the ground / roof
    heights below (None: flat ground at z = 0). The loop is
    :func:`uascma.hifi.contingency.parachute_kernels.descend`, compiled (``compiled=False``: the
    same source as plain Python, the reference the tests check it against; ``None``: the
    ``UASCMA_KERNELS`` switch).
    """
    st = settings or default_landing_config().parachute
    af = airframe
    kern = kernel_paths.twin(_kernels, compiled)
    c_body = (np.asarray(af.drag_coefficient_kg_per_m, dtype=float) if include_body_drag
              else np.zeros(3))
    wind = np.zeros(3) if wind_m_s is None else np.asarray(wind_m_s, dtype=float).reshape(3)
    hm = HeightMap.empty() if heightmap is None else heightmap
    dt = st.integration_step_s
    n_max = math.ceil(max_time_s / dt)
    ts = np.empty(n_max + 2)
    ps = np.empty((n_max + 2, 3))
    vs = np.empty((n_max + 2, 3))
    chute = Chute(c_body=c_body, k_chute=canopy_drag_kg_per_m(st, af.air_density_kg_m3),
                  mass=af.mass_kg, g=af.gravity_m_s2, delay_s=st.deployment_delay_s)
    ground = Ground(heights=np.ascontiguousarray(hm.heights_m, dtype=float), x0=float(hm.x0_m),
                    y0=float(hm.y0_m), res=float(hm.res_m))
    n = kern.descend(np.asarray(position_m, dtype=float).reshape(3).copy(),
                     np.asarray(velocity_m_s, dtype=float).reshape(3).copy(), wind, chute, dt,
                     n_max, ground, Track(ts=ts, ps=ps, vs=vs))
    if n < 0:
        raise RuntimeError(f"no touchdown within {max_time_s} s")
    return ParachuteDescent(ts[:n].copy(), ps[:n].copy(), vs[:n].copy(), ps[n - 1].copy(),
                            float(ts[n - 1]), vs[n - 1].copy())
