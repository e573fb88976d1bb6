"""The statistical tests the claims ledger decides on: pure functions of counts and arrays.

Every policy of a campaign flies the same seeds, so run ``r`` of every cell shares its scenario
(common random numbers): two policies' outcomes are *paired* by run index, and a cell's outcomes
are correlated with the other P_o and battery cells' through the run index. The paired tests
(:func:`tost_paired_rates`, :func:`difference_paired_rates`, the ``*_paired_means``) use that
pairing; :func:`trend` treats the run index as a cluster. The independent-sample tests are for
samples that share no seeds.

Results are frozen dataclasses with ``as_dict()`` (JSON-ready; infinities as ``"inf"``/``"-inf"``).
Impossible input (negative counts, no runs, mismatched lengths, a level outside (0, 1)) raises
``ValueError`` naming the argument.

The TOST equivalence tests decide, give the p-value, and report ``interval`` from one normal (for
means: t) approximation, so that ``equivalent`` holds exactly when the ``1 - 2 alpha`` interval
lies inside ``(-margin, margin)``, exactly when ``p_value < alpha``; ``power`` and
``runs_needed`` are this same test's, under the same approximation, at a true difference of 0.
For rates, Newcombe's score interval at ``1 - 2 alpha`` is reported beside it (``score_interval``).

Multiple comparisons, the ledger's policy: a claim that needs *every* part to hold (an
intersection) is an intersection-union test: each part at level ``alpha``, no adjustment (the
claim holds only if every part's null is rejected, and that is a level-``alpha`` test of the
claim). A claim that needs *any* part (a union) adjusts its parts' p-values by :func:`holm`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from scipy import stats as sps

from uascma.metrics import wilson_interval

#: ``z_{0.975}``, the two-sided 95 % normal quantile
Z975 = float(sps.norm.ppf(0.975))


def z_quantile(p: float) -> float:
    """The standard normal quantile ``z_p``."""
    return float(sps.norm.ppf(p))


def _plain(v: Any) -> Any:
    if isinstance(v, bool | None | str):
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else ("inf" if f > 0 else "-inf" if f < 0 else "nan")
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    return v


class _Result:
    #: the results are dataclasses (declared for :func:`dataclasses.fields`)
    __dataclass_fields__: ClassVar[dict[str, Any]]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: plain ints, floats and lists; infinities as ``"inf"``/``"-inf"``."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


# -- argument checks (each names the argument it rejects) ----------------------------------------

def _count(name: str, v: Any, least: int = 0) -> int:
    if (isinstance(v, bool) or not isinstance(v, int | np.integer | float | np.floating)
            or not float(v).is_integer() or v < least):
        raise ValueError(f"{name} must be an integer count >= {least}, not {v!r}")
    return int(v)


def _number(name: str, v: Any, low: float = -math.inf, high: float = math.inf,
            open_low: bool = False) -> float:
    """A finite real in ``[low, high)`` (``(low, high)`` when ``open_low``)."""
    ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
    if not (ok and math.isfinite(v) and (low < v if open_low else low <= v) and v < high):
        bounds = f" in {'(' if open_low else '['}{low}, {high})" if low > -math.inf else ""
        raise ValueError(f"{name} must be a finite number{bounds}, not {v!r}")
    return float(v)


def _prob(name: str, v: Any, high: float = 1.0) -> float:
    return _number(name, v, 0.0, high, open_low=True)


def _margin(v: Any) -> float:
    return _number("margin", v, 0.0)


def _array(name: str, a: Any, min_len: int = 1, binary: bool = False) -> np.ndarray:
    try:
        x = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if x.ndim != 1 or len(x) < min_len or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be a 1-D array of at least {min_len} finite values")
    if binary and not np.all((x == 0) | (x == 1)):
        raise ValueError(f"{name} must hold 0/1 values only")
    return x.astype(np.int64) if binary else x


def _same_length(**arrays: np.ndarray) -> None:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"mismatched lengths: {lengths}")


_z = z_quantile


def _ratio(num: float, se: float) -> float:
    """``num / se``, with ``se = 0`` read as its limit (``0/0`` as 0: the boundary itself)."""
    if se > 0:
        return num / se
    return math.copysign(math.inf, num) if num != 0 else 0.0


# -- paired binary outcomes ----------------------------------------------------------------------

@dataclass(frozen=True)
class PairedCounts(_Result):
    """The 2x2 table of two policies' binary outcomes on the same runs (``a`` first, ``b``
    second): ``n10`` runs where ``a`` succeeded and ``b`` did not, and so on."""

    n11: int
    n10: int
    n01: int
    n00: int

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _count(f.name, getattr(self, f.name)))
        if self.n == 0:
            raise ValueError("PairedCounts needs at least one run (n11+n10+n01+n00 > 0)")

    @property
    def n(self) -> int:
        return self.n11 + self.n10 + self.n01 + self.n00

    @classmethod
    def from_outcomes(cls, a: Any, b: Any) -> PairedCounts:
        """The table of two 0/1 arrays indexed by run."""
        x, y = _array("a", a, binary=True), _array("b", b, binary=True)
        _same_length(a=x, b=y)
        return cls(int(np.sum(x & y)), int(np.sum(x & (1 - y))), int(np.sum((1 - x) & y)),
                   int(np.sum((1 - x) & (1 - y))))


def mcnemar_exact(p: PairedCounts) -> float:
    """Two-sided exact McNemar p-value: the binomial test of ``n10`` among the ``n10 + n01``
    discordant runs against 1/2 (1 when no run is discordant)."""
    m = p.n10 + p.n01
    return 1.0 if m == 0 else float(sps.binomtest(p.n10, m, 0.5).pvalue)


def paired_difference_interval(p: PairedCounts, level: float = 0.95) -> tuple[float, float, float]:
    """``(d, low, high)``: ``d = (n10 - n01)/n``, the difference of ``a``'s and ``b``'s rates,
    with Newcombe's hybrid score interval for paired data (Newcombe 1998, Stat. Med. 17:2635,
    method 10).

    With the rates ``p1 = (n11+n10)/n``, ``p2 = (n11+n01)/n`` and their Wilson intervals
    ``(l1, u1)``, ``(l2, u2)`` at this level::

        low  = d - sqrt((p1-l1)^2 - 2 phi (p1-l1)(u2-p2) + (u2-p2)^2)
        high = d + sqrt((p2-l2)^2 - 2 phi (p2-l2)(u1-p1) + (u1-p1)^2)

    where ``phi`` is the continuity-corrected correlation of the method: ``A`` the product of
    the four margins, ``B = n11 n00 - n10 n01``, ``C = B - n/2`` if ``B > n/2``, 0 if
    ``0 <= B <= n/2``, ``B`` if ``B < 0``; ``phi = C / sqrt(A)``, and 0 when ``A = 0``.
    """
    level = _prob("level", level)
    n, z = p.n, _z(0.5 + level / 2)
    k1, k2 = p.n11 + p.n10, p.n11 + p.n01
    r1, r2 = wilson_interval(k1, n, z), wilson_interval(k2, n, z)
    p1, p2 = k1 / n, k2 / n
    margins = k1 * (n - k1) * k2 * (n - k2)
    b = p.n11 * p.n00 - p.n10 * p.n01
    c = b - n / 2 if b > n / 2 else (0.0 if b >= 0 else float(b))
    phi = c / math.sqrt(margins) if margins > 0 else 0.0
    e1, f2 = p1 - r1.low, r2.high - p2
    e2, f1 = p2 - r2.low, r1.high - p1
    d = p1 - p2
    low = d - math.sqrt(max(0.0, e1 * e1 - 2 * phi * e1 * f2 + f2 * f2))
    high = d + math.sqrt(max(0.0, e2 * e2 - 2 * phi * e2 * f1 + f1 * f1))
    return d, max(-1.0, low), min(1.0, high)


def independent_difference_interval(k1: int, n1: int, k2: int, n2: int,
                                    level: float = 0.95) -> tuple[float, float, float]:
    """``(d, low, high)``: ``d = k1/n1 - k2/n2`` with Newcombe's hybrid score interval for
    independent samples (Newcombe 1998, Stat. Med. 17:873, method 10): from the two Wilson
    intervals, ``low = d - sqrt((p1-l1)^2 + (u2-p2)^2)``, ``high = d + sqrt((u1-p1)^2 +
    (p2-l2)^2)``."""
    k1, n1, k2, n2 = _rates(k1, n1, k2, n2)
    z = _z(0.5 + _prob("level", level) / 2)
    r1, r2 = wilson_interval(k1, n1, z), wilson_interval(k2, n2, z)
    d = r1.rate - r2.rate
    low = d - math.hypot(r1.rate - r1.low, r2.high - r2.rate)
    high = d + math.hypot(r1.high - r1.rate, r2.rate - r2.low)
    return d, max(-1.0, low), min(1.0, high)


def _rates(k1: Any, n1: Any, k2: Any, n2: Any) -> tuple[int, int, int, int]:
    k1, n1, k2, n2 = _count("k1", k1), _count("n1", n1, 1), _count("k2", k2), _count("n2", n2, 1)
    for k, n, name in ((k1, n1, "k1"), (k2, n2, "k2")):
        if k > n:
            raise ValueError(f"{name} = {k} exceeds its number of runs {n}")
    return k1, n1, k2, n2


def _bernoulli_var(k: int, n: int) -> float:
    """``p(1-p)`` of a rate, with ``p = (k + 1/2)/(n + 1)`` when ``k`` is 0 or ``n`` (so that a
    rate observed at 0 or 1 still has a variance)."""
    p = (k + 0.5) / (n + 1) if k in (0, n) else k / n
    return p * (1 - p)


def _runs(var_run: float, zsum: float, effect: float, min_runs: int) -> int | None:
    """``ceil(var_run zsum^2 / effect^2)``, at least ``min_runs``: the runs for a normal test
    to see ``effect``; ``None`` when no finite number would (``effect <= 0``, or overflow)."""
    if effect <= 0:
        return None
    need = (math.sqrt(var_run) * zsum / effect) ** 2
    return max(min_runs, math.ceil(need)) if math.isfinite(need) else None


# -- equivalence: two one-sided tests ------------------------------------------------------------

@dataclass(frozen=True)
class Equivalence(_Result):
    """A TOST equivalence test of ``|difference| < margin`` (see the module's docstring).

    ``interval`` is the ``1 - 2 alpha`` interval the decision uses; ``equivalent``: both
    one-sided nulls rejected at ``alpha`` (``p_value``, the larger one-sided p-value, below
    ``alpha``); ``different``: the ``1 - alpha`` two-sided interval lies entirely outside
    ``[-margin, margin]``. ``power``: the chance of ``equivalent`` at this ``n`` if the true
    difference is 0, with the observed variance; ``runs_needed``: runs per cell for
    ``power_target`` (``None`` when no finite number would do, or for exact values).
    """

    difference: float
    interval: tuple[float, float]
    margin: float
    p_value: float
    equivalent: bool
    different: bool
    power: float
    runs_needed: int | None
    n: int | None
    alpha: float
    test: str
    score_interval: tuple[float, float] | None = None


def _tost(test: str, d: float, se: float, margin: float, alpha: float, power_target: float,
          se0: float, var_run: float, n: int, *, df: float | None = None, min_runs: int = 1,
          clip: float = math.inf, score: tuple[float, float] | None = None) -> Equivalence:
    """The TOST of ``d`` with standard error ``se`` (t with ``df`` degrees of freedom, else
    normal). ``se0``: the standard error at this size if the true difference is 0, for the power
    ``max(0, 2 Phi(margin/se0 - z_{1-alpha}) - 1)``; ``var_run``: the per-run variance, for the
    runs needed, ``ceil(var_run (z_{1-alpha} + z_{(1+target)/2})^2 / margin^2)``."""
    margin = _margin(margin)
    alpha = _prob("alpha", alpha, 0.5)
    power_target = _prob("power_target", power_target)
    dist = sps.norm if df is None else sps.t(df)
    p_low = float(dist.sf(_ratio(d + margin, se)))   # H0: d <= -margin
    p_high = float(dist.cdf(_ratio(d - margin, se)))  # H0: d >= +margin
    q1, q2 = float(dist.ppf(1 - alpha)), float(dist.ppf(1 - alpha / 2))
    lo1, hi1 = max(-clip, d - q1 * se), min(clip, d + q1 * se)
    lo2, hi2 = max(-clip, d - q2 * se), min(clip, d + q2 * se)
    p_value = max(p_low, p_high)
    za, zb = _z(1 - alpha), _z(0.5 + power_target / 2)
    power = max(0.0, 2 * float(sps.norm.cdf(_ratio(margin, se0) - za)) - 1)
    runs = _runs(var_run, za + zb, margin, min_runs)
    return Equivalence(d, (lo1, hi1), margin, p_value, p_value < alpha,
                       lo2 > margin or hi2 < -margin, power, runs, n, alpha, test, score)


def tost_paired_rates(p: PairedCounts, margin: float, alpha: float = 0.05,
                      power_target: float = 0.8) -> Equivalence:
    """TOST of the paired difference of two rates, ``d = (n10 - n01)/n``.

    Normal approximation with ``var(d) = (pd - d'^2)/n``, where half a pseudo-pair is added to
    each discordant cell: ``pd = (n10 + n01 + 1)/(n + 1)``, ``d' = (n10 - n01)/(n + 1)`` (so
    the variance is positive even with no discordant runs). The power and runs needed take the
    per-run variance ``pd`` (that of a paired difference whose mean is 0).
    """
    n = p.n
    pd = (p.n10 + p.n01 + 1) / (n + 1)
    dd = (p.n10 - p.n01) / (n + 1)
    _, slo, shi = paired_difference_interval(p, 1 - 2 * _prob("alpha", alpha, 0.5))
    return _tost("TOST paired rates", (p.n10 - p.n01) / n, math.sqrt((pd - dd * dd) / n), margin,
                 alpha, power_target, math.sqrt(pd / n), pd, n, clip=1.0, score=(slo, shi))


def tost_independent_rates(k1: int, n1: int, k2: int, n2: int, margin: float,
                           alpha: float = 0.05, power_target: float = 0.8) -> Equivalence:
    """TOST of ``k1/n1 - k2/n2`` for independent samples: normal approximation with
    ``var = v1/n1 + v2/n2``, ``v = p(1-p)`` (+1/2 adjusted at 0 and 1: :func:`_bernoulli_var`),
    also for the power; ``runs_needed`` assumes equal runs per cell (per-run variance
    ``v1 + v2``). ``n`` is ``min(n1, n2)``."""
    k1, n1, k2, n2 = _rates(k1, n1, k2, n2)
    v1, v2 = _bernoulli_var(k1, n1), _bernoulli_var(k2, n2)
    _, slo, shi = independent_difference_interval(k1, n1, k2, n2,
                                                  1 - 2 * _prob("alpha", alpha, 0.5))
    se = math.sqrt(v1 / n1 + v2 / n2)
    return _tost("TOST independent rates", k1 / n1 - k2 / n2, se, margin, alpha, power_target,
                 se, v1 + v2, min(n1, n2), clip=1.0, score=(slo, shi))


def tost_paired_means(diffs: Any, margin: float, alpha: float = 0.05,
                      power_target: float = 0.8) -> Equivalence:
    """TOST of the mean of paired differences (e.g. of rewards on the same runs): one-sample t
    tests with ``n - 1`` degrees of freedom. Power and runs needed by the normal approximation
    with the observed standard deviation."""
    x = _array("diffs", diffs, 2)
    sd, n = float(np.std(x, ddof=1)), len(x)
    se = sd / math.sqrt(n)
    return _tost("TOST paired means", float(np.mean(x)), se, margin, alpha, power_target, se,
                 sd * sd, n, df=n - 1, min_runs=2)


def _welch(sd_a: float, n_a: int, sd_b: float, n_b: int) -> tuple[float, float | None]:
    """Welch's standard error and Welch–Satterthwaite degrees of freedom (``None`` if se = 0)."""
    va, vb = sd_a * sd_a / n_a, sd_b * sd_b / n_b
    if va + vb == 0:
        return 0.0, None
    return math.sqrt(va + vb), (va + vb) ** 2 / (va * va / (n_a - 1) + vb * vb / (n_b - 1))


def _two_samples(mean_a: float, sd_a: float, n_a: int, mean_b: float, sd_b: float,
                 n_b: int) -> tuple[float, float, int, float, float, int]:
    return (_number("mean_a", mean_a), _number("sd_a", sd_a, 0.0), _count("n_a", n_a, 2),
            _number("mean_b", mean_b), _number("sd_b", sd_b, 0.0), _count("n_b", n_b, 2))


def tost_means(mean_a: float, sd_a: float, n_a: int, mean_b: float, sd_b: float, n_b: int,
               margin: float, alpha: float = 0.05, power_target: float = 0.8) -> Equivalence:
    """TOST of ``mean_a - mean_b`` for independent samples (Welch's t, Welch–Satterthwaite
    df). Power and runs needed (equal runs per cell, per-run variance ``sd_a^2 + sd_b^2``) by
    the normal approximation. ``n`` is ``min(n_a, n_b)``."""
    mean_a, sd_a, n_a, mean_b, sd_b, n_b = _two_samples(mean_a, sd_a, n_a, mean_b, sd_b, n_b)
    se, df = _welch(sd_a, n_a, sd_b, n_b)
    return _tost("TOST means (Welch)", mean_a - mean_b, se, margin, alpha, power_target, se,
                 sd_a * sd_a + sd_b * sd_b, min(n_a, n_b), df=df, min_runs=2)


def tost_exact(value_a: float, value_b: float, margin: float, alpha: float = 0.05) -> Equivalence:
    """Equivalence of two exact values (no sampling error, ``n = None``): equivalent iff
    ``|a - b| <= margin``, different otherwise; power 1, ``runs_needed`` None (runs play no
    part)."""
    d = _number("value_a", value_a) - _number("value_b", value_b)
    margin = _margin(margin)
    eq = abs(d) <= margin
    return Equivalence(d, (d, d), margin, 0.0 if eq else 1.0, eq, not eq, 1.0, None, None,
                       _prob("alpha", alpha, 0.5), "exact")
def tost_normal(difference: float, se: float, n: int, margin: float, alpha: float = 0.05,
                power_target: float = 0.8) -> Equivalence:
    """TOST of a difference with a known standard error (normal): for an exact value against a
    sampled one, whose standard error alone is the difference's. Per-run variance for the runs
    needed: ``n se^2``."""
    se = _number("se", se)
    n = _count("n", n, 1)
    return _tost("TOST normal", _number("difference", difference), se, margin, alpha,
                 power_target, se, n * se * se, n)


# -- non-inferiority: one one-sided test ---------------------------------------------------------

@dataclass(frozen=True)
class NonInferiority(_Result):
    """A one-sided test of ``difference > -margin`` ("at least as ... as, up to the margin").

    ``noninferior``: the null ``difference <= -margin`` rejected at ``alpha`` (the ``1 - 2
    alpha`` interval's low end above ``-margin``); ``inferior``: the ``1 - alpha`` two-sided
    interval lies entirely below ``-margin`` (a shortfall larger than the margin shown).
    ``power``: the chance of ``noninferior`` at this ``n`` if the true difference is 0,
    ``Phi(margin/se0 - z_{1-alpha})``; ``runs_needed``: runs per cell for ``power_target``."""

    difference: float
    interval: tuple[float, float]
    margin: float
    p_value: float
    noninferior: bool
    inferior: bool
    power: float
    runs_needed: int | None
    n: int | None
    alpha: float
    test: str


def _noninferiority(test: str, d: float, se: float, margin: float, alpha: float,
                    power_target: float, se0: float, var_run: float, n: int,
                    clip: float = math.inf) -> NonInferiority:
    margin = _margin(margin)
    alpha = _prob("alpha", alpha, 0.5)
    power_target = _prob("power_target", power_target)
    p_value = float(sps.norm.sf(_ratio(d + margin, se)))
    q1, q2 = _z(1 - alpha), _z(1 - alpha / 2)
    lo1, hi1 = max(-clip, d - q1 * se), min(clip, d + q1 * se)
    hi2 = min(clip, d + q2 * se)
    power = float(sps.norm.cdf(_ratio(margin, se0) - q1))
    runs = _runs(var_run, q1 + _z(power_target), margin, 1)
    return NonInferiority(d, (lo1, hi1), margin, p_value, p_value < alpha, hi2 < -margin,
                          power, runs, n, alpha, test)


def noninferiority_paired_rates(p: PairedCounts, margin: float, alpha: float = 0.05,
                                power_target: float = 0.8) -> NonInferiority:
    """Non-inferiority of a paired difference of rates, with the variance of
    :func:`tost_paired_rates`."""
    n = p.n
    pd = (p.n10 + p.n01 + 1) / (n + 1)
    dd = (p.n10 - p.n01) / (n + 1)
    return _noninferiority("non-inferiority paired rates", (p.n10 - p.n01) / n,
                           math.sqrt((pd - dd * dd) / n), margin, alpha, power_target,
                           math.sqrt(pd / n), pd, n, clip=1.0)


def noninferiority_independent_rates(k1: int, n1: int, k2: int, n2: int, margin: float,
                                     alpha: float = 0.05, power_target: float = 0.8
                                     ) -> NonInferiority:
    """Non-inferiority of ``k1/n1 - k2/n2`` for independent samples, with the variance of
    :func:`tost_independent_rates`."""
    k1, n1, k2, n2 = _rates(k1, n1, k2, n2)
    v1, v2 = _bernoulli_var(k1, n1), _bernoulli_var(k2, n2)
    se = math.sqrt(v1 / n1 + v2 / n2)
    return _noninferiority("non-inferiority independent rates", k1 / n1 - k2 / n2, se, margin,
                           alpha, power_target, se, v1 + v2, min(n1, n2), clip=1.0)


def noninferiority_normal(difference: float, se: float, n: int, margin: float,
                          alpha: float = 0.05, power_target: float = 0.8) -> NonInferiority:
    """Non-inferiority of a difference with a known standard error (normal): paired mean
    differences, or an exact value against a sampled one."""
    se, n = _number("se", se), _count("n", n, 1)
    return _noninferiority("non-inferiority normal", _number("difference", difference), se,
                           margin, alpha, power_target, se, n * se * se, n)


def noninferiority_exact(value_a: float, value_b: float, margin: float,
                         alpha: float = 0.05) -> NonInferiority:
    """Non-inferiority of two exact values: ``a - b >= -margin``, else inferior; power 1."""
    d = _number("value_a", value_a) - _number("value_b", value_b)
    margin = _margin(margin)
    ok = d >= -margin
    return NonInferiority(d, (d, d), margin, 0.0 if ok else 1.0, ok, not ok, 1.0, None, None,
                          _prob("alpha", alpha, 0.5), "exact")


# -- differences (superiority) -------------------------------------------------------------------

@dataclass(frozen=True)
class Difference(_Result):
    """A two-sided test of a difference, with its ``1 - alpha`` interval and a verdict hint.

    ``"greater"``: a positive difference is shown (``low > 0`` and ``p_value < alpha``) and,
    when ``margin > 0``, the point estimate exceeds the margin; ``"not greater"``: the
    interval's high end is ``<= margin`` (any effect is smaller than the smallest that
    matters); else ``"undecided"``. ``runs_needed``: runs per cell for 80 % power to show the
    observed difference at this ``alpha`` (normal approximation; ``None`` unless the difference
    is positive and above the margin).
    """

    difference: float
    interval: tuple[float, float]
    p_value: float
    margin: float
    n: int
    test: str
    verdict_hint: str
    runs_needed: int | None
    alpha: float


def _difference(test: str, d: float, low: float, high: float, p: float, margin: float,
                n: int, alpha: float, var_run: float, min_runs: int = 1) -> Difference:
    greater = low > 0 and p < alpha and (margin == 0 or d > margin)
    hint = "greater" if greater else "not greater" if high <= margin else "undecided"
    runs = _runs(var_run, _z(1 - alpha / 2) + _z(0.8), d, min_runs) if d > margin else None
    return Difference(d, (low, high), p, margin, n, test, hint, runs, alpha)


def difference_paired_rates(p: PairedCounts, margin: float = 0.0,
                            alpha: float = 0.05) -> Difference:
    """``d = (n10 - n01)/n``: exact McNemar p-value (:func:`mcnemar_exact`), Newcombe's paired
    interval (:func:`paired_difference_interval`); runs needed with the per-run variance
    ``pd - d'^2`` of :func:`tost_paired_rates`."""
    margin, alpha = _margin(margin), _prob("alpha", alpha)
    d, low, high = paired_difference_interval(p, 1 - alpha)
    pd, dd = (p.n10 + p.n01 + 1) / (p.n + 1), (p.n10 - p.n01) / (p.n + 1)
    return _difference("paired rates (McNemar exact, Newcombe)", d, low, high, mcnemar_exact(p),
                       margin, p.n, alpha, pd - dd * dd)


def difference_independent_rates(k1: int, n1: int, k2: int, n2: int, margin: float = 0.0,
                                 alpha: float = 0.05) -> Difference:
    """``d = k1/n1 - k2/n2``: Newcombe's unpaired interval
    (:func:`independent_difference_interval`) and the two-sided p-value of Fisher's exact test
    (exact at any count, 0 and ``n`` included); runs needed for equal runs per cell with the
    per-run variance ``v1 + v2`` (:func:`_bernoulli_var`). ``n`` is ``min(n1, n2)``."""
    margin, alpha = _margin(margin), _prob("alpha", alpha)
    d, low, high = independent_difference_interval(k1, n1, k2, n2, 1 - alpha)
    p = float(sps.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]]).pvalue)
    return _difference("independent rates (Fisher exact, Newcombe)", d, low, high, p, margin,
                       min(n1, n2), alpha, _bernoulli_var(k1, n1) + _bernoulli_var(k2, n2))


