"""Rotor-failure detection: an Interacting Multiple Model filter over nominal + single-rotor-out.

Paper, "System Architecture": an IMM keeps a probability over seven regimes of the hexacopter,
the nominal dynamics and one regime per failed rotor; its maximum-a-posteriori (MAP) mode is the
diagnosis, and a failed-rotor diagnosis triggers the quadrotor reconfiguration of the GNC.

Model (one linear Kalman filter per mode, all modes advanced together as stacked arrays):

- state ``x`` (12): position p (3, m, ENU), velocity v (3, m/s), Euler angles
  eta = (roll, pitch, yaw) (3, rad, ZYX, body FLU to world ENU), body rates omega (3, rad/s);
- input ``u`` (n): the rotor thrusts (N) over the filter step, either their mean under the
  GNC's motor model (accumulated by the compiled loop: ``FlightSim.thrust_model_acc``, the
  default of :class:`uascma.hifi.diagnosis.faults.FaultMonitor`) or the thrusts commanded at the
  start of
  the step, held over it (``FlightSim.commanded_thrusts_n``); mode 0 uses all of them, mode k
  (k = 1..n) the same with rotor k producing nothing;
- discrete model at ``dt`` (default 0.05 s; PMPC_IMM uses 0.1 s, see docs/faults.md for why
  we run twice as fast), linearised about the measured
  attitude at the start of the step (a linear time-varying model, the same matrix F for every
  mode; only the input matrix differs): a = R e3 (1^T S_k u) / m - g e3 + a_drag,
  alpha = J^-1 B_tau S_k u, p' = p + dt v + dt^2/2 a, v' = v + dt a,
  eta' = eta + dt T(eta) omega + dt^2/2 T(eta) alpha, omega' = omega + dt alpha, with T the
  Euler-rate matrix and S_k = diag(1, .., 0 at k, .., 1). PMPC_IMM linearises about hover with
  yaw 0; linearising about the measured attitude keeps the model right in 9 m/s cruise at
  10-20 degrees of tilt.
- measurement ``z`` (9): position (GNSS), Euler angles (the attitude estimate of the autopilot's
  AHRS) and body rates (gyroscope), with the noise of :class:`SensorNoise`.

Mode-transition matrix (PMPC_IMM; docs/architecture.md, "What the paper leaves open"): nominal
stays nominal with 0.88 and goes to each failure with 0.03 (that row sums to 1.06 and is
normalised here); a failure mode stays with 0.97 and goes to each other failure with 0.005; every
row is normalised to sum to 1.

Users see rotors numbered 1..n; the arrays here index mode 0 = nominal, mode k = rotor k out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from uascma.hifi.diagnosis import imm_kernels as IK
from uascma.hifi.records import ImmFilter, ImmModel
from uascma.hifi.vehicle import kernel_paths

N_STATE = 12
N_MEAS = 9
#: indices of the measured components in the state: p, eta, omega
MEAS_INDEX = np.array([0, 1, 2, 6, 7, 8, 9, 10, 11])
_YAW_MEAS = 5  # yaw is the 6th measured component (angle wrap)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the simulated measurements, white, at the filter rate.

    Assumptions for a small-UAS autopilot (documented in docs/faults.md): GNSS position 0.3 m
    horizontal and 0.5 m vertical (a u-blox M8/M9 class receiver with SBAS gives 1-2 m CEP with
    slowly varying error; the white part at 10 Hz is a few decimetres); AHRS attitude 0.01 rad
    roll/pitch (0.6 deg) and 0.03 rad yaw (magnetometer-aided); gyroscope 0.005 rad/s (an
    ICM-20602 class MEMS gyro has 0.004 deg/s/sqrt(Hz), i.e. 7e-4 rad/s at 100 Hz bandwidth: the
    figure here is seven times that, to cover vibration).
    """

    position_xy_m: float
    position_z_m: float
    attitude_rp_rad: float
    attitude_yaw_rad: float
    gyro_rad_s: float

    def sigmas(self) -> np.ndarray:
        """The 9 measurement standard deviations in the order of ``z``."""
        return np.array([self.position_xy_m, self.position_xy_m, self.position_z_m,
                         self.attitude_rp_rad, self.attitude_rp_rad, self.attitude_yaw_rad,
                         self.gyro_rad_s, self.gyro_rad_s, self.gyro_rad_s])


