"""Statistics for the leaderboard and sweeps: intervals, paired tests, tied ranks, profiles."""

from __future__ import annotations

from fjmj.stats.intervals import Z95, Interval, median_interval, rate, wilson
from fjmj.stats.multiple import holm
from fjmj.stats.paired import paired_pvalue, signed_rank_sum
from fjmj.stats.profiles import performance_profile
from fjmj.stats.ranking import RANK_RULE, RankedEntry, average_ranks, mean_rank_interval, tied_ranks

__all__ = [
    "RANK_RULE",
    "Z95",
    "Interval",
    "RankedEntry",
    "average_ranks",
    "holm",
    "mean_rank_interval",
    "median_interval",
    "paired_pvalue",
    "performance_profile",
    "rate",
    "signed_rank_sum",
    "tied_ranks",
    "wilson",
]
