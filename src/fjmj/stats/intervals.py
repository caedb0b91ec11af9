"""Point estimates with confidence intervals: Wilson rates and bootstrap medians."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

#: z of a two-sided 95 % normal interval, Φ⁻¹(0.975).
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Interval:
    """An estimate with a confidence interval (each None where it cannot be computed).

    Attributes:
        estimate: the point estimate (a median, a rate, a mean rank).
        low, high: the interval's bounds, in the estimate's units.
    """

    estimate: float | None
    low: float | None = None
    high: float | None = None

    def text(self, spec: str = ".3g") -> str:
        """"0.0252 [0.0241, 0.0263]", the estimate alone without bounds, "n/a" without it."""
        if self.estimate is None:
            return "n/a"
        if self.low is None or self.high is None:
            return format(self.estimate, spec)
        return f"{self.estimate:{spec}} [{self.low:{spec}}, {self.high:{spec}}]"


def wilson(k: int, n: int, *, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion k/n.

    (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), p̂ = k/n; unlike p̂ ± z √(p̂(1 − p̂)/n)
    it stays in [0, 1] and does not collapse to a point at k = 0 or k = n.

    Args:
        k: successes.
        n: trials.
        z: the normal quantile of the interval's confidence (`Z95` for 95 %, two-sided).

    Returns:
        (low, high), both in [0, 1]; None when n <= 0.

    Raises:
        ValueError: n > 0 and k is outside [0, n].
    """
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"wilson: expected 0 <= k <= n, got k = {k}, n = {n}")
    p = k / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, center - half), min(1.0, center + half)


def rate(k: int, n: int) -> Interval:
    """The rate k/n with its 95 % Wilson score interval (see `wilson`).

    Args:
        k: successes.
        n: trials.

    Returns:
        Interval(k/n, low, high); Interval(None) when n = 0.

    Raises:
        ValueError: n < 0, or k is outside [0, n].
    """
    if n < 0:
        raise ValueError(f"rate: expected n >= 0, got n = {n}")
    bounds = wilson(k, n)
    if bounds is None:
        return Interval(None)
    return Interval(k / n, *bounds)


def median_interval(values: Iterable[float | None], *, confidence: float = 0.95,
                    n_resamples: int = 9999, seed: int = 0) -> Interval:
    """The median of the finite values with a percentile bootstrap confidence interval.

    None and non-finite entries (a metric a run could not compute) are dropped. The interval is
    `scipy.stats.bootstrap`'s percentile interval of the median over `n_resamples` resamples
    drawn by `numpy.random.default_rng(seed)`: the same values and seed give bit-identical
    bounds.

    Args:
        values: shape (n,), the sample (None or non-finite where missing).
        confidence: the interval's confidence level, in (0, 1).
        n_resamples: bootstrap resamples, >= 1.
        seed: the seed of the resampling generator.

    Returns:
        Interval(median, low, high) in the values' units; Interval(None) without finite
        values; Interval(v) (no bounds) for a single one; Interval(v, v, v) when all are
        equal (the bootstrap distribution is a point there).

    Raises:
        ValueError: confidence is outside (0, 1) or n_resamples < 1.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"median_interval: confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"median_interval: n_resamples must be >= 1, got {n_resamples}")
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if arr.size == 0:
        return Interval(None)
    median = float(np.median(arr))
    if arr.size == 1:
        return Interval(median)
    if np.all(arr == arr[0]):
        return Interval(median, median, median)
    from scipy.stats import bootstrap

    ci = bootstrap((arr,), np.median, n_resamples=n_resamples, vectorized=True, axis=-1,
                   confidence_level=confidence, method="percentile",
                   rng=np.random.default_rng(seed)).confidence_interval
    return Interval(median, float(ci.low), float(ci.high))
