"""The tests that decide a claim: pure functions from estimates to a :class:`Decision`.

Every test returns one of three verdicts: ``reproduced``, ``not reproduced`` or ``inconclusive``
(the data cannot tell at this many runs; the decision then says how many runs per cell would
settle it, scaling the interval's half-width as ``1/sqrt(n)``). An :class:`Estimate` is a value
with an interval and the runs behind it; ``runs=None`` marks an exact value (an absorbing-chain
probability, a Q-value), whose interval has zero width, so a test on it is never inconclusive.

The kinds (the ``test`` field of a claim):

- ``interval overlap``: two rates are comparable when their 95 % Wilson intervals overlap (the
  paper's own criterion, "within the 95 % confidence interval"); disjoint intervals refute it.
  Intervals wider than ``resolution`` (half-width) cannot refute anything material: inconclusive.
- ``within k SEM``: two means are comparable when they differ by at most ``k`` combined standard
  errors (the paper plots rewards with 2-sigma bounds), or by at most ``tolerance``.
- ``sign``: a difference is positive (strict), or not below ``-margin`` (non-strict).
- ``ordering``: a chain of strict signs, every consecutive pair (:func:`all_of` of signs).
- ``threshold``: a value lies in ``[low, high]``.
- ``match``: a categorical observation equals the expected one (an action, an exit status).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from uascma.metrics import Z95, wilson_interval

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
INCONCLUSIVE = "inconclusive"
VERDICTS: tuple[str, ...] = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE)

TEST_KINDS: tuple[str, ...] = ("interval overlap", "within k SEM", "sign", "ordering",
                               "threshold", "match")


@dataclass(frozen=True)
class Estimate:
    """A value with its (two-sided, 95 % or k-sigma) interval and the runs behind it.

    ``runs`` is ``None`` for an exact value (then ``low == value == high``).
    """

    value: float
    low: float
    high: float
    runs: int | None = None
    #: ``"rate"`` for a Wilson interval (its width is found at other run counts exactly),
    #: ``"mean"`` for anything whose half-width scales as ``1/sqrt(runs)``
    kind: str = "mean"

    @property
    def half_width(self) -> float:
        return max(self.value - self.low, self.high - self.value)

    @property
    def exact(self) -> bool:
        return self.runs is None

    @classmethod
    def rate(cls, successes: int, trials: int) -> Estimate:
        """A binomial rate with its 95 % Wilson interval
        (:func:`uascma.metrics.wilson_interval`)."""
        r = wilson_interval(successes, trials)
        return cls(r.rate, r.low, r.high, trials, "rate")

    @classmethod
    def mean(cls, mean: float, sem: float, runs: int, k: float = 2.0) -> Estimate:
        """A mean with ``k`` standard errors either side."""
        return cls(mean, mean - k * sem, mean + k * sem, runs)

    @classmethod
    def exactly(cls, value: float) -> Estimate:
        return cls(value, value, value, None)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: value, interval, runs, kind."""
        return {"value": self.value, "interval": [self.low, self.high], "runs": self.runs,
                "kind": self.kind}


@dataclass(frozen=True)
class Decision:
    """A verdict, the numbers it was decided on, and (when inconclusive) the runs per cell that
    would settle it (``None``: no finite number would, the estimate sits on the boundary)."""

    verdict: str
    numbers: dict[str, Any] = field(default_factory=dict)
    runs_needed: int | None = None

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, not {self.verdict!r}")


def _runs_to_shrink(runs: int | None, half_width: float, target: float,
                    rate: float | None = None) -> int | None:
    """Runs per cell for an interval of ``half_width`` at ``runs`` to shrink to ``target``:
    ``1/sqrt(n)`` scaling, or, for a rate, the smallest ``n`` whose Wilson interval at the same
    rate is that narrow (bisection)."""
    if runs is None or target <= 0 or not math.isfinite(half_width):
        return None
    if rate is None:
        return max(runs + 1, math.ceil(runs * (half_width / target) ** 2))

    def hw(n: int) -> float:
        r = wilson_interval(round(rate * n), n)
        return max(r.rate - r.low, r.high - r.rate)

    lo, hi = runs, max(runs + 1, 2 * runs)
    while hw(hi) > target and hi < 10**9:
        lo, hi = hi, 2 * hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if hw(mid) > target else (lo, mid)
    return hi


