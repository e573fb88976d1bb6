"""Statistics shared by the simulators and the campaigns: rates with Wilson intervals, means.

The paper reports completion and safety rates with 95 % confidence bounds and mean reward with
2-sigma standard-error bounds; these are the functions that compute them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uascma.readings import NAMES

#: z for a two-sided 95 % interval.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Rate:
    """A binomial rate with its Wilson score interval."""

    successes: int
    trials: int
    rate: float
    low: float
    high: float

    def as_list(self) -> list[float]:
        """``[low, high]``."""
        return [self.low, self.high]


def wilson_interval(successes: int, trials: int, z: float = Z95) -> Rate:
    """Rate ``k/n`` and its Wilson score interval (Wilson 1927), valid at ``k = 0`` and ``k = n``.

    Raises ``ValueError`` for ``n <= 0`` or ``k`` outside ``[0, n]``.
    """
    if trials <= 0:
        raise ValueError(f"trials must be > 0, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes {successes} not in [0, {trials}]")
    n, p = trials, successes / trials
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return Rate(successes, trials, p, low, high)


def reading_rates(counts: dict[str, int], trials: int) -> dict[str, float | list[float]]:
    """Both readings of a safe flight (:mod:`uascma.readings`) as a summary carries them, from
    their counts over ``trials`` flights: ``safe_rate``, ``safe_ci``, ``no_failure_rate``,
    ``no_failure_ci`` (95 % Wilson bounds)."""
    out: dict[str, float | list[float]] = {}
    for name in NAMES:
        r = wilson_interval(int(counts[name]), trials)
        out[f"{name}_rate"], out[f"{name}_ci"] = r.rate, r.as_list()
    return out


@dataclass(frozen=True)
class MeanStat:
    """Mean, standard deviation and one standard error of the mean of a sample."""

    mean: float
    std: float
    sem: float
    n: int


def mean_with_sem(values: np.ndarray) -> MeanStat:
    """Mean, sample standard deviation (ddof=1) and standard error of ``values``."""
    values = np.asarray(values, dtype=float)
    n = values.size
    if n == 0:
        raise ValueError("no values")
    std = float(values.std(ddof=1)) if n > 1 else 0.0
    return MeanStat(float(values.mean()), std, std / math.sqrt(n), n)
