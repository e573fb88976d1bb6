"""The flight's own estimators, for the ``estimated`` observation mode (docs/observations.md).

Physics only (no decision model): each MDP epoch the fault monitor asks :class:`FlightEstimators`
for an :class:`EpochEstimate` of the quantities the abstraction thresholds, computed from noisy
measurements instead of the simulator's truth:

- **state of charge**: :class:`SocEKF`, an extended Kalman filter (Plett 2004, "Extended Kalman
  filtering for battery management systems of LiPB-based HEV battery packs", J. Power Sources
  134) over the simulator's own Thevenin cell model (:mod:`uascma.hifi.vehicle.battery`: OCV(s),
  R0(s), one RC pair), one equivalent pack for the identical packs in parallel. Input: the
  measured bus current (sensor noise ``current_noise_a``); measurement: the bus voltage (noise
  ``voltage_noise_v``); at the IMM rate. The filter knows the pack parameters (the battery's
  health is known to the CMA, paper) but not a sudden low-voltage event.
- **t_EOD and RM**: the simulator's EOD prediction (``kernels.predict_eod``) run from the
  *estimated* battery state under the plan's predicted load.
- **spall indicator**: :class:`SpallIndicator`, the amplitude of the bearing-defect vibration
  band over one epoch: defect amplitude proportional to the spall size plus Gaussian background
  (accelerometer noise over the band and the frame's own vibration); declared above the
  threshold that gives the configured false-alarm probability per epoch. A detection also
  estimates the spall size (amplitude / gain, at least the onset size).
- **t_RUL and MM**: the prognosis' RUL distribution (Paris-law samples with the scatter of ln C,
  :meth:`uascma.hifi.vehicle.motor.BearingSpallModel.predict_time_of_event`) from the
  *estimated* spall size; the ``rul_quantile`` quantile of the samples gives the estimated motor
  margin.
- **jam**: the IMM's declaration (its mode probability crossing the MAP threshold), as in the
  synthetic mode.

``sensor_quality`` q divides every noise level (sensor noise and the vibration background the
indicator sees): q = 2 halves them, q = 0.5 doubles them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.battery import reachability_margin
from uascma.hifi.vehicle.motor import BearingParams, BearingSpallModel, motor_margin

G0 = 9.80665  # m/s^2 per g
_STD_NORMAL = NormalDist()


@dataclass(frozen=True)
class SensorParams:
    """``[sensors]`` of the fault config: every number, with its source, is in
    ``configs/faults.toml`` (no defaults here; the packaged values:
    :func:`uascma.hifi.diagnosis.faults.default_fault_config`)."""

    current_noise_a: float
    voltage_noise_v: float
    accel_noise_density_ug_rthz: float
    vibration_band_hz: float
    vibration_background_m_s2: float
    defect_accel_m_s2_per_mm: float
    spall_false_alarm_rate: float
    soc_initial_sigma: float
    soc_model_sigma_per_s: float
    rul_samples: int
    rul_quantile: float
    sensor_quality: float

    @property
    def vibration_sigma_m_s2(self) -> float:
        """Standard deviation (m/s^2) of the defect-band amplitude over an epoch without a
        defect: accelerometer noise over the band and frame background, over the quality."""
        acc = self.accel_noise_density_ug_rthz * 1e-6 * G0 * math.sqrt(self.vibration_band_hz)
        return math.hypot(acc, self.vibration_background_m_s2) / self.sensor_quality


@dataclass(frozen=True)
class EpochEstimate:
    """What the estimators say at one epoch (SI units; margins as the paper defines them)."""

    soc: float
    soc_sigma: float
    t_eod_s: float
    reachability_margin: float
    vibration_m_s2: float
    spall_detected: bool
    spall_m: float
    t_rul_s: float
    motor_margin: float
    jam_declared: bool


class SocEKF:
    """Extended Kalman filter of the state of charge of ``n_packs`` identical Thevenin packs in
    parallel (kernel parameter rows ``bp``; the first row's parameters are the model).

    State ``x = [s, v_rc]`` (cell SoC, cell RC voltage); :meth:`step` propagates with the
    measured bus current over ``dt`` and updates on the measured bus voltage.
    """

    def __init__(self, bp: np.ndarray, soc0: float, sigma0: float, sensors: SensorParams):
        if bp[0, K.BP_MODEL] > 0.5:
            raise ValueError("the SoC estimator models Thevenin cells (the hifi default); this "
                             "battery uses the BatteryCircuit model")
        self.bp = np.asarray(bp, dtype=float)
        self.n_packs = self.bp.shape[0]
        self.x = np.array([soc0, 0.0])
        self.P = np.diag([sigma0**2, 1e-6])
        q = sensors.sensor_quality
        self.sigma_i = sensors.current_noise_a / q
        self.sigma_v = sensors.voltage_noise_v / q
        self.sigma_model = sensors.soc_model_sigma_per_s

    def _ocv_r0(self, s: float) -> tuple[float, float, float, float]:
        p = self.bp
        a, b = p[0, K.BP_OA], p[0, K.BP_OB]
        ocv = (-a * math.exp(-b * s) + p[0, K.BP_OC] + p[0, K.BP_OD] * s - p[0, K.BP_OE] * s * s
               + p[0, K.BP_OF] * s**3)
        docv = (a * b * math.exp(-b * s) + p[0, K.BP_OD] - 2.0 * p[0, K.BP_OE] * s
                + 3.0 * p[0, K.BP_OF] * s * s)
        r0 = p[0, K.BP_R0A] * math.exp(-p[0, K.BP_R0B] * s) + p[0, K.BP_R0C]
        dr0 = -p[0, K.BP_R0B] * p[0, K.BP_R0A] * math.exp(-p[0, K.BP_R0B] * s)
        return ocv, docv, r0, dr0

    def predict(self, current_a: float, dt_s: float) -> None:
        """Propagate over ``dt_s`` with the measured bus current (A)."""
        p = self.bp
        i = current_a / self.n_packs  # identical packs share the current
        si = self.sigma_i / self.n_packs
        q = p[0, K.BP_Q]
        tau = p[0, K.BP_R1] * p[0, K.BP_C1]
        e = math.exp(-dt_s / tau)
        b = np.array([-dt_s / q, p[0, K.BP_R1] * (1.0 - e)])
        self.x = np.array([self.x[0] + b[0] * i, e * self.x[1] + b[1] * i])
        a = np.diag([1.0, e])
        self.P = a @ self.P @ a.T + np.outer(b, b) * si * si + np.diag(
            [self.sigma_model**2 * dt_s, 0.0])

    def update(self, voltage_v: float, current_a: float) -> None:
        """Correct on the measured bus voltage (V) at the measured current (A)."""
        ns = self.bp[0, K.BP_NS]
        i = current_a / self.n_packs
        ocv, docv, r0, dr0 = self._ocv_r0(float(self.x[0]))
        v_pred = ns * (ocv - self.x[1] - r0 * i)
        h = np.array([ns * (docv - dr0 * i), -ns])
        # the current in the output equation is measured too: its noise adds to R
        r = self.sigma_v**2 + (ns * r0 * self.sigma_i / self.n_packs) ** 2
        s = float(h @ self.P @ h) + r
        k = self.P @ h / s
        self.x = self.x + k * (voltage_v - v_pred)
        ikh = np.eye(2) - np.outer(k, h)
        self.P = ikh @ self.P @ ikh.T + np.outer(k, k) * r  # Joseph form

    @property
    def soc(self) -> float:
        """Estimated cell state of charge."""
        return float(self.x[0])

    @property
    def soc_sigma(self) -> float:
        """Its standard deviation."""
        return math.sqrt(max(float(self.P[0, 0]), 0.0))

    def battery_state(self, template: np.ndarray) -> np.ndarray:
        """A kernel battery state (``bs``, shape of ``template``) at the estimate: every pack at
        the estimated SoC and RC voltage."""
        bs = np.zeros_like(template)
        bs[:, 0] = (self.bp[:, K.BP_SOC0] - self.soc) * self.bp[:, K.BP_Q]
        bs[:, 1] = self.x[1]
        return bs


class SpallIndicator:
    """Bearing-defect vibration indicator (see the module docstring)."""

    def __init__(self, sensors: SensorParams, bearing: BearingParams):
        self.sigma = sensors.vibration_sigma_m_s2
        self.gain = sensors.defect_accel_m_s2_per_mm * 1e3  # m/s^2 per m of spall
        # the standard normal's inverse survival function: the stdlib's inverse CDF (Wichura's
        # AS 241, full double precision) keeps the flight's import free of scipy.stats (0.5 s)
        self.threshold = self.sigma * -_STD_NORMAL.inv_cdf(sensors.spall_false_alarm_rate)
        self.a0 = bearing.initial_spall_m

    def detection_probability(self, spall_m: float) -> float:
        """P(detection in one epoch) at spall size ``spall_m`` (the indicator's closed form)."""
        z = (self.threshold - self.gain * spall_m) / self.sigma
        return 0.5 * math.erfc(z / math.sqrt(2.0))  # the standard normal's survival function

    def read(self, spall_m: float, rng: np.random.Generator) -> tuple[float, bool, float]:
        """One epoch: (amplitude m/s^2, detected, estimated spall size m or 0)."""
        amp = self.gain * spall_m + self.sigma * float(rng.standard_normal())
        if amp <= self.threshold:
            return amp, False, 0.0
        return amp, True, max(amp / self.gain, self.a0)


class FlightEstimators:
    """The estimators of one flight (see the module docstring); ``rng`` is the flight's own
    estimator stream (sensor noise of the battery, vibration, RUL samples)."""

    def __init__(self, sensors: SensorParams, bearing: BearingParams, rng: np.random.Generator):
        self.sensors = sensors
        self.bearing = bearing
        self.rng = rng
        self.spall_indicator = SpallIndicator(sensors, bearing)
        self.rul_model = BearingSpallModel(bearing)
        self.ekf: SocEKF | None = None

    def start(self, battery) -> None:
        """Initialise the SoC filter from the pack's initial SoC with its configured spread."""
        s0 = float(np.mean(battery.params[:, K.BP_SOC0]))
        sig = self.sensors.soc_initial_sigma
        guess = min(s0 + sig * float(self.rng.standard_normal()), 1.0)
        self.ekf = SocEKF(battery.params, guess, sig, self.sensors)

    def step(self, battery, dt_s: float) -> None:
        """One filter step (the IMM rate): measure the bus current and voltage with noise."""
        if self.ekf is None:
            self.start(battery)
        ekf = self.ekf
        assert ekf is not None
        i_m = float(battery.out[K.BO_I]) + ekf.sigma_i * float(self.rng.standard_normal())
        v_m = float(battery.out[K.BO_V]) + ekf.sigma_v * float(self.rng.standard_normal())
        ekf.predict(i_m, dt_s)
        ekf.update(v_m, i_m)

    def epoch(self, *, battery, kernels, load_w: np.ndarray, eod_step_s: float,
              eod_horizon_s: float, t_remaining_s: float, spall_m: float,
              rotor_speed_rad_s: np.ndarray, rotor_thrust_n: np.ndarray,
              jam_declared: bool) -> EpochEstimate:
        """The epoch's estimates; ``spall_m`` is the true spall size (0 without one), which
        only drives the vibration signal; the rotor load is the plan's predicted one."""
        if self.ekf is None:
            self.start(battery)
        ekf = self.ekf
        assert ekf is not None
        bs = ekf.battery_state(battery.state)
        t_eod = float(kernels.predict_eod(battery.params, bs, np.ascontiguousarray(
            load_w, dtype=float), 1.0, float(eod_step_s), float(eod_horizon_s)))
        rm = reachability_margin(t_remaining_s, t_eod)
        amp, det, a_est = self.spall_indicator.read(spall_m, self.rng)
        if jam_declared:
            t_rul = 0.0
        elif det:
            samples = self.rul_model.predict_time_of_event(
                a_est, rotor_speed_rad_s, rotor_thrust_n, 1.0, self.sensors.rul_samples,
                self.rng)
            t_rul = float(np.quantile(samples, self.sensors.rul_quantile))
        else:
            t_rul = self.bearing.healthy_rul_s
        mm = motor_margin(t_remaining_s, t_rul)
        return EpochEstimate(ekf.soc, ekf.soc_sigma, t_eod, rm, amp, det, a_est, t_rul, mm,
                             jam_declared)


__all__ = ["EpochEstimate", "FlightEstimators", "SensorParams", "SocEKF", "SpallIndicator"]
