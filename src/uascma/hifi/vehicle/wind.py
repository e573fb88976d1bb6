"""Wind: steady wind, Dryden turbulence (MIL-F-8785C low altitude), discrete 1-cosine gusts.

The whole field is drawn before the flight from the run's generator and sampled every
``dt_s`` (the turbulence bandwidth V/L is well under 1 rad/s at these altitudes, so 20 Hz with
linear interpolation in the hot loop loses nothing).

Dryden, MIL-F-8785C (and MIL-HDBK-1797) for altitudes below 1000 ft, h and L in ft:
L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4;
H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + L_u s / V),
H_v,w(s) = sigma sqrt(L / (pi V)) (1 + sqrt(3) L s / V) / (1 + L s / V)^2.
The filters are realised in state space and discretised exactly (matrix exponential for the
transition, Van Loan's method for the discrete noise covariance), so the statistics do not depend
on the time step. u is along the mean wind, v across it, w vertical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uascma.hifi.vehicle import kernels as _kernels

FT = 0.3048


@dataclass(frozen=True)
class WindParams:
    """Wind settings (SI units).

    ``speed_m_s`` steady wind speed (also W20, the 20 ft wind that sets the turbulence
    intensity); ``from_deg`` direction it blows from, clockwise from north; ``turbulence`` on/off;
    ``turbulence_altitude_m`` and ``turbulence_airspeed_m_s`` set the Dryden scale lengths and
    time constants; gusts arrive as a Poisson process of ``gust_rate_per_min`` with amplitude
    uniform in [0.5, 1] x ``gust_amplitude_m_s``, horizontal direction uniform, length
    ``gust_length_m`` (duration 2 L / V).
    """

    speed_m_s: float
    from_deg: float
    turbulence: bool
    turbulence_altitude_m: float
    turbulence_airspeed_m_s: float
    gust_rate_per_min: float
    gust_amplitude_m_s: float
    gust_length_m: float

    @property
    def mean_m_s(self) -> np.ndarray:
        """Steady wind velocity (3,) m/s in ENU."""
        a = math.radians(self.from_deg)
        return np.array([-self.speed_m_s * math.sin(a), -self.speed_m_s * math.cos(a), 0.0])


def dryden_sigmas_lengths(w20_m_s: float, h_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Dryden intensities (sigma_u, sigma_v, sigma_w) m/s and scale lengths (L_u, L_v, L_w) m.

    MIL-F-8785C low-altitude model; ``w20_m_s`` the wind at 20 ft, ``h_m`` the altitude.
    """
    h = max(h_m / FT, 10.0)
    f = 0.177 + 0.000823 * h
    lw = h
    luv = h / f**1.2
    sw = 0.1 * w20_m_s
    suv = sw / f**0.4
    return np.array([suv, suv, sw]), np.array([luv, luv, lw]) * FT