def _t_difference(test: str, d: float, se: float, df: float | None, margin: float, n: int,
                  alpha: float, var_run: float) -> Difference:
    margin, alpha = _margin(margin), _prob("alpha", alpha)
    dist = sps.norm if df is None else sps.t(df)
    q = float(dist.ppf(1 - alpha / 2))
    p = min(1.0, 2 * float(dist.sf(abs(_ratio(d, se)))))
    return _difference(test, d, d - q * se, d + q * se, p, margin, n, alpha, var_run, 2)


def difference_paired_means(diffs: Any, margin: float = 0.0, alpha: float = 0.05) -> Difference:
    """Paired t test of the mean of paired differences (``n - 1`` df)."""
    x = _array("diffs", diffs, 2)
    sd, n = float(np.std(x, ddof=1)), len(x)
    return _t_difference("paired means (t)", float(np.mean(x)), sd / math.sqrt(n), n - 1, margin,
                         n, alpha, sd * sd)


def difference_means(mean_a: float, sd_a: float, n_a: int, mean_b: float, sd_b: float, n_b: int,
                     margin: float = 0.0, alpha: float = 0.05) -> Difference:
    """Welch's t test of ``mean_a - mean_b``; runs needed for equal runs per cell."""
    mean_a, sd_a, n_a, mean_b, sd_b, n_b = _two_samples(mean_a, sd_a, n_a, mean_b, sd_b, n_b)
    se, df = _welch(sd_a, n_a, sd_b, n_b)
    return _t_difference("means (Welch)", mean_a - mean_b, se, df, margin, min(n_a, n_b), alpha,
                         sd_a * sd_a + sd_b * sd_b)