@dataclass(frozen=True)
class ImmParams:
    """Filter settings (units in the names).

    ``rate_hz``: filter rate (PMPC_IMM: 0.1 s; 20 Hz here, docs/faults.md). Process noise:
    white accelerations ``accel_noise_m_s2`` (unmodelled drag and wind, about the drag of a
    5 m/s wind change) and ``angular_accel_noise_rad_s2`` (the commanded thrusts change within a
    step while the model holds the command of its start; motor lag of 35 ms).
    ``confirm_steps``: a jam is declared when the MAP mode is the same failure mode on this many
    consecutive steps (1 = the plain MAP rule).
    """

    rate_hz: float
    p_nominal_stay: float
    p_nominal_to_failure: float
    p_failure_stay: float
    p_failure_to_failure: float
    accel_noise_m_s2: float
    angular_accel_noise_rad_s2: float
    euler_noise_rad_s: float
    confirm_steps: int
    noise: SensorNoise

    @property
    def dt_s(self) -> float:
        """Filter step (s)."""
        return 1.0 / self.rate_hz


def mode_transition_matrix(n_rotors: int, params: ImmParams) -> np.ndarray:
    """The (n+1, n+1) Markov matrix between modes (0 nominal, k rotor k out), rows normalised."""
    p = params
    m = n_rotors + 1
    pi = np.full((m, m), p.p_failure_to_failure)
    pi[0, :] = p.p_nominal_to_failure
    pi[0, 0] = p.p_nominal_stay
    # a failed rotor does not come back; what the PMPC_IMM rows leave over goes to nominal
    pi[1:, 0] = max(1.0 - p.p_failure_stay - (n_rotors - 1) * p.p_failure_to_failure, 0.0)
    for k in range(1, m):
        pi[k, k] = p.p_failure_stay
    if np.any(pi < 0):
        raise ValueError("mode-transition probabilities must be >= 0")
    return pi / pi.sum(axis=1, keepdims=True)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) in rad from a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class RotorFailureModel:
    """The linear time-varying model of the modes for an airframe (see the module docstring).

    ``mass_kg``, ``inertia_kg_m2`` (3,), ``alloc`` (4, n): wrench = alloc @ f (thrust, tau_x,
    tau_y, tau_z), ``drag_kg_per_m`` (3,) body quadratic drag, ``gravity_m_s2``.
    """

    def __init__(self, mass_kg: float, inertia_kg_m2: np.ndarray, alloc: np.ndarray,
                 drag_kg_per_m: np.ndarray, gravity_m_s2: float, dt_s: float):
        self.mass_kg = float(mass_kg)
        self.inv_j = 1.0 / np.asarray(inertia_kg_m2, dtype=float)
        self.alloc = np.asarray(alloc, dtype=float)
        self.drag = np.asarray(drag_kg_per_m, dtype=float)
        self.g = float(gravity_m_s2)
        self.dt = float(dt_s)
        self.n_rotors = self.alloc.shape[1]
        self.n_modes = self.n_rotors + 1
        # mask (modes, n): 1 where the rotor works in that mode
        self.mask = np.ones((self.n_modes, self.n_rotors))
        for k in range(self.n_rotors):
            self.mask[k + 1, k] = 0.0

    @classmethod
    def from_airframe(cls, airframe, dt_s: float) -> RotorFailureModel:
        """The model of a :class:`uascma.hifi.vehicle.airframe.Airframe`."""
        return cls(airframe.mass_kg, airframe.inertia_kg_m2, airframe.allocation_matrix(),
                   airframe.drag_coefficient_kg_per_m, airframe.gravity_m_s2, dt_s)

    def matrices(self, euler: np.ndarray, v_air_m_s: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F (12, 12), the nominal input matrix G (12, n) and the constant term c (12,).

        Linearised about attitude ``euler`` (rad); the drag is evaluated at the air-relative
        velocity ``v_air_m_s`` (3, m/s, world) and enters as a known acceleration. Built by
        :func:`uascma.hifi.diagnosis.imm_kernels.model_matrices_kernel`, the code the filter
        cycle runs.
        """
        f = np.zeros((N_STATE, N_STATE))
        g = np.zeros((N_STATE, self.n_rotors))
        c = np.zeros(N_STATE)
        IK.model_matrices_kernel(np.asarray(euler, dtype=float),
                                 np.asarray(v_air_m_s, dtype=float), self.mass_kg, self.inv_j,
                                 np.ascontiguousarray(self.alloc), self.drag, self.g, self.dt,
                                 f, g, c)
        return f, g, c


class ImmWorkspace(NamedTuple):
    """The working arrays of an :class:`IMM` beside its state (:attr:`IMM.workspace`): the last
    measurement (9,), the allocation matrix, the linearised model's ``F``, ``G`` and ``c``, and
    the diagonals of ``R`` and ``Q``."""

    z_last: np.ndarray
    alloc: np.ndarray
    f: np.ndarray
    g: np.ndarray
    c: np.ndarray
    r_diag: np.ndarray
    q_diag: np.ndarray


class IMM:
    """The IMM over the modes of a :class:`RotorFailureModel`.

    Arrays: ``x`` (M, 12) per-mode means, ``p`` (M, 12, 12) covariances, ``mu`` (M,) mode
    probabilities, ``dstate`` the declaration rule's counters
    (:mod:`uascma.hifi.diagnosis.imm_kernels` ``DS_*``). :meth:`step` runs one interaction /
    prediction / update cycle: the compiled :func:`~uascma.hifi.diagnosis.imm_kernels.imm_cycle`,
    the same code the compiled flight loop runs on these arrays (``compiled=False``: the same
    source interpreted, :func:`uascma.hifi.vehicle.kernel_paths.interpreted_twin`; ``None``: the
    ``UASCMA_KERNELS`` switch).
    """

    def __init__(self, model: RotorFailureModel, params: ImmParams,
                 x0: np.ndarray | None = None, *, compiled: bool | None = None):
        self.model = model
        self._ik = kernel_paths.twin(IK, compiled)
        self.params = params
        pr = self.params
        m = model.n_modes
        self.pi = mode_transition_matrix(model.n_rotors, pr)
        self.r = np.diag(pr.noise.sigmas() ** 2)
        dt = model.dt
        q = np.zeros(N_STATE)
        # white-acceleration process noise, diagonal approximation of the discretised model
        q[0:3] = (0.5 * dt * dt * pr.accel_noise_m_s2) ** 2
        q[3:6] = (dt * pr.accel_noise_m_s2) ** 2
        q[6:9] = (0.5 * dt * dt * pr.angular_accel_noise_rad_s2) ** 2 + (
            dt * pr.euler_noise_rad_s) ** 2
        q[9:12] = (dt * pr.angular_accel_noise_rad_s2) ** 2
        self.q = np.diag(q)
        self.x = np.zeros((m, N_STATE)) if x0 is None else np.tile(x0, (m, 1)).astype(float)
        p0 = np.diag(np.concatenate([np.full(3, 1.0), np.full(3, 0.5), np.full(3, 0.05),
                                     np.full(3, 0.05)]) ** 2)
        self.p = np.tile(p0, (m, 1, 1))
        self.mu = np.zeros(m)
        self.mu[0] = 1.0
        self.log_likelihood = np.zeros(m)
        self.dstate = np.zeros(IK.DS_LEN, dtype=np.int64)
        self._z_last = np.zeros(N_MEAS)
        self._f = np.zeros((N_STATE, N_STATE))
        self._g = np.zeros((N_STATE, model.n_rotors))
        self._c = np.zeros(N_STATE)
        self._alloc = np.ascontiguousarray(model.alloc)
        self._q_diag = np.ascontiguousarray(np.diag(self.q))
        self._r_diag = np.ascontiguousarray(np.diag(self.r))

    @property
    def map_mode(self) -> int:
        """The MAP mode: 0 nominal, k rotor k (1..n) out."""
        return int(np.argmax(self.mu))

    @property
    def declared_mode(self) -> int:
        """0 while no failure is declared; k once rotor k is (latched)."""
        return int(self.dstate[IK.DS_DECLARED])

    @property
    def n_steps(self) -> int:
        """Filter cycles run."""
        return int(self.dstate[IK.DS_N_STEPS])

    @property
    def z_last(self) -> np.ndarray | None:
        """The last measurement (9), None before the first step."""
        return self._z_last.copy() if self.dstate[IK.DS_HAS_ZLAST] else None

    @z_last.setter
    def z_last(self, z: np.ndarray | None) -> None:
        if z is None:
            self.dstate[IK.DS_HAS_ZLAST] = 0
        else:
            self._z_last[:] = z
            self.dstate[IK.DS_HAS_ZLAST] = 1

    @property
    def estimate(self) -> np.ndarray:
        """The mode-probability-weighted state estimate (12,)."""
        return self.mu @ self.x

    @property
    def workspace(self) -> ImmWorkspace:
        """The filter's working arrays as :func:`~uascma.hifi.diagnosis.imm_kernels.imm_cycle`
        takes them (the compiled flight loop runs the same cycle on them); the IMM's own arrays,
        not copies."""
        return ImmWorkspace(self._z_last, self._alloc, self._f, self._g, self._c,
                            self._r_diag, self._q_diag)

    def step(self, u_n: np.ndarray, z: np.ndarray, wind_mean_m_s: np.ndarray | None = None
             ) -> int:
        """One filter cycle with the rotor thrusts ``u_n`` (n, N) over the step just ended
        (see the module docstring) and the measurement ``z`` (9) taken at its end. Returns the
        MAP mode.

        The model is linearised about the attitude measured at the start of the step (the
        previous ``z``; the combined estimate on the first step).
        """
        mdl = self.model
        wind = np.zeros(3) if wind_mean_m_s is None else np.asarray(wind_mean_m_s, dtype=float)
        filt = ImmFilter(x=self.x, p=self.p, mu=self.mu, pi=self.pi, mask=mdl.mask,
                         z_last=self._z_last, dstate=self.dstate, ll=self.log_likelihood,
                         confirm_steps=self.params.confirm_steps)
        model = ImmModel(wind=wind, mass=mdl.mass_kg, inv_j=mdl.inv_j, alloc=self._alloc,
                         drag=mdl.drag, grav=mdl.g, dt=mdl.dt, f=self._f, g=self._g, c=self._c,
                         r_diag=self._r_diag, q_diag=self._q_diag, meas_index=MEAS_INDEX)
        return int(self._ik.imm_cycle(filt, model, np.asarray(u_n, dtype=float),
                                      np.asarray(z, dtype=float)))


def measure(x: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """A noisy measurement z (9) of the vehicle state ``x`` (13 + n, the simulator's layout)."""
    z = np.empty(N_MEAS)
    z[0:3] = x[0:3]
    z[3:6] = quat_to_euler(x[6:10])
    z[6:9] = x[10:13]
    z += noise.sigmas() * rng.standard_normal(N_MEAS)
    z[_YAW_MEAS] = _wrap(z[_YAW_MEAS])
    return z


def initial_state(x: np.ndarray) -> np.ndarray:
    """The filter state (12) of a vehicle state ``x`` (13 + n) without noise."""
    s = np.empty(N_STATE)
    s[0:6] = x[0:6]
    s[6:9] = quat_to_euler(x[6:10])
    s[9:12] = x[10:13]
    return s