def _shrink(e: Estimate, target: float) -> int | None:
    return _runs_to_shrink(e.runs, e.half_width, target,
                           e.value if e.kind == "rate" else None)


def rate_difference(a: Estimate, b: Estimate) -> Estimate:
    """``a - b`` of two independent rates with Newcombe's hybrid score interval (Newcombe 1998,
    method 10), built from the two Wilson intervals; exact when both are."""
    d = a.value - b.value
    low = d - math.hypot(a.value - a.low, b.high - b.value)
    high = d + math.hypot(a.high - a.value, b.value - b.low)
    runs = None if a.runs is None and b.runs is None else min(
        r for r in (a.runs, b.runs) if r is not None)
    return Estimate(d, low, high, runs)


def mean_difference(a: Estimate, b: Estimate) -> Estimate:
    """``a - b`` of two independent means, half-widths combined in quadrature (for intervals of
    ``k`` SEM each, the result is ``k`` combined SEM)."""
    d = a.value - b.value
    low = d - math.hypot(a.value - a.low, b.high - b.value)
    high = d + math.hypot(a.high - a.value, b.value - b.low)
    runs = None if a.runs is None and b.runs is None else min(
        r for r in (a.runs, b.runs) if r is not None)
    return Estimate(d, low, high, runs)


def interval_overlap(a: Estimate, b: Estimate, *, resolution: float) -> Decision:
    """Comparable rates: their intervals overlap. Disjoint: ``not reproduced``. Overlapping but
    either half-width above ``resolution``: ``inconclusive``."""
    numbers = {"a": a.as_dict(), "b": b.as_dict(), "resolution": resolution}
    if a.high < b.low or b.high < a.low:
        return Decision(NOT_REPRODUCED, numbers)
    widest = max((a, b), key=lambda e: e.half_width)
    if widest.half_width > resolution:
        return Decision(INCONCLUSIVE, numbers, _shrink(widest, resolution))
    return Decision(REPRODUCED, numbers)


def within_k_sem(a: Estimate, b: Estimate, *, k: float = 2.0, tolerance: float = 0.0,
                 resolution: float | None = None) -> Decision:
    """Comparable means: ``|a - b| <= max(k * combined SEM, tolerance)``. ``a`` and ``b`` carry
    intervals of ``k`` SEM (:meth:`Estimate.mean` with the same ``k``). When ``k`` combined SEM
    exceed ``resolution`` the test cannot refute a material difference: ``inconclusive``."""
    d = mean_difference(a, b)
    bound = max(d.half_width, tolerance)
    numbers = {"a": a.as_dict(), "b": b.as_dict(), "difference": d.value,
               "k": k, "k_sem": d.half_width, "tolerance": tolerance, "resolution": resolution}
    if abs(d.value) > bound:
        return Decision(NOT_REPRODUCED, numbers)
    if resolution is not None and d.half_width > resolution:
        return Decision(INCONCLUSIVE, numbers,
                        _runs_to_shrink(d.runs, d.half_width, resolution))
    return Decision(REPRODUCED, numbers)


def sign(d: Estimate, *, strict: bool = True, margin: float = 0.0) -> Decision:
    """Is the difference ``d`` positive?

    ``strict``: reproduced when the interval lies above 0; not reproduced when it lies at or
    below ``margin`` (any effect is smaller than the smallest that matters); else inconclusive.
    Non-strict (``d >= 0`` up to ``margin``): reproduced when the interval lies above
    ``-margin``; not reproduced when it lies below 0.
    """
    numbers = {"difference": d.as_dict(), "strict": strict, "margin": margin}
    hw = d.half_width
    if strict:
        if d.low > 0:
            return Decision(REPRODUCED, numbers)
        if d.high <= margin:
            return Decision(NOT_REPRODUCED, numbers)
        # settle it: shrink the interval until it clears 0 (d > 0) or the margin (d <= margin)
        if d.value > margin:
            target = d.value
        elif d.value <= 0:
            target = margin - d.value
        else:  # whichever bound is cleared first
            target = max(d.value, margin - d.value)
        return Decision(INCONCLUSIVE, numbers, _runs_to_shrink(d.runs, hw, target))
    if d.low >= -margin:
        return Decision(REPRODUCED, numbers)
    if d.high < 0:
        return Decision(NOT_REPRODUCED, numbers)
    target = d.value + margin if d.value >= 0 else -d.value
    return Decision(INCONCLUSIVE, numbers, _runs_to_shrink(d.runs, hw, target))