def difference_normal(difference: float, se: float, n: int, margin: float = 0.0,
                      alpha: float = 0.05) -> Difference:
    """A normal test of a difference with a known standard error (an exact value against a
    sampled one)."""
    se, n = _number("se", se), _count("n", n, 1)
    return _t_difference("normal", _number("difference", difference), se, None, margin, n,
                         alpha, n * se * se)


# -- trend over an ordered factor, clustered -----------------------------------------------------

@dataclass(frozen=True)
class Trend(_Result):
    """A trend of an outcome over ``x`` with observations clustered (e.g. by run index).

    ``z``/``p_value`` (two-sided) test slope 0; ``direction`` is the sign of ``z`` when
    ``p_value < alpha``, else 0. ``slope`` and its ``1 - alpha`` ``slope_interval`` are
    ``None`` when the slope's estimate does not exist (separation).
    """

    slope: float | None
    slope_interval: tuple[float, float] | None
    z: float
    p_value: float
    direction: int
    n: int
    clusters: int
    test: str


def _trend_inputs(y: np.ndarray, x: Any, cluster: Any) -> tuple[np.ndarray, np.ndarray, int]:
    xv = _array("x", x)
    c = _array("cluster", cluster)
    if not np.all(c == np.round(c)):
        raise ValueError("cluster must hold integer cluster labels")
    _same_length(y=y, x=xv, cluster=c)
    if np.ptp(xv) == 0:
        raise ValueError("x must take at least two distinct values")
    _, idx = np.unique(c, return_inverse=True)
    return xv, idx, int(idx.max()) + 1


