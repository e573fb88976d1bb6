"""The tests that decide a claim: pure functions from estimates to a :class:`Decision`.

Every test returns one of three verdicts: ``reproduced``, ``not reproduced`` or ``inconclusive``
(the data cannot tell at this many runs; the decision then says how many runs per cell would
settle it). An :class:`Estimate` is a value with an interval and the runs behind it, and, when
it comes from a campaign store, the runs one by one with their run indices; ``runs=None``
marks an exact value (an absorbing-chain probability, a Q-value).

**Pairing.** Every policy of a campaign flies run ``r`` from the same draw (common random
numbers), so two estimates that carry their runs are compared pair by pair, on the run
indices both hold: McNemar's exact test and Newcombe's paired interval for rates, paired
differences for rewards (:mod:`uascma.claims.stats`). Without the runs (a summary table) the
independent-sample versions are used; the decision says which (``numbers["paired"]``).

The kinds (the ``test`` field of a claim):

- ``tost``: equivalence ("comparable", "similar", "converges to", "like"): two one-sided
  tests at level :data:`ALPHA` against a margin stated per claim. Equivalence shown *and* the
  design's power at least :data:`POWER` (at a true difference of 0, the observed variance):
  reproduced. A difference beyond the margin shown: not reproduced. Anything else, a tie among
  them, is inconclusive, with the runs per cell that would give the power.
- ``non-inferiority``: "at least as safe": ``a >= b - margin`` shown by the one-sided test,
  with the same power rule; ``a`` shown below ``b - margin``: not reproduced.
- ``difference``: "more", "fewer", "beats": a positive difference shown (McNemar's exact test
  when paired); its interval at or below the margin (any effect smaller than the smallest that
  matters): not reproduced. The effect and its interval are reported.
- ``ordering``: a chain of differences, every consecutive pair.
- ``trend``: a monotone trend over an ordered factor (P_o), decided by one model over the cells
  (the clustered score test of a logistic slope, :func:`uascma.claims.stats.trend`), not by
  pairwise tests.
- ``threshold``: a value lies in ``[low, high]``.
- ``match``: a categorical observation equals the expected one (an action, an exit status).

**Many parts.** A claim that needs every part (:func:`all_of`) is an intersection-union test:
each part at level :data:`ALPHA`, no adjustment. A claim that needs some part (:func:`any_of`)
adjusts its parts' p-values by Holm's method before any counts as shown.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uascma.claims import stats
from uascma.metrics import Z95, wilson_interval

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
INCONCLUSIVE = "inconclusive"
VERDICTS: tuple[str, ...] = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE)

TEST_KINDS: tuple[str, ...] = ("tost", "non-inferiority", "difference", "ordering", "trend",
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
    #: the runs one by one (0/1 for a rate) and their run indices, for the paired tests
    values: np.ndarray | None = field(default=None, compare=False, repr=False)
    run_ids: np.ndarray | None = field(default=None, compare=False, repr=False)
    #: the ``(policy, P_o, battery)`` cell it was measured in, when it is a cell's
    cell: tuple[str, float, str] | None = field(default=None, compare=False)
    #: how many standard errors a mean's interval spans either side
    k_sem: float = field(default=2.0, compare=False)

    @property
    def half_width(self) -> float:
        return max(self.value - self.low, self.high - self.value)

    @property
    def exact(self) -> bool:
        return self.runs is None

    @property
    def n(self) -> int:
        """The runs behind a sampled value (an exact one has none)."""
        if self.runs is None:
            raise ValueError("an exact value has no runs")
        return self.runs

    @property
    def sem(self) -> float:
        """The standard error the interval was built from (a mean's ``k`` SEM are recorded as
        the interval; a rate's from its value)."""
        if self.runs is None:
            return 0.0
        if self.kind == "rate":
            return math.sqrt(max(self.value * (1 - self.value), 0.0) / self.runs)
        return self.half_width / self.k_sem

    @classmethod
    def rate(cls, successes: int, trials: int, **runs: Any) -> Estimate:
        """A binomial rate with its 95 % Wilson interval
        (:func:`uascma.metrics.wilson_interval`); ``runs``: ``values``, ``run_ids``,
        ``cell``."""
        r = wilson_interval(successes, trials)
        return cls(r.rate, r.low, r.high, trials, "rate", **runs)

    @classmethod
    def mean(cls, mean: float, sem: float, runs: int, k: float = 2.0, **per_run: Any
             ) -> Estimate:
        """A mean with ``k`` standard errors either side."""
        return cls(mean, mean - k * sem, mean + k * sem, runs, k_sem=k, **per_run)

    @classmethod
    def exactly(cls, value: float, **kw: Any) -> Estimate:
        return cls(value, value, value, None, **kw)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: value, interval, runs, kind (and the cell, when it is a cell's)."""
        out = {"value": self.value, "interval": [self.low, self.high], "runs": self.runs,
               "kind": self.kind}
        if self.cell is not None:
            out["cell"] = list(self.cell)
        return out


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


#: the level of every one-sided test (two-sided intervals are 95 %, TOST intervals 90 %)
ALPHA = 0.05
#: the power an equivalence design must have, at a true difference of 0, for a shown
#: equivalence to count as reproduced
POWER = 0.8


def _cells(*es: Estimate) -> list[list[Any]]:
    return [list(e.cell) for e in es if e.cell is not None]


def paired_values(a: Estimate, b: Estimate) -> tuple[np.ndarray, np.ndarray] | None:
    """The runs ``a`` and ``b`` share (by run index), one array each, or ``None`` when either
    has no runs one by one or they share fewer than two."""
    if a.values is None or b.values is None or a.run_ids is None or b.run_ids is None:
        return None
    _, ia, ib = np.intersect1d(a.run_ids, b.run_ids, assume_unique=True, return_indices=True)
    if len(ia) < 2:
        return None
    return a.values[ia], b.values[ib]


def _base(kind: str, a: Estimate, b: Estimate, margin: float, why: str | None,
          paired: bool) -> dict[str, Any]:
    out = {"test": kind, "paired": paired, "margin": margin, "a": a.as_dict(),
           "b": b.as_dict(), "cells": _cells(a, b)}
    if why:
        out["margin_why"] = why
    return out


def _mixed_equivalence(a: Estimate, b: Estimate, margin: float) -> stats.Equivalence:
    """An exact value against a sampled one: the sampled side's standard error alone."""
    d = a.value - b.value
    se = math.hypot(a.sem, b.sem)
    n = a.runs or b.runs or 1
    return stats.tost_normal(d, se, n, margin, alpha=ALPHA, power_target=POWER)


def equivalence(a: Estimate, b: Estimate, *, margin: float, why: str | None = None
                ) -> Decision:
    """``a`` and ``b`` are equivalent within ``margin``: two one-sided tests (see the module
    docstring for the verdicts and the power rule)."""
    pair = paired_values(a, b)
    if a.exact and b.exact:
        r = stats.tost_exact(a.value, b.value, margin)
    elif a.exact or b.exact:
        r = _mixed_equivalence(a, b, margin)
    elif pair is not None and a.kind == "rate":
        r = stats.tost_paired_rates(stats.PairedCounts.from_outcomes(*pair), margin,
                                    alpha=ALPHA, power_target=POWER)
    elif pair is not None:
        r = stats.tost_paired_means(pair[0] - pair[1], margin, alpha=ALPHA,
                                    power_target=POWER)
    elif a.kind == "rate":
        r = stats.tost_independent_rates(round(a.value * a.n), a.n,
                                         round(b.value * b.n), b.n, margin,
                                         alpha=ALPHA, power_target=POWER)
    else:
        r = stats.tost_means(a.value, a.sem * math.sqrt(a.n), a.n, b.value,
                             b.sem * math.sqrt(b.n), b.n, margin, alpha=ALPHA,
                             power_target=POWER)
    numbers = dict(_base("tost", a, b, margin, why, pair is not None), **r.as_dict())
    if r.different:
        return Decision(NOT_REPRODUCED, numbers)
    if r.equivalent and r.power >= POWER:
        return Decision(REPRODUCED, numbers)
    return Decision(INCONCLUSIVE, numbers, r.runs_needed)


def non_inferiority(a: Estimate, b: Estimate, *, margin: float, why: str | None = None
                    ) -> Decision:
    """``a >= b - margin`` ("at least as safe"): the one-sided test of ``a - b <= -margin``
    at level :data:`ALPHA`, with the power rule of :func:`equivalence` (one-sided power);
    ``a`` shown below ``b - margin`` (the 95 % interval of the difference entirely below
    ``-margin``): not reproduced."""
    pair = paired_values(a, b)
    if a.exact and b.exact:
        r = stats.noninferiority_exact(a.value, b.value, margin)
    elif a.exact or b.exact:
        r = stats.noninferiority_normal(a.value - b.value, math.hypot(a.sem, b.sem),
                                        a.runs or b.runs or 1, margin, alpha=ALPHA,
                                        power_target=POWER)
    elif pair is not None and a.kind == "rate":
        r = stats.noninferiority_paired_rates(stats.PairedCounts.from_outcomes(*pair), margin,
                                              alpha=ALPHA, power_target=POWER)
    elif pair is not None:
        r = stats.noninferiority_normal(*_paired_mean_se(pair[0] - pair[1]), margin,
                                        alpha=ALPHA, power_target=POWER)
    elif a.kind == "rate":
        r = stats.noninferiority_independent_rates(round(a.value * a.n), a.n,
                                                   round(b.value * b.n), b.n, margin,
                                                   alpha=ALPHA, power_target=POWER)
    else:
        r = stats.noninferiority_normal(a.value - b.value, math.hypot(a.sem, b.sem),
                                        min(a.n, b.n), margin, alpha=ALPHA,
                                        power_target=POWER)
    numbers = dict(_base("non-inferiority", a, b, margin, why, pair is not None),
                   **r.as_dict())
    if r.inferior:
        return Decision(NOT_REPRODUCED, numbers)
    if r.noninferior and r.power >= POWER:
        return Decision(REPRODUCED, numbers)
    return Decision(INCONCLUSIVE, numbers, r.runs_needed)


def _paired_mean_se(d: np.ndarray) -> tuple[float, float, int]:
    n = len(d)
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf, n


def greater(a: Estimate, b: Estimate, *, margin: float = 0.0, why: str | None = None
            ) -> Decision:
    """``a > b``: reproduced when a positive difference is shown at level :data:`ALPHA`
    (two-sided; McNemar's exact test for paired rates, the paired t test for paired means,
    Newcombe's interval or Welch's test otherwise) and, with a ``margin``, its point estimate
    exceeds the margin ("substantially more"); not reproduced when the 95 % interval lies at
    or below ``margin``; else inconclusive, with the runs per cell that would show the
    observed effect with power :data:`POWER`."""
    pair = paired_values(a, b)
    if a.exact and b.exact:
        d = a.value - b.value
        verdict = (REPRODUCED if d > max(margin, 0.0) else NOT_REPRODUCED)
        return Decision(verdict, dict(_base("difference", a, b, margin, why, False),
                                      difference=d, interval=[d, d], p_value=None))
    if a.exact or b.exact:
        r = stats.difference_normal(a.value - b.value, math.hypot(a.sem, b.sem),
                                    a.runs or b.runs or 1, margin)
    elif pair is not None and a.kind == "rate":
        r = stats.difference_paired_rates(stats.PairedCounts.from_outcomes(*pair), margin)
    elif pair is not None:
        r = stats.difference_paired_means(pair[0] - pair[1], margin)
    elif a.kind == "rate":
        r = stats.difference_independent_rates(round(a.value * a.n), a.n,
                                               round(b.value * b.n), b.n, margin)
    else:
        r = stats.difference_means(a.value, a.sem * math.sqrt(a.n), a.n, b.value,
                                   b.sem * math.sqrt(b.n), b.n, margin)
    numbers = dict(_base("difference", a, b, margin, why, pair is not None), **r.as_dict())
    if r.verdict_hint == "greater":
        return Decision(REPRODUCED, numbers)
    if r.verdict_hint == "not greater":
        return Decision(NOT_REPRODUCED, numbers)
    need = r.runs_needed
    if need is None and r.difference < margin:  # the runs that would exclude the margin
        hw = (r.interval[1] - r.interval[0]) / 2
        need = _runs_to_shrink(r.n, hw, margin - r.difference)
    return Decision(INCONCLUSIVE, numbers, need)


def trend(points: Sequence[tuple[float, Estimate]], *, direction: int,
          why: str | None = None) -> Decision:
    """The outcome rises (``direction=+1``) or falls (``-1``) with the ordered factor ``x``
    of ``points`` (``(x, estimate)`` pairs, one per cell): one clustered model over every run
    of every cell (the run index is the cluster: the cells share draws), not pairwise tests.
    Reproduced when the trend is shown in that direction at level :data:`ALPHA`; shown the
    other way: not reproduced; else inconclusive (the runs per cell that would show the
    observed slope with power :data:`POWER`). Exact points decide by the sign of every
    consecutive difference."""
    if direction not in (1, -1):
        raise ValueError("direction must be +1 or -1")
    pts = sorted(points, key=lambda p: p[0])
    base = {"test": "trend", "direction": direction, "x": [x for x, _ in pts],
            "points": [e.as_dict() for _, e in pts], "cells": _cells(*(e for _, e in pts))}
    if why:
        base["why"] = why
    if len({x for x, _ in pts}) < 2:
        return Decision(INCONCLUSIVE, dict(base, missing="fewer than two levels of the factor"))
    if all(e.exact for _, e in pts):
        steps = [direction * (b.value - a.value) for (_, a), (_, b) in itertools.pairwise(pts)]
        ok = bool(steps) and all(s > 0 for s in steps)
        return Decision(REPRODUCED if ok else NOT_REPRODUCED, dict(base, steps=steps))
    ys: list[np.ndarray] = []
    xs: list[np.ndarray] = []
    cl: list[np.ndarray] = []
    for x, e in pts:
        if e.values is not None and e.run_ids is not None:
            y, ids = np.asarray(e.values, dtype=float), np.asarray(e.run_ids)
        else:  # a summary: its runs rebuilt from the count, each its own cluster
            k, n = round(e.value * (e.runs or 0)), e.runs or 0
            y = np.r_[np.ones(k), np.zeros(n - k)]
            ids = -1 - np.arange(n) - 10**9 * len(ys)
        ys.append(y)
        xs.append(np.full(len(y), float(x)))
        cl.append(ids)
    y_all, x_all, c_all = np.concatenate(ys), np.concatenate(xs), np.concatenate(cl)
    binary = all(e.kind == "rate" for _, e in pts)
    r = (stats.trend(y_all, x_all, c_all) if binary
         else stats.trend_means(y_all, x_all, c_all))
    numbers = dict(base, **r.as_dict())
    if r.p_value < ALPHA and r.direction == direction:
        return Decision(REPRODUCED, numbers)
    if r.p_value < ALPHA and r.direction == -direction:
        return Decision(NOT_REPRODUCED, numbers)
    need = None
    if r.z and math.isfinite(r.z) and direction * r.z > 0:
        z_need = stats.Z975 + stats.z_quantile(POWER)
        per_cell = len(y_all) / len(pts)
        need = max(math.ceil(per_cell) + 1, math.ceil(per_cell * (z_need / abs(r.z)) ** 2))
    return Decision(INCONCLUSIVE, numbers, need)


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


def _combined(numbers: dict[str, Any], parts: Sequence[tuple[str, Decision]], *,
              union: bool) -> None:
    """The combined test's p-value and power, when every part has one: an intersection's
    p-value is its largest part's (the intersection-union test), its power at most its least
    powered part's; a union's p-value is its smallest Holm-adjusted one, its power its best
    part's."""
    key = "holm_p_value" if union else "p_value"
    p = [v for _, d in parts
         if isinstance(v := d.numbers.get(key, d.numbers.get("p_value")), int | float)]
    if parts and len(p) == len(parts):
        numbers["p_value"] = min(p) if union else max(p)
    power = [v for _, d in parts if isinstance(v := d.numbers.get("power"), int | float)]
    if parts and len(power) == len(parts):
        numbers["power"] = max(power) if union else min(power)


def all_of(parts: Sequence[tuple[str, Decision]]) -> Decision:
    """Every part must hold: any ``not reproduced`` refutes the whole, all ``reproduced``
    reproduce it, else inconclusive (runs needed: the largest of the inconclusive parts').
    ``numbers`` keeps each part's numbers under its label, and the combined ``p_value`` and
    ``power`` (:func:`_combined`). No parts: inconclusive."""
    verdicts = [d.verdict for _, d in parts]
    numbers: dict[str, Any] = {label: dict(d.numbers, verdict=d.verdict) for label, d in parts}
    if not parts:
        return Decision(INCONCLUSIVE, {"parts": 0})
    _combined(numbers, parts, union=False)
    if NOT_REPRODUCED in verdicts:
        return Decision(NOT_REPRODUCED, numbers)
    if all(v == REPRODUCED for v in verdicts):
        return Decision(REPRODUCED, numbers)
    return Decision(INCONCLUSIVE, numbers, _max_runs(d for _, d in parts
                                                     if d.verdict == INCONCLUSIVE))


def any_of(parts: Sequence[tuple[str, Decision]]) -> Decision:
    """At least one part must hold. The parts' p-values are adjusted by Holm's method first
    (a union of tests), so a part that was shown at level :data:`ALPHA` alone may not count;
    any part then ``reproduced`` reproduces, all ``not reproduced`` refute, else inconclusive
    (runs needed: the smallest of the inconclusive parts')."""
    if not parts:
        return Decision(INCONCLUSIVE, {"parts": 0})
    have = {i: float(v) for i, (_, d) in enumerate(parts)
            if isinstance(v := d.numbers.get("p_value"), int | float)}
    adjusted = dict(zip(have, stats.holm(list(have.values())), strict=True))
    checked = []
    for i, (label, d) in enumerate(parts):
        if i in adjusted and d.verdict == REPRODUCED and adjusted[i] >= ALPHA:
            d = Decision(INCONCLUSIVE, dict(d.numbers, holm_p_value=adjusted[i]),
                         d.runs_needed)
        elif i in adjusted:
            d = Decision(d.verdict, dict(d.numbers, holm_p_value=adjusted[i]), d.runs_needed)
        checked.append((label, d))
    verdicts = [d.verdict for _, d in checked]
    numbers: dict[str, Any] = {label: dict(d.numbers, verdict=d.verdict)
                               for label, d in checked}
    numbers["multiple_comparisons"] = "holm"
    _combined(numbers, checked, union=True)
    if REPRODUCED in verdicts:
        return Decision(REPRODUCED, numbers)
    if all(v == NOT_REPRODUCED for v in verdicts):
        return Decision(NOT_REPRODUCED, numbers)
    runs = [d.runs_needed for _, d in checked if d.verdict == INCONCLUSIVE
            and d.runs_needed is not None]
    return Decision(INCONCLUSIVE, numbers, min(runs) if runs else None)


def ordering(chain: Sequence[tuple[str, Estimate]], *, margin: float = 0.0) -> Decision:
    """``chain[0] > chain[1] > ...``: :func:`greater` on each consecutive pair (paired where
    the runs are), combined with :func:`all_of`."""
    parts = [(f"{a} > {b}", greater(ea, eb, margin=margin))
             for (a, ea), (b, eb) in itertools.pairwise(chain)]
    return all_of(parts)


def _max_runs(decisions: Iterable[Decision]) -> int | None:
    runs = [d.runs_needed for d in decisions]
    known = [r for r in runs if r is not None]
    if not runs or len(known) < len(runs):
        return None
    return max(known)


__all__ = [
    "ALPHA",
    "INCONCLUSIVE",
    "NOT_REPRODUCED",
    "POWER",
    "REPRODUCED",
    "TEST_KINDS",
    "VERDICTS",
    "Z95",
    "Decision",
    "Estimate",
    "all_of",
    "any_of",
    "equivalence",
    "greater",
    "match",
    "non_inferiority",
    "ordering",
    "paired_values",
    "threshold",
    "trend",
]