def threshold(e: Estimate, *, low: float = -math.inf, high: float = math.inf) -> Decision:
    """Does ``e`` lie in ``[low, high]``? Its interval disjoint from the band: not reproduced;
    the value inside and the interval no wider than the band (or the value exact): reproduced;
    otherwise inconclusive."""
    numbers = {"estimate": e.as_dict(), "band": [low, high]}
    if e.high < low or e.low > high:
        return Decision(NOT_REPRODUCED, numbers)
    inside = low <= e.value <= high
    band_half = (high - low) / 2
    if inside and ((e.low >= low and e.high <= high) or e.half_width <= band_half):
        return Decision(REPRODUCED, numbers)
    if e.exact:
        return Decision(NOT_REPRODUCED, numbers)
    # shrink the interval until it falls inside the band or clears it
    edge = min(abs(e.value - low), abs(e.value - high))
    return Decision(INCONCLUSIVE, numbers, _shrink(e, edge))


def match(observed: Any, expected: Any) -> Decision:
    """A categorical observation equals the expected value."""
    verdict = REPRODUCED if observed == expected else NOT_REPRODUCED
    return Decision(verdict, {"observed": observed, "expected": expected})


def all_of(parts: Sequence[tuple[str, Decision]]) -> Decision:
    """Every part must hold: any ``not reproduced`` refutes the whole, all ``reproduced``
    reproduce it, else inconclusive (runs needed: the largest of the inconclusive parts').
    ``numbers`` keeps each part's numbers under its label. No parts: inconclusive."""
    verdicts = [d.verdict for _, d in parts]
    numbers = {label: dict(d.numbers, verdict=d.verdict) for label, d in parts}
    if not parts:
        return Decision(INCONCLUSIVE, {"parts": 0})
    if NOT_REPRODUCED in verdicts:
        return Decision(NOT_REPRODUCED, numbers)
    if all(v == REPRODUCED for v in verdicts):
        return Decision(REPRODUCED, numbers)
    return Decision(INCONCLUSIVE, numbers, _max_runs(d for _, d in parts
                                                     if d.verdict == INCONCLUSIVE))


def any_of(parts: Sequence[tuple[str, Decision]]) -> Decision:
    """At least one part must hold: any ``reproduced`` reproduces, all ``not reproduced``
    refute, else inconclusive (runs needed: the smallest of the inconclusive parts')."""
    verdicts = [d.verdict for _, d in parts]
    numbers = {label: dict(d.numbers, verdict=d.verdict) for label, d in parts}
    if REPRODUCED in verdicts:
        return Decision(REPRODUCED, numbers)
    if parts and all(v == NOT_REPRODUCED for v in verdicts):
        return Decision(NOT_REPRODUCED, numbers)
    runs = [d.runs_needed for _, d in parts if d.verdict == INCONCLUSIVE
            and d.runs_needed is not None]
    return Decision(INCONCLUSIVE, numbers or {"parts": 0}, min(runs) if runs else None)


def ordering(chain: Sequence[tuple[str, Estimate]], *, rates: bool = True,
             margin: float = 0.0) -> Decision:
    """``chain[0] > chain[1] > ...``: a strict :func:`sign` on each consecutive difference
    (Newcombe's interval for rates, quadrature for means), combined with :func:`all_of`."""
    diff = rate_difference if rates else mean_difference
    parts = [(f"{a} > {b}", sign(diff(ea, eb), margin=margin))
             for (a, ea), (b, eb) in itertools.pairwise(chain)]
    return all_of(parts)


def _max_runs(decisions: Iterable[Decision]) -> int | None:
    runs = [d.runs_needed for d in decisions]
    if any(r is None for r in runs) or not runs:
        return None
    return max(runs)  # type: ignore[type-var]


__all__ = [
    "INCONCLUSIVE",
    "NOT_REPRODUCED",
    "REPRODUCED",
    "TEST_KINDS",
    "VERDICTS",
    "Z95",
    "Decision",
    "Estimate",
    "all_of",
    "any_of",
    "interval_overlap",
    "match",
    "mean_difference",
    "ordering",
    "rate_difference",
    "sign",
    "threshold",
    "within_k_sem",
]