def _trend_result(test: str, slope: float | None, se: float | None, z: float, n: int, k: int,
                  alpha: float) -> Trend:
    p = min(1.0, 2 * float(sps.norm.sf(abs(z))))
    q = _z(1 - alpha / 2)
    interval = None if slope is None or se is None else (slope - q * se, slope + q * se)
    return Trend(slope, interval, z, p, int(np.sign(z)) if p < alpha else 0, n, k, test)


def _logistic_slope(y: np.ndarray, x: np.ndarray, idx: np.ndarray) -> tuple[float, float] | None:
    """Logistic regression of ``y`` on ``x`` by IRLS (Newton), with the cluster-robust sandwich
    ``A^-1 (sum_c s_c s_c^T) A^-1`` (``A`` the information, ``s_c`` cluster ``c``'s score: GEE
    with an independence working correlation): ``(slope, se)``, or ``None`` when the MLE does
    not exist. In one covariate it exists iff both outcomes occur and their ``x`` ranges
    overlap in more than a point (else complete or quasi-complete separation)."""
    x1, x0 = x[y == 1], x[y == 0]
    if len(x1) == 0 or len(x0) == 0 or not (x1.min() < x0.max() and x0.min() < x1.max()):
        return None
    design = np.column_stack([np.ones_like(x), x - x.mean()])
    beta = np.zeros(2)
    for _ in range(200):
        mu = 1.0 / (1.0 + np.exp(-(design @ beta)))
        info = design.T @ (design * (mu * (1 - mu))[:, None])
        step = np.linalg.solve(info, design.T @ (y - mu))
        beta += step
        if np.max(np.abs(step)) < 1e-12 * (1 + np.max(np.abs(beta))):
            break
    mu = 1.0 / (1.0 + np.exp(-(design @ beta)))
    info = design.T @ (design * (mu * (1 - mu))[:, None])
    s = np.column_stack([np.bincount(idx, design[:, j] * (y - mu)) for j in range(2)])
    bread = np.linalg.inv(info)
    cov = bread @ (s.T @ s) @ bread
    return float(beta[1]), math.sqrt(max(0.0, float(cov[1, 1])))


