"""Motor bearing spalling: Paris-law spall growth, remaining useful life, motor margin, jam.

Physics (paper, "Motor Health" and "Motor Margin"; the bearing-prognosis literature it cites,
Zhang et al. 2009 and Qiu et al. 2020, grows a bearing spall by Paris' law):

- the spall (equivalent diameter ``a``, m) grows per bearing load cycle by
  ``da/dN = C (Delta K)^m`` with ``Delta K = Y Delta sigma sqrt(pi a)`` (MPa sqrt(m));
- the load cycles are the balls passing over the outer-race defect: ``dN/dt = BPFO`` =
  ``n_b / 2 (1 - d/D cos alpha) f_r``, with the shaft frequency ``f_r = omega / 2 pi`` from the
  rotor speed omega;
- the contact-stress range follows Hertzian point contact, ``Delta sigma = sigma_ref
  (F / F_ref)^(1/3)``, with F the rotor thrust the bearing carries;
- the motor seizes (jam fault, no thrust) when the spall reaches the threshold ``a_c``.

For a load held constant over a stretch, the law integrates in closed form (m != 2):
``a^(1 - m/2) = a0^(1 - m/2) - (m/2 - 1) C (Y Delta sigma sqrt(pi))^m N``. A load profile given
per second (the predicted load of the plan being flown) is piecewise constant, so
:func:`cycles_to_size` and :meth:`BearingSpallModel.time_of_event` chain that closed form piece by
piece (exact for that profile); :func:`integrate_spall_numerically` is an independent RK4 in N
for any Delta K (used by the tests to check the closed form).

The interface imitates ProgPy's ``PrognosticsModel``: ``inputs``, ``states``, ``outputs``,
``events``, ``default_parameters``, ``initialize``, ``next_state``, ``output``, ``event_state``
(1 healthy .. 0 at the threshold), ``threshold_met``, and a time-of-event prediction that returns
a distribution (:meth:`BearingSpallModel.predict_time_of_event`, samples under uncertainty in C).

Motor margin (paper Eq. 1, one fault type): ``MM = 1 - t_FlightTime / t_RUL``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from uascma.streams import stream


@dataclass(frozen=True)
class BearingParams:
    """Bearing and Paris-law constants (SI except the fracture-mechanics units named).

    Sources and reasons are in ``configs/faults.toml`` (``[motor]``).
    ``paris_c``: C in (m / cycle) / (MPa sqrt(m))^m; ``paris_m``: m (-); ``geometry_factor``: Y;
    ``stress_ref_mpa``: Delta sigma at ``load_ref_n``; ``n_balls``; ``ball_to_pitch_ratio``
    d/D; ``contact_angle_rad``; ``initial_spall_m``: size when the spall is detected (onset);
    ``threshold_spall_m``: size at which the motor jams; ``healthy_rul_s``: t_RUL of a healthy
    motor; ``paris_c_log_sigma``: standard deviation of ln C for the RUL distribution.
    """

    paris_c: float
    paris_m: float
    geometry_factor: float
    stress_ref_mpa: float
    load_ref_n: float
    n_balls: int
    ball_to_pitch_ratio: float
    contact_angle_rad: float
    initial_spall_m: float
    threshold_spall_m: float
    healthy_rul_s: float
    paris_c_log_sigma: float

    @property
    def cycles_per_revolution(self) -> float:
        """Ball passes over an outer-race defect per shaft revolution (BPFO / f_r)."""
        return 0.5 * self.n_balls * (1.0 - self.ball_to_pitch_ratio * math.cos(
            self.contact_angle_rad))


def load_cycle_rate_hz(params: BearingParams, rotor_speed_rad_s: np.ndarray | float
                       ) -> np.ndarray:
    """Bearing load cycles per second (BPFO, Hz) at rotor speed omega (rad/s)."""
    return params.cycles_per_revolution * np.abs(np.asarray(rotor_speed_rad_s)) / (2.0 * math.pi)


def stress_range_mpa(params: BearingParams, thrust_n: np.ndarray | float) -> np.ndarray:
    """Contact-stress range (MPa) under a rotor thrust (N): Hertz, proportional to F^(1/3)."""
    f = np.maximum(np.asarray(thrust_n, dtype=float), 0.0)
    return params.stress_ref_mpa * np.cbrt(f / params.load_ref_n)


def delta_k(params: BearingParams, spall_m: np.ndarray | float, stress_mpa: np.ndarray | float
            ) -> np.ndarray:
    """Stress-intensity range Delta K = Y Delta sigma sqrt(pi a) (MPa sqrt(m))."""
    return params.geometry_factor * np.asarray(stress_mpa) * np.sqrt(math.pi * np.asarray(spall_m))


def growth_rate_m_per_cycle(params: BearingParams, spall_m, stress_mpa) -> np.ndarray:
    """Paris' law da/dN = C (Delta K)^m (m per cycle)."""
    return params.paris_c * delta_k(params, spall_m, stress_mpa) ** params.paris_m