def _discretize(a: np.ndarray, b: np.ndarray, q: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of dx = A x dt + B dW (two-sided intensity q): (Phi, Qd) by Van Loan."""
    from scipy.linalg import expm  # here: a flight of a cached mission loads the filters

    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = q * (b @ b.T)
    m[n:, n:] = a.T
    e = expm(m * dt)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return phi, 0.5 * (qd + qd.T)


def dryden_filter(sigma: float, length_m: float, airspeed_m_s: float, order: int,
                  dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete Dryden filter: x' = Phi x + chol(Qd) n, output c . x (n ~ N(0, I)).

    ``order`` 1 for u, 2 for v and w. Returns (Phi, chol(Qd), c).
    """
    tc = length_m / airspeed_m_s
    phi, lq, _ = _state_filter(tc, order, dt_s)
    return phi, lq, _output_row(sigma, tc, order)


def _output_row(sigma: float, tc: float, order: int) -> np.ndarray:
    """The output row c of the Dryden filter of time constant ``tc`` s: the intensity enters
    only here."""
    if order == 1:
        return np.array([sigma * math.sqrt(2.0 * tc / math.pi) / tc])
    k = sigma * math.sqrt(tc / math.pi)
    return np.array([k / tc**2, k * math.sqrt(3.0) / tc])


def _state_filter(tc: float, order: int, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, chol(Qd), chol(P0)) of the Dryden state filter, P0 its stationary covariance; copies
    of the remembered arrays (:func:`state_filter`)."""
    phi, q_chol, p0_chol = state_filter(tc, order, dt_s)
    return phi.copy(), q_chol.copy(), p0_chol.copy()


#: the state filters computed or loaded in this process, by (time constant, order, step)
_FILTERS: dict[tuple[float, int, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def state_filter(tc: float, order: int, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Dryden state filter of time constant L/V ``tc``, ``order`` and step ``dt_s``:
    (Phi, chol(Qd), chol(P0)), remembered. It does not depend on the wind's intensity: the
    flights of a config (whatever their wind speed) share it, so a campaign worker discretises
    each axis once (two matrix exponentials and a Lyapunov solve were 6 % of a campaign flight's
    CPU), and :func:`uascma.hifi.mission_cache.cached_wind_filters` keeps them on disk with the
    mission (SciPy's import was a fifth of a one-flight process). The arrays are shared: do not
    write into them."""
    key = (float(tc), int(order), float(dt_s))
    if key not in _FILTERS:
        _FILTERS[key] = _compute_state_filter(*key)
    return _FILTERS[key]


def knows_state_filter(key: tuple[float, int, float]) -> bool:
    """Whether the state filter of ``key`` (:func:`state_filter_keys`) is in this process."""
    return key in _FILTERS


def remember_state_filters(filters: dict[tuple[float, int, float], tuple]) -> None:
    """Take state filters computed elsewhere (loaded from the mission cache) as this process's."""
    for (tc, order, dt_s), arrays in filters.items():
        phi, q_chol, p0_chol = (np.ascontiguousarray(a, dtype=float) for a in arrays)
        _FILTERS[(float(tc), int(order), float(dt_s))] = (phi, q_chol, p0_chol)


def state_filter_keys(params: WindParams, dt_s: float) -> list[tuple[float, int, float]]:
    """The (time constant, order, step) of the state filters :func:`generate_wind` uses for
    ``params`` (none without turbulence)."""
    if not (params.turbulence and params.speed_m_s > 0.0):
        return []
    _, ln = dryden_sigmas_lengths(params.speed_m_s, params.turbulence_altitude_m)
    va = max(params.turbulence_airspeed_m_s, 0.5)
    return [(float(ln[axis] / va), order, float(dt_s)) for axis, order in _AXES]


#: (axis, filter order) of the turbulence: u first order, v and w second
_AXES = ((0, 1), (1, 2), (2, 2))


def _compute_state_filter(tc: float, order: int, dt_s: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from scipy.linalg import solve_discrete_lyapunov

    if order == 1:
        a = np.array([[-1.0 / tc]])
        b = np.array([[1.0]])
    else:
        # H = K (1 + sqrt3 T s) / (1 + T s)^2 = (K/T^2)(1 + sqrt3 T s) / (s^2 + 2 s / T + 1/T^2)
        a = np.array([[0.0, 1.0], [-1.0 / tc**2, -2.0 / tc]])
        b = np.array([[0.0], [1.0]])
    # white noise of two-sided intensity pi gives the one-sided-PSD normalisation of MIL-F-8785C
    phi, qd = _discretize(a, b, math.pi, dt_s)
    n = qd.shape[0]
    lq = np.linalg.cholesky(qd + 1e-300 * np.eye(n))
    p0 = solve_discrete_lyapunov(phi, lq @ lq.T)  # start in the stationary distribution
    return phi, lq, np.linalg.cholesky(p0 + 1e-300 * np.eye(n))


def stationary_std(phi: np.ndarray, lq: np.ndarray, c: np.ndarray) -> float:
    """Stationary output standard deviation of a discrete filter (solves the Lyapunov equation)."""
    from scipy.linalg import solve_discrete_lyapunov

    p = solve_discrete_lyapunov(phi, lq @ lq.T)
    return float(math.sqrt(c @ p @ c))


def generate_wind(params: WindParams, duration_s: float, dt_s: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Wind velocity samples (K, 3) m/s in ENU every ``dt_s`` over ``duration_s`` (K = T/dt + 1)."""
    k = math.ceil(duration_s / dt_s) + 1
    out = np.tile(params.mean_m_s, (k, 1))
    if params.turbulence and params.speed_m_s > 0.0:
        sig, ln = dryden_sigmas_lengths(params.speed_m_s, params.turbulence_altitude_m)
        va = max(params.turbulence_airspeed_m_s, 0.5)
        turb = np.zeros((k, 3))
        for axis, order in _AXES:
            tc = ln[axis] / va
            phi, lq, l0 = _state_filter(tc, order, dt_s)
            c = _output_row(sig[axis], tc, order)
            nst = phi.shape[0]
            x = l0 @ rng.standard_normal(nst)  # start in the stationary distribution
            noise = rng.standard_normal((k, nst))
            y = np.empty(k)
            _kernels.linear_filter_run(phi, lq, c, x, noise, y)
            turb[:, axis] = y
        a = math.radians(params.from_deg)
        e_u = np.array([-math.sin(a), -math.cos(a)])  # along the mean wind
        e_v = np.array([-e_u[1], e_u[0]])
        out[:, 0] += turb[:, 0] * e_u[0] + turb[:, 1] * e_v[0]
        out[:, 1] += turb[:, 0] * e_u[1] + turb[:, 1] * e_v[1]
        out[:, 2] += turb[:, 2]
    if params.gust_rate_per_min > 0.0 and params.gust_amplitude_m_s > 0.0:
        t = np.arange(k) * dt_s
        n_g = rng.poisson(params.gust_rate_per_min * duration_s / 60.0)
        starts = rng.uniform(0.0, duration_s, n_g)
        amps = rng.uniform(0.5, 1.0, n_g) * params.gust_amplitude_m_s
        dirs = rng.uniform(0.0, 2 * math.pi, n_g)
        tg = 2.0 * params.gust_length_m / max(params.turbulence_airspeed_m_s, 0.5)
        for t0, am, d in zip(starts, amps, dirs, strict=True):
            m = (t >= t0) & (t <= t0 + tg)
            shape = 0.5 * am * (1.0 - np.cos(2.0 * math.pi * (t[m] - t0) / tg))
            out[m, 0] += shape * math.cos(d)
            out[m, 1] += shape * math.sin(d)
    return out