def trend(y: Any, x: Any, cluster: Any, alpha: float = 0.05) -> Trend:
    """Trend of a 0/1 outcome over an ordered factor ``x``, observations clustered by
    ``cluster`` (observations of one cluster may be arbitrarily correlated; clusters are
    independent).

    The test is the score test of slope 0 in the logistic regression of ``y`` on ``x``, which
    needs only the intercept-only fit (``p = ybar``) and so is defined under separation. With
    the intercept profiled out, the score is ``U = sum_i u_i``, ``u_i = (x_i - xbar)(y_i - ybar)``.
    For independent observations ``var(U) = p(1-p) sum_i (x_i - xbar)^2`` (a binary outcome's
    variance is fixed by its mean), estimated by ``V_CA = ybar(1-ybar) sum_i (x_i - xbar)^2``:
    ``U^2/V_CA`` is the Cochran–Armitage trend statistic (the linear-by-linear association
    test, ``(N-1) r^2``, is its permutation version, smaller by ``(N-1)/N``). Clustering is
    accounted for by the design effect of the cluster sandwich,
    ``D = sum_c (sum_{i in c} u_i)^2 / sum_i u_i^2``, the ratio of the score's cluster-robust
    variance to the same estimate with each observation its own cluster; ``V = D V_CA`` and
    ``z = U / sqrt(V)`` (normal reference). Under the null both ``sum_i u_i^2`` and ``V_CA``
    estimate ``p(1-p) sum (x_i - xbar)^2``, so ``V`` is consistent for ``var(U)`` whatever the
    within-cluster correlation, like the sandwich ``sum_c (sum_{i in c} u_i)^2`` itself; unlike
    it, ``V`` is exactly ``V_CA`` with one observation per cluster (``D = 1``), and a cluster of
    ``k`` identical copies of an observation gives ``D = k`` and the single copy's ``z``.
    With no events or no non-events, ``z = 0``.

    ``slope``/``slope_interval``: :func:`_logistic_slope` (``None`` under separation).
    """
    yv = _array("y", y, binary=True)
    xv, idx, k = _trend_inputs(yv, x, cluster)
    alpha = _prob("alpha", alpha)
    w, e = xv - xv.mean(), yv - yv.mean()
    u = w * e
    diag = float(np.sum(u * u))
    v_ca = float(yv.mean() * (1 - yv.mean()) * np.sum(w * w))
    v = v_ca * float(np.sum(np.bincount(idx, u) ** 2)) / diag if diag > 0 else 0.0
    fit = _logistic_slope(yv.astype(float), xv, idx)
    z = _ratio(float(np.sum(u)), math.sqrt(v))
    return _trend_result("cluster score (Cochran-Armitage)", None if fit is None else fit[0],
                         None if fit is None else fit[1], z, len(yv), k, alpha)