def spall_after_cycles(params: BearingParams, a0_m: np.ndarray | float, cycles: np.ndarray | float,
                       stress_mpa: np.ndarray | float, paris_c: np.ndarray | float | None = None
                       ) -> np.ndarray:
    """Closed-form spall size (m) after ``cycles`` at constant stress range (m != 2).

    ``inf`` once the size diverges (the closed form's blow-up: the spall has run away).
    """
    m = params.paris_m
    c = params.paris_c if paris_c is None else paris_c
    k = c * (params.geometry_factor * np.asarray(stress_mpa) * math.sqrt(math.pi)) ** m
    if abs(m - 2.0) < 1e-12:
        return np.asarray(a0_m) * np.exp(k * np.asarray(cycles))
    e = 1.0 - 0.5 * m
    base = np.asarray(a0_m, dtype=float) ** e + e * k * np.asarray(cycles)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(base > 0.0, np.abs(base) ** (1.0 / e), np.inf) if e < 0 else base ** (1 / e)
    return out


def cycles_to_size(params: BearingParams, a0_m, a1_m, stress_mpa, paris_c=None) -> np.ndarray:
    """Closed-form load cycles to grow a spall from ``a0_m`` to ``a1_m`` at constant stress."""
    m = params.paris_m
    c = params.paris_c if paris_c is None else paris_c
    k = c * (params.geometry_factor * np.asarray(stress_mpa) * math.sqrt(math.pi)) ** m
    if abs(m - 2.0) < 1e-12:
        return np.log(np.asarray(a1_m) / np.asarray(a0_m)) / k
    e = 1.0 - 0.5 * m
    with np.errstate(divide="ignore"):
        return (np.asarray(a1_m, dtype=float) ** e - np.asarray(a0_m, dtype=float) ** e) / (e * k)


def integrate_spall_numerically(params: BearingParams, a0_m: float, cycles: float,
                                stress_mpa: float | None = None, n_steps: int = 2000,
                                delta_k_fn=None) -> float:
    """Spall size after ``cycles`` by classical RK4 in N (independent of the closed form).

    ``delta_k_fn(a) -> Delta K`` overrides the default ``Y Delta sigma sqrt(pi a)`` (for example a
    constant Delta K, whose exact answer is linear growth).
    """
    if delta_k_fn is None:
        if stress_mpa is None:
            raise ValueError("integrate_spall_numerically needs stress_mpa or delta_k_fn")
        stress = stress_mpa

        def delta_k_fn(a: float) -> float:
            return float(delta_k(params, max(a, 0.0), stress))

    def rate(a: float) -> float:
        return params.paris_c * delta_k_fn(a) ** params.paris_m

    h = cycles / n_steps
    a = float(a0_m)
    for _ in range(n_steps):
        k1 = rate(a)
        k2 = rate(a + 0.5 * h * k1)
        k3 = rate(a + 0.5 * h * k2)
        k4 = rate(a + h * k3)
        a += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
    return a


