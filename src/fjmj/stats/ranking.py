"""Ranking entries: tied competition ranks within a scenario, mean ranks over a suite."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from fjmj.stats.intervals import Interval
from fjmj.stats.multiple import holm
from fjmj.stats.paired import paired_pvalue, signed_rank_sum
from fjmj.stats.tables import scenario_entries

#: `tied_ranks`'s rule as the leaderboard states it.
RANK_RULE = (
    "entries are ordered by their median score over the episodes (then the mean, then the "
    "order they were given in; never by name). Each pair of neighbours in that order is "
    "compared with the two-sided Wilcoxon signed-rank test over the shared episodes (paired; "
    "differences within 1e-9 relative count as zero), and the p-values of the neighbour "
    "pairs are adjusted together with Holm's method. A new rank starts only where the "
    "adjusted p < 0.05 and the lower entry is worse in the paired sense; otherwise the two "
    "share a rank (\"=2\"), and ties chain. Only neighbours are tested because with 10 "
    "episodes no paired rank test can go below p = 2/1024, so Holm over all pairs of 8 or more "
    "entries could never reject; over the neighbours, a difference seen in every episode is "
    "significant")


@dataclass(frozen=True)
class RankedEntry:
    """One entry's place in a scenario's ranking (see `tied_ranks`).

    Attributes:
        name: the entry's name.
        rank: its competition rank, from 1 (best); the members of a tie group share it.
        tied: whether another entry shares its rank.
        median: its median score over the episodes (the score's units; lower is better).
        p_next: the Holm-adjusted p-value of the paired test against the next entry in the
            order (None for the last).
        p_next_raw: the same p-value before Holm's adjustment (None for the last).
    """

    name: str
    rank: int
    tied: bool
    median: float
    p_next: float | None
    p_next_raw: float | None


def tied_ranks(scores: Mapping[str, Sequence[float]], *, alpha: float = 0.05,
               rtol: float = 1e-9) -> list[RankedEntry]:
    """Competition ranks of entries over paired episodes, tying those not told apart.

    The rule:

    - Order: by median score, then by mean score, then by the order the entries were given in
      (never alphabetical).
    - For each pair of neighbours in that order (k − 1 pairs for k entries), the two-sided
      Wilcoxon signed-rank test of the lower entry's per-episode scores against the upper's,
      paired by episode (a difference of at most rtol, 1e-9 by default, times the larger
      |score| counts as zero, and zeros are dropped); the k − 1 p-values are adjusted together
      with Holm's method.
    - A new rank starts below position i exactly when the adjusted p-value is below alpha
      (0.05 by default) AND the lower entry is worse in the paired sense: the sum of the signed
      ranks of d = lower − upper (zeros dropped) is positive. Otherwise the two share a rank
      group.
    - Competition ranks: a group that starts at position i (0-based) has rank i + 1 for all its
      members ("1, =2, =2, 4").

    Only neighbours are tested. With 10 episodes the exact Wilcoxon p-value cannot go below
    2/1024 ≈ 0.002, so Holm over all k(k − 1)/2 pairs of 8 or more entries (28 tests: the
    smallest adjusted value is 28·2/1024 ≈ 0.055) could never reject anything. Testing the
    k − 1 neighbours keeps the family small enough that a difference seen in every one of 10
    episodes is significant for up to 26 entries (25·2/1024 ≈ 0.049). Ties are therefore
    chained: A ties B and B ties C puts all three in one group even where A and C alone would
    be told apart.

    Args:
        scores: entry name -> shape (n,) per-episode scores (finite, lower is better); every
            entry has the same n >= 1 episodes in the same episode order.
        alpha: the family-wise significance level, in (0, 1].
        rtol: relative tolerance below which a paired difference counts as zero, >= 0.

    Returns:
        One `RankedEntry` per entry, in the order above; [] for no entries.

    Raises:
        ValueError: alpha is outside (0, 1], the entries have different numbers of episodes
            or none, or a score is not finite.
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"tied_ranks: alpha must be in (0, 1], got {alpha}")
    names = list(scores)
    if not names:
        return []
    arrays = [np.asarray(scores[name], dtype=np.float64) for name in names]
    for name, x in zip(names, arrays, strict=True):
        if x.ndim != 1 or x.size == 0 or x.size != arrays[0].size:
            raise ValueError(f"tied_ranks: every entry needs the same number (>= 1) of episode "
                             f"scores; {names[0]!r} has {arrays[0].size}, {name!r} has "
                             f"shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"tied_ranks: {name!r} has a non-finite score")
    medians = [float(np.median(x)) for x in arrays]
    means = [float(np.mean(x)) for x in arrays]
    order = sorted(range(len(names)), key=lambda i: (medians[i], means[i], i))
    raw = [paired_pvalue(arrays[lower], arrays[upper], rtol=rtol)
           for upper, lower in pairwise(order)]
    adjusted = holm(raw)
    starts = [0]
    for i, (upper, lower) in enumerate(pairwise(order)):
        if adjusted[i] < alpha and signed_rank_sum(arrays[lower], arrays[upper],
                                                   rtol=rtol) > 0:
            starts.append(i + 1)
    bounds = [*starts, len(order)]
    out = []
    for start, stop in pairwise(bounds):
        for pos in range(start, stop):
            i = order[pos]
            last = pos == len(order) - 1
            out.append(RankedEntry(name=names[i], rank=start + 1, tied=stop - start > 1,
                                   median=medians[i], p_next=None if last else adjusted[pos],
                                   p_next_raw=None if last else raw[pos]))
    return out


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks along the last axis, from 1 for the smallest, ties sharing their average rank.

    rank_e = #{j: x_j < x_e} + (#{j: x_j = x_e} + 1)/2, which equals
    ``scipy.stats.rankdata(x, method="average", axis=-1)`` exactly (the values are integers
    or halves) without a Python loop over the leading axes.

    Args:
        x: shape (..., k), no NaN (±inf rank as the extremes, equal infinities tie).

    Returns:
        shape (..., k), the ranks, float64 in [1, k].
    """
    less = np.count_nonzero(x[..., None, :] < x[..., :, None], axis=-1)
    equal = np.count_nonzero(x[..., None, :] == x[..., :, None], axis=-1)
    return less + (equal + 1) / 2


def _medians(x: np.ndarray) -> np.ndarray:
    """np.median(x, axis=-1), bit for bit, several times faster on many short rows.

    Args:
        x: shape (..., n), n >= 1.

    Returns:
        shape (...), the middle value, or the mean (a + b)/2 of the two middle values.
    """
    n = x.shape[-1]
    s = np.sort(x, axis=-1)
    if n % 2:
        return s[..., n // 2]
    return (s[..., n // 2 - 1] + s[..., n // 2]) / 2


def mean_rank_interval(scores: Mapping[str, Mapping[str, Sequence[float]]], *,
                       n_resamples: int = 1000, seed: int = 0,
                       confidence: float = 0.95) -> dict[str, Interval]:
    """Each entry's mean rank over the scenarios, with a two-level bootstrap interval.

    An entry's rank in a scenario is its rank by median score among that scenario's entries
    (1 is best; exactly equal medians share their average rank, as
    ``scipy.stats.rankdata(method="average")``); the estimate is its mean over the scenarios.
    The interval is the percentile bootstrap interval of that mean: each of `n_resamples`
    replicates draws as many scenarios as there are with replacement and, within each drawn
    scenario, its episode indices with replacement (the same indices for every entry, which
    keeps the episodes paired), and recomputes the mean rank. The draws come from
    `numpy.random.default_rng(seed)`: the same scores and seed give bit-identical intervals.

    Args:
        scores: scenario -> (entry -> shape (n_s,) per-episode scores, lower is better, no
            NaN; +inf ranks last). Every scenario has the same entries; within a scenario
            every entry has the same n_s >= 1 episodes in the same order (n_s may differ
            between scenarios).
        n_resamples: bootstrap replicates, >= 1.
        seed: the seed of the resampling generator.
        confidence: the interval's confidence level, in (0, 1).

    Returns:
        entry -> Interval(mean rank, low, high), in the first scenario's entry order; ranks
        are in [1, k] for k entries.

    Raises:
        ValueError: no scenarios or entries, scenarios with different entries, entries of a
            scenario with different numbers of episodes or none, a NaN score, n_resamples < 1
            or confidence outside (0, 1).
    """
    if n_resamples < 1:
        raise ValueError(f"mean_rank_interval: n_resamples must be >= 1, got {n_resamples}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"mean_rank_interval: confidence must be in (0, 1), got {confidence}")
    scenarios, entries = scenario_entries(scores, "mean_rank_interval")
    tables = []  # per scenario: shape (k, n_s)
    for s in scenarios:
        rows = [np.asarray(scores[s][e], dtype=np.float64) for e in entries]
        if any(r.ndim != 1 or r.size == 0 or r.size != rows[0].size for r in rows):
            raise ValueError(f"mean_rank_interval: in scenario {s!r} every entry needs the "
                             f"same number (>= 1) of episode scores")
        table = np.stack(rows)
        if np.any(np.isnan(table)):
            raise ValueError(f"mean_rank_interval: scenario {s!r} has a NaN score")
        tables.append(table)
    n_scen, k = len(tables), len(entries)
    estimate = average_ranks(np.stack([_medians(t) for t in tables])).mean(axis=0)

    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, n_scen, size=(n_resamples, n_scen)).reshape(-1)
    ranks = np.empty((drawn.size, k))
    episodes = np.array([t.shape[1] for t in tables])
    for n in np.unique(episodes):  # scenarios with n episodes are resampled together
        members = np.flatnonzero(episodes == n)
        stacked = np.stack([tables[i] for i in members])  # (m, k, n)
        local = np.full(n_scen, -1)
        local[members] = np.arange(members.size)
        slots = np.flatnonzero(local[drawn] >= 0)
        picks = rng.integers(0, n, size=(slots.size, 1, n))
        resampled = np.take_along_axis(stacked[local[drawn[slots]]], picks, axis=-1)
        ranks[slots] = average_ranks(_medians(resampled))
    means = ranks.reshape(n_resamples, n_scen, k).mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2, 1.0 - alpha / 2], axis=0)
    return {e: Interval(float(estimate[j]), float(low[j]), float(high[j]))
            for j, e in enumerate(entries)}