def trend_means(y: Any, x: Any, cluster: Any, alpha: float = 0.05) -> Trend:
    """Trend of a continuous outcome over ``x``: the OLS slope with its cluster-robust
    (sandwich, no small-sample factor) standard error,
    ``se^2 = sum_c (sum_{i in c} (x_i - xbar) r_i)^2 / (sum_i (x_i - xbar)^2)^2`` with ``r`` the
    residuals; ``z = slope / se`` (Wald, normal reference)."""
    yv = _array("y", y)
    xv, idx, k = _trend_inputs(yv, x, cluster)
    alpha = _prob("alpha", alpha)
    w = xv - xv.mean()
    sxx = float(np.sum(w * w))
    slope = float(np.sum(w * yv)) / sxx
    r = yv - yv.mean() - slope * w
    se = math.sqrt(float(np.sum(np.bincount(idx, w * r) ** 2))) / sxx
    return _trend_result("cluster-robust OLS slope", slope, se, _ratio(slope, se), len(yv), k,
                         alpha)


# -- multiple comparisons ------------------------------------------------------------------------

def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input's order: with ``p_(1) <= ... <=
    p_(m)``, ``adj_(i) = min(1, max_{j <= i} (m - j + 1) p_(j))`` (monotone, ``>=`` the raw
    p-values, capped at 1). A part of a union claim holds at family-wise level ``alpha`` when its
    adjusted p-value is below ``alpha``."""
    p = np.asarray(list(p_values), dtype=float)
    if p.ndim != 1 or not np.all((p >= 0) & (p <= 1)):
        raise ValueError("p_values must be a sequence of numbers in [0, 1]")
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return [float(v) for v in out]
