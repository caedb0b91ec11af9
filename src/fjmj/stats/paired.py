"""The paired comparison of two entries over the same episodes: Wilcoxon's signed-rank test."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The largest number of non-zero differences for which the exact null distribution is used.
EXACT_MAX = 50


def _differences(a: Sequence[float], b: Sequence[float], rtol: float,
                 caller: str) -> np.ndarray:
    """The non-zero paired differences a − b, shape (m,) with m <= n (see `paired_pvalue`)."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.ndim != 1 or y.ndim != 1:
        raise ValueError(f"{caller}: a and b must be 1-D, got shapes {x.shape} and {y.shape}")
    if x.size != y.size:
        raise ValueError(f"{caller}: a and b must have the same length (paired samples), "
                         f"got {x.size} and {y.size}")
    if x.size == 0:
        raise ValueError(f"{caller}: needs at least one pair, got none")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"{caller}: a and b must be finite")
    if rtol < 0:
        raise ValueError(f"{caller}: rtol must be >= 0, got {rtol}")
    d = x - y
    zero = np.abs(d) <= rtol * np.maximum(np.abs(x), np.abs(y))
    return d[~zero]


def paired_pvalue(a: Sequence[float], b: Sequence[float], *, rtol: float = 1e-9) -> float:
    """The two-sided p-value of Wilcoxon's signed-rank test of the paired differences a − b.

    d_i = a_i − b_i counts as exactly 0 when |d_i| <= rtol·max(|a_i|, |b_i|): a difference
    below the numerical reproducibility of the results says nothing about the entries. Zeros
    are dropped (Wilcoxon's own rule, ``zero_method="wilcox"``); when every difference is zero
    the p-value is 1. On the m remaining differences the null distribution of the statistic is
    the exact one when m <= `EXACT_MAX` (50) and the |d_i| have no ties, and otherwise the
    normal approximation with the tie correction of the variance and no continuity correction.
    Both are deterministic. (This is chosen explicitly rather than with scipy's
    ``method="auto"``, which in scipy 1.17 switches to a permutation test for tied |d_i| when
    m <= 13.) With m differences all of one sign the exact p-value is 2/2^m, e.g. 2/1024 for
    m = 10, the smallest it can be.

    Args:
        a, b: shape (n,), finite, the two entries' results over the same n episodes, in the
            same episode order.
        rtol: relative tolerance below which a difference counts as zero, >= 0.

    Returns:
        The p-value, in (0, 1].

    Raises:
        ValueError: a and b are not 1-D of the same non-zero length, hold a non-finite value,
            or rtol < 0.
    """
    d = _differences(a, b, rtol, "paired_pvalue")
    if d.size == 0:
        return 1.0
    from scipy.stats import wilcoxon

    magnitudes = np.abs(d)
    ties = np.unique(magnitudes).size < magnitudes.size
    method = "exact" if d.size <= EXACT_MAX and not ties else "asymptotic"
    return float(wilcoxon(d, zero_method="wilcox", alternative="two-sided",
                          method=method).pvalue)


def signed_rank_sum(a: Sequence[float], b: Sequence[float], *, rtol: float = 1e-9) -> float:
    """The sum of the signed ranks of the paired differences d = a − b, W+ − W−.

    The differences are those of `paired_pvalue` (zeros after its rtol rule dropped); the
    |d_i| are ranked from 1 with ties sharing their average rank, and each rank takes the sign
    of its d_i. Positive means a is larger than b in the paired sense (worse, for a score
    where lower is better); 0 when every difference is zero.

    Args:
        a, b: shape (n,), finite, paired as in `paired_pvalue`.
        rtol: relative tolerance below which a difference counts as zero, >= 0.

    Returns:
        The signed rank sum, a multiple of 0.5 in [−m(m+1)/2, m(m+1)/2] for m non-zero
        differences.

    Raises:
        ValueError: as `paired_pvalue`.
    """
    d = _differences(a, b, rtol, "signed_rank_sum")
    if d.size == 0:
        return 0.0
    from scipy.stats import rankdata

    return float(np.sum(np.sign(d) * rankdata(np.abs(d), method="average")))