def motor_margin(t_flight_s: float, t_rul_s: float) -> float:
    """MM = 1 - t_FlightTime / t_RUL (paper Eq. 1, one fault type); -inf when t_RUL <= 0."""
    if t_rul_s <= 0.0:
        return float("-inf")
    return 1.0 - t_flight_s / t_rul_s


@dataclass
class BearingSpallModel:
    """ProgPy-shaped prognostics model of one motor bearing with a spall.

    State ``x``: spall size (m). Input ``u``: (rotor speed rad/s, rotor thrust N). Output: spall
    size and area. Event ``jam``: the spall reaches the threshold.
    """

    params: BearingParams

    inputs = ("rotor_speed_rad_s", "rotor_thrust_n")
    states = ("spall_m",)
    outputs = ("spall_m", "spall_area_m2")
    events = ("jam",)

    @property
    def default_parameters(self) -> dict[str, float]:
        """The parameters as a name -> value mapping (ProgPy's ``default_parameters``)."""
        return {k: getattr(self.params, k) for k in self.params.__dataclass_fields__}

    def initialize(self) -> float:
        """The state at detection (spall onset): the initial spall size (m)."""
        return self.params.initial_spall_m

    def next_state(self, x: float, u: tuple[float, float], dt: float) -> float:
        """Spall size after ``dt`` s at constant input ``u`` (closed form over the step)."""
        if x >= self.params.threshold_spall_m:
            return x
        n = float(load_cycle_rate_hz(self.params, u[0])) * dt
        return float(spall_after_cycles(self.params, x, n, stress_range_mpa(self.params, u[1])))

    def output(self, x: float) -> tuple[float, float]:
        """(spall size m, spall area m^2 of a round spall of that diameter)."""
        return x, 0.25 * math.pi * x * x

    def event_state(self, x: float) -> dict[str, float]:
        """``{"jam": es}``: 1 at the initial size, 0 at the threshold, linear in the size."""
        p = self.params
        es = (p.threshold_spall_m - x) / (p.threshold_spall_m - p.initial_spall_m)
        return {"jam": float(min(1.0, max(0.0, es)))}

    def threshold_met(self, x: float) -> dict[str, bool]:
        """``{"jam": True}`` once the spall has reached the threshold."""
        return {"jam": bool(x >= self.params.threshold_spall_m)}

    def time_of_event(self, x: float, speed_rad_s: np.ndarray, thrust_n: np.ndarray,
                      dt_s: float = 1.0, horizon_s: float | None = None,
                      paris_c: float | None = None) -> float:
        """Time (s) until the jam under a predicted load (per ``dt_s``; the last value holds).

        Chains the closed form over the piecewise-constant profile and solves the crossing
        exactly inside its piece. 0 if the threshold is met; ``horizon_s`` (default the healthy
        RUL) if it is not reached within it.
        """
        return float(self._toe(np.array([x]), speed_rad_s, thrust_n,
                               dt_s, horizon_s, np.array([self.params.paris_c if paris_c is None
                                                          else paris_c]))[0])

    def predict_time_of_event(self, x: float, speed_rad_s: np.ndarray, thrust_n: np.ndarray,
                              dt_s: float = 1.0, n_samples: int = 100,
                              rng: np.random.Generator | None = None,
                              horizon_s: float | None = None) -> np.ndarray:
        """Samples (n_samples,) of the time of the jam (s) with ln C ~ N(ln C, sigma^2)."""
        rng = rng or stream(0, "bearing", "time-of-event")
        c = self.params.paris_c * np.exp(self.params.paris_c_log_sigma
                                         * rng.standard_normal(n_samples))
        return self._toe(np.full(n_samples, x), speed_rad_s, thrust_n, dt_s, horizon_s, c)

    def _toe(self, x: np.ndarray, speed, thrust, dt_s, horizon_s, c: np.ndarray) -> np.ndarray:
        # Paris' law separates: g(a) = int da / (C (Y sqrt(pi a))^m) = sum over the pieces of
        # sigma_i^m N_i. So the "damage" D(t) = sum_i sigma_i^m N_i is a cumulative sum over the
        # profile, the damage the spall still needs is a closed form in (a, a_c, C), and the
        # time of the event is where the cumulative sum crosses it (exact inside the piece).
        p = self.params
        horizon = p.healthy_rul_s if horizon_s is None else horizon_s
        speed = np.atleast_1d(np.asarray(speed, dtype=float))
        thrust = np.atleast_1d(np.asarray(thrust, dtype=float))
        m = p.paris_m
        rate = load_cycle_rate_hz(p, speed)  # cycles / s
        dmg_rate = (p.geometry_factor * stress_range_mpa(p, thrust) * math.sqrt(math.pi)) ** m \
            * rate  # (MPa sqrt(m))^m per s
        need = np.asarray(cycles_to_size(p, x, p.threshold_spall_m, 1.0 / (
            p.geometry_factor * math.sqrt(math.pi)), c), dtype=float)
        # cycles_to_size at unit Y sigma sqrt(pi) gives the damage sum still needed
        need = np.where(x >= p.threshold_spall_m, 0.0, np.maximum(need, 0.0))
        cum = np.concatenate([[0.0], np.cumsum(dmg_rate * dt_s)])
        k = np.searchsorted(cum, need, side="left")  # first node with cum >= need
        out = np.empty(need.shape)
        inside = k <= len(dmg_rate)
        kk = np.clip(k - 1, 0, len(dmg_rate) - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_in = kk * dt_s + (need - cum[kk]) / dmg_rate[kk]
            last = dmg_rate[-1]
            t_out = len(dmg_rate) * dt_s + (need - cum[-1]) / last if last > 0 else np.inf
        out[inside] = np.where(need[inside] <= 0.0, 0.0, t_in[inside])
        out[~inside] = np.broadcast_to(t_out, need.shape)[~inside]
        out = np.where(np.isfinite(out), out, horizon)
        return np.minimum(out, horizon)


@dataclass
class SpallFault:
    """A spall in one motor during a flight: onset, growth at the actual load, jam.

    ``rotor``: 0-based rotor index (users see ``rotor + 1``); ``onset_s``: time the spall appears
    (and is detected: the paper assumes the spall's occurrence fully observable).
    """

    rotor: int
    onset_s: float
    model: BearingSpallModel
    spall_m: float = 0.0
    jam_time_s: float | None = None
    active: bool = False

    def advance(self, t_s: float, dt_s: float, rotor_speed_rad_s: float, thrust_n: float
                ) -> bool:
        """Grow the spall over the step ending at ``t_s`` at the given load. True at the jam.

        Returns True exactly once, on the step the spall crosses the threshold.
        """
        if self.jam_time_s is not None:
            return False
        if not self.active:
            if t_s + 1e-9 < self.onset_s:
                return False
            self.active = True
            self.spall_m = self.model.initialize()
            return False
        self.spall_m = self.model.next_state(self.spall_m, (rotor_speed_rad_s, thrust_n), dt_s)
        if self.model.threshold_met(self.spall_m)["jam"]:
            self.jam_time_s = t_s
            return True
        return False

    def rul_s(self, speed_rad_s: np.ndarray, thrust_n: np.ndarray, dt_s: float = 1.0) -> float:
        """t_RUL (s) now: healthy RUL before the onset, 0 after the jam, else the prognosis."""
        if not self.active:
            return self.model.params.healthy_rul_s
        if self.jam_time_s is not None:
            return 0.0
        return self.model.time_of_event(self.spall_m, speed_rad_s, thrust_n, dt_s)


def with_overrides(params: BearingParams, **kw) -> BearingParams:
    """A copy of ``params`` with fields replaced."""
    return replace(params, **kw)
