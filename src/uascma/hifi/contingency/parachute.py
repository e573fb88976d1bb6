"""Terminate: motors off, parachute, a descent drifting with the wind to a touchdown point.

Paper, "Action Space Description", Terminate: "deployment of a parachute and cutting motor
power ... renders the UAS inoperable" and it "lands uncontrollably". Model (point mass, ENU):

    m dv/dt = -m g e_z - c_body * |v - w| (v - w) - k(t) |v - w| (v - w)

with ``w`` the wind, ``c_body`` the airframe's quadratic drag (per axis, kg/m, as in the flight
model) and the canopy's k = rho Cd A / 2 (A = pi D^2 / 4) once it is deployed,
``deployment_delay_s`` after the command (ejection plus filling time; before that the vehicle
falls with its body drag only). Integrated with RK4 at ``integration_step_s`` until the height
falls to the ground or the roof below (a :class:`HeightMap`); the crossing is interpolated
within the last step.

Under the canopy the vertical speed tends to the terminal velocity sqrt(2 m g / (rho Cd A))
(body drag adds its vertical coefficient to k), and the horizontal velocity relaxes to the wind
with time constant about v_t / g, so in steady wind the drift approaches wind x descent time.
Numbers and sources: ``[parachute]`` of ``configs/landing.toml``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uascma.hifi.contingency.config import ParachuteSettings, default_landing_config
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
                      wind_m_s: np.ndarray | Callable[[float, np.ndarray], np.ndarray]
                      | None = None,
                      heightmap: HeightMap | None = None, include_body_drag: bool = True,
                      max_time_s: float = 1800.0) -> ParachuteDescent:
    """The parachute descent from the state at the Terminate command to the touchdown.

    ``wind_m_s``: a constant (3,) m/s or a function ``(t_s, position_m) -> (3,)``; None is calm.
    ``heightmap``: the ground / roof heights below (None: flat ground at z = 0).
    """
    st = settings or default_landing_config().parachute
    af = airframe
    m = af.mass_kg
    g = af.gravity_m_s2
    k_chute = canopy_drag_kg_per_m(st, af.air_density_kg_m3)
    c_body = (np.asarray(af.drag_coefficient_kg_per_m, dtype=float) if include_body_drag
              else np.zeros(3))
    if wind_m_s is None:
        def wind(t, p):
            return np.zeros(3)
    elif callable(wind_m_s):
        wind = wind_m_s
    else:
        w_const = np.asarray(wind_m_s, dtype=float)

        def wind(t, p):
            return w_const

    def ground(p: np.ndarray) -> float:
        if heightmap is None:
            return 0.0
        return float(heightmap.height_at(np.array([p[0]]), np.array([p[1]]))[0])

    def accel(t: float, p: np.ndarray, v: np.ndarray, k: float) -> np.ndarray:
        rel = v - wind(t, p)
        sp = float(np.linalg.norm(rel))
        return np.array([0.0, 0.0, -g]) - (c_body + k) * sp * rel / m

    dt = st.integration_step_s
    p = np.asarray(position_m, dtype=float).copy()
    v = np.asarray(velocity_m_s, dtype=float).copy()
    ts, ps, vs = [0.0], [p.copy()], [v.copy()]
    n_max = math.ceil(max_time_s / dt)
    h0 = p[2] - ground(p)
    if h0 <= 0.0:
        return ParachuteDescent(np.array(ts), np.array(ps), np.array(vs), p.copy(), 0.0,
                                v.copy())
    for i in range(n_max):
        t = i * dt
        # RK4 on (p, v); the canopy's drag is on for the steps that start at or after the delay
        k = k_chute if t >= st.deployment_delay_s - 1e-9 else 0.0
        k1v = accel(t, p, v, k)
        k1p = v
        k2v = accel(t + dt / 2, p + dt / 2 * k1p, v + dt / 2 * k1v, k)
        k2p = v + dt / 2 * k1v
        k3v = accel(t + dt / 2, p + dt / 2 * k2p, v + dt / 2 * k2v, k)
        k3p = v + dt / 2 * k2v
        k4v = accel(t + dt, p + dt * k3p, v + dt * k3v, k)
        k4p = v + dt * k3v
        p_new = p + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        v_new = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        h_old = p[2] - ground(p)
        h_new = p_new[2] - ground(p_new)
        if h_new <= 0.0:
            fr = h_old / (h_old - h_new) if h_old > h_new else 1.0
            p_td = p + fr * (p_new - p)
            v_td = v + fr * (v_new - v)
            p_td[2] = ground(p_td)
            t_td = t + fr * dt
            ts.append(t_td)
            ps.append(p_td)
            vs.append(v_td)
            return ParachuteDescent(np.array(ts), np.array(ps), np.array(vs), p_td, t_td, v_td)
        p, v = p_new, v_new
        ts.append(t + dt)
        ps.append(p.copy())
        vs.append(v.copy())
    raise RuntimeError(f"no touchdown within {max_time_s} s")
