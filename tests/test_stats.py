"""fjmj.stats: Wilson and bootstrap intervals, the paired test, Holm, tied ranks, profiles.

Tolerances: closed-form arithmetic is compared at 1e-12 relative (a handful of float operations
in a different order, each rounding by at most 1.1e-16 relative); results that come from the
same computation, or that are exact in binary (dyadic p-values, sums of half-integer ranks),
are compared for equality.
"""

import math

import numpy as np
import pytest
import scipy.stats

from fjmj.stats import (
    Z95,
    Interval,
    RankedEntry,
    average_ranks,
    holm,
    mean_rank_interval,
    median_interval,
    paired_pvalue,
    performance_profile,
    rate,
    signed_rank_sum,
    tied_ranks,
    wilson,
)

REL = 1e-12  # closed-form arithmetic, see the module docstring
ALL_ONE_SIGN_10 = 2 / 1024  # exact two-sided Wilcoxon p of 10 differences of one sign


# --- Wilson and rates ---------------------------------------------------------------------


def _wilson_by_hand(k: int, n: int, z: float) -> tuple[float, float]:
    """The roots of (k/n − π)² = z² π (1 − π) / n, written as (2k + z² ± z√(z² + 4k(n−k)/n))
    / (2(n + z²)): an algebraically equal but differently arranged form of `wilson`."""
    root = z * math.sqrt(z * z + 4 * k * (n - k) / n)
    return (2 * k + z * z - root) / (2 * (n + z * z)), (2 * k + z * z + root) / (2 * (n + z * z))


def test_z95_is_the_normal_quantile():
    # Φ⁻¹(0.975) to the last bit scipy's ndtri gives; 1e-15 covers one ulp of either side.
    assert Z95 == pytest.approx(scipy.stats.norm.ppf(0.975), rel=1e-15)


@pytest.mark.parametrize(("k", "n"), [(1, 10), (3, 10), (5, 10), (9, 10), (81, 263), (7, 1000)])
def test_wilson_matches_the_closed_form(k, n):
    low, high = wilson(k, n)
    expected = _wilson_by_hand(k, n, Z95)
    assert low == pytest.approx(expected[0], rel=REL)
    assert high == pytest.approx(expected[1], rel=REL)


def test_wilson_matches_newcombe_1998():
    # Newcombe (1998), "Two-sided confidence intervals for the single proportion", Stat. Med.
    # 17:857, example 81/263: the score interval 0.2553 to 0.3662 (4 decimals published).
    low, high = wilson(81, 263)
    assert (round(low, 4), round(high, 4)) == (0.2553, 0.3662)


def test_wilson_at_zero_and_n_stays_in_the_unit_interval_without_collapsing():
    n = 10
    low, high = wilson(0, n)
    # center − half is 0 in exact arithmetic: at most a few ulps of 0.28 off before the clamp.
    assert low == pytest.approx(0.0, abs=1e-15)
    assert low >= 0.0
    assert high == pytest.approx(Z95**2 / (n + Z95**2), rel=REL)  # the k = 0 closed form
    low, high = wilson(n, n)
    assert low == pytest.approx(n / (n + Z95**2), rel=REL)
    assert high == pytest.approx(1.0, abs=1e-15)
    assert high <= 1.0
    assert low < high  # not degenerate


def test_wilson_none_without_trials_and_bad_k_raises():
    assert wilson(0, 0) is None
    with pytest.raises(ValueError, match=r"^wilson: expected 0 <= k <= n, got k = 11, n = 10$"):
        wilson(11, 10)
    with pytest.raises(ValueError, match=r"^wilson: expected 0 <= k <= n, got k = -1, n = 10$"):
        wilson(-1, 10)


def test_rate():
    assert rate(3, 10) == Interval(0.3, *wilson(3, 10))  # the same computation: equal bits
    assert rate(0, 0) == Interval(None)
    with pytest.raises(ValueError, match=r"^rate: expected n >= 0, got n = -1$"):
        rate(0, -1)
    with pytest.raises(ValueError, match=r"^wilson: expected 0 <= k <= n"):
        rate(4, 3)


def test_interval_text():
    assert Interval(0.0252, 0.0241, 0.0263).text() == "0.0252 [0.0241, 0.0263]"
    assert Interval(1.5).text() == "1.5"
    assert Interval(1.5, 1.0).text() == "1.5"  # one bound is no interval
    assert Interval(None).text() == "n/a"
    assert rate(1, 3).text(".2f") == "0.33 [0.06, 0.79]"


# --- median_interval ----------------------------------------------------------------------


def _sample(n: int = 20) -> np.ndarray:
    return np.random.default_rng(7).lognormal(mean=-3.0, sigma=0.5, size=n)


def test_median_interval_is_reproducible_and_contains_the_median():
    x = _sample()
    first = median_interval(x, seed=3)
    assert first == median_interval(list(x), seed=3)  # same bits, from a list or an array
    assert first.estimate == float(np.median(x))  # the same numpy call
    assert first.low <= first.estimate <= first.high
    assert first.low < first.high
    # The percentile bounds of a median are (near) order statistics of the sample: with the
    # default 9999 resamples their Monte Carlo error is below the spacing of those, so the seed
    # shows in the bounds only with fewer resamples.
    few = [median_interval(x, seed=seed, n_resamples=999) for seed in (0, 1)]
    assert few[0].estimate == few[1].estimate == first.estimate
    assert (few[0].low, few[0].high) != (few[1].low, few[1].high)


def test_median_interval_is_scipys_percentile_bootstrap():
    x = _sample()
    ci = scipy.stats.bootstrap((x,), np.median, n_resamples=999, vectorized=True, axis=-1,
                               confidence_level=0.9, method="percentile",
                               rng=np.random.default_rng(5)).confidence_interval
    got = median_interval(x, confidence=0.9, n_resamples=999, seed=5)
    assert (got.low, got.high) == (float(ci.low), float(ci.high))  # the same call: equal bits


def test_median_interval_degenerate_cases_and_dropped_values():
    assert median_interval([]) == Interval(None)
    assert median_interval([None, math.nan, math.inf]) == Interval(None)
    assert median_interval([0.25]) == Interval(0.25)
    assert median_interval([0.25, None, math.nan]) == Interval(0.25)
    assert median_interval([0.5] * 7) == Interval(0.5, 0.5, 0.5)
    x = _sample()
    with_gaps = [*x[:10], None, math.nan, -math.inf, *x[10:]]
    assert median_interval(with_gaps, seed=1) == median_interval(x, seed=1)


def test_median_interval_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"^median_interval: confidence must be in \(0, 1\)"):
        median_interval([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match=r"^median_interval: n_resamples must be >= 1, got 0$"):
        median_interval([1.0, 2.0], n_resamples=0)


# --- paired_pvalue and signed_rank_sum ----------------------------------------------------


@pytest.mark.parametrize("n", [10, 30, 80])  # exact (n <= 50) and normal approximation
def test_paired_pvalue_is_scipys_wilcoxon_without_zeros_or_ties(n):
    rng = np.random.default_rng(n)
    a = rng.normal(1.0, 0.1, n)
    b = a + rng.normal(0.02, 0.05, n)  # continuous: no zeros, no ties
    expected = scipy.stats.wilcoxon(a, b).pvalue  # scipy's "auto" is exact here for n <= 50
    assert paired_pvalue(a, b) == pytest.approx(expected, rel=0, abs=1e-15)


def test_paired_pvalue_with_tied_magnitudes_uses_the_normal_approximation():
    a = np.arange(1.0, 11.0)
    b = a - np.array([1.0, 1.0, 2.0, 2.0, -3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    expected = scipy.stats.wilcoxon(a - b, method="asymptotic").pvalue
    assert paired_pvalue(a, b) == pytest.approx(expected, rel=0, abs=1e-15)


def test_paired_pvalue_of_ten_differences_of_one_sign_is_2_over_1024():
    a = np.linspace(1.0, 2.0, 10)
    b = a + np.linspace(0.01, 0.1, 10)
    assert paired_pvalue(a, b) == ALL_ONE_SIGN_10  # dyadic: exact
    assert paired_pvalue(b, a) == ALL_ONE_SIGN_10


def test_paired_pvalue_counts_differences_below_rtol_as_zero():
    rng = np.random.default_rng(0)
    a = rng.uniform(1.0, 2.0, 10)
    assert paired_pvalue(a, a * (1 + 1e-12)) == 1.0  # identical within rounding
    assert paired_pvalue(a, a) == 1.0
    assert paired_pvalue(a, a * (1 + 1e-12), rtol=0.0) == ALL_ONE_SIGN_10  # without the rule
    # Mixed: the four near-equal pairs drop out, the test runs on the other six.
    b = a.copy()
    b[:4] *= 1 + 1e-12
    b[4:] += np.linspace(0.1, 0.6, 6)
    assert paired_pvalue(a, b) == scipy.stats.wilcoxon(a[4:] - b[4:]).pvalue
    assert paired_pvalue(a, b) == 2 / 64


def test_paired_pvalue_bad_input_raises():
    with pytest.raises(ValueError, match=r"^paired_pvalue: a and b must have the same length "
                                         r"\(paired samples\), got 3 and 4$"):
        paired_pvalue([1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match=r"^paired_pvalue: a and b must be finite$"):
        paired_pvalue([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"^paired_pvalue: needs at least one pair, got none$"):
        paired_pvalue([], [])


def test_signed_rank_sum():
    a = np.array([1.0, 2.0, 0.0, 0.0, 5.0])
    b = np.array([0.0, 0.0, 3.0, 3.0, 5.0 * (1 + 1e-12)])
    # a − b = [1, 2, −3, −3, ≈−5e-12]: the last is within rtol, so zero and dropped; ranks of
    # |d| 1, 2, 3.5, 3.5 (ties averaged): 1 + 2 − 3.5 − 3.5 = −4, exact in binary.
    assert signed_rank_sum(a, b) == -4.0
    assert signed_rank_sum(b, a) == 4.0
    assert signed_rank_sum(a, a) == 0.0


# --- holm ---------------------------------------------------------------------------------


def test_holm_hand_worked():
    # Sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 -> running max 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02], rel=REL)
    assert holm([]) == []
    assert holm([0.2]) == [0.2]


def test_holm_is_monotone_capped_and_never_below_the_raw_p():
    p = np.random.default_rng(2).uniform(0.0, 0.3, 12)
    adjusted = np.array(holm(p))
    order = np.argsort(p)
    assert np.all(np.diff(adjusted[order]) >= 0)
    assert np.all(adjusted >= p)
    assert np.all(adjusted <= 1.0)
    assert holm([0.5, 0.6, 0.7]) == [1.0, 1.0, 1.0]  # 1.5, 1.2, 0.7 -> running max, cap


def test_holm_bad_p_raises():
    with pytest.raises(ValueError, match=r"^holm: p-values must be in \[0, 1\]"):
        holm([0.1, 1.5])
    with pytest.raises(ValueError, match=r"^holm: p-values must be in \[0, 1\]"):
        holm([math.nan])


# --- tied_ranks ---------------------------------------------------------------------------

BASE = np.linspace(1.0, 2.0, 10)  # 10 episodes of varying difficulty
JITTER = np.linspace(0.10, 0.19, 10)  # distinct, positive: no ties among |d|
# Chain steps: five large + and five small − differences, W+ = 40, W− = 15: p = 0.2324 alone.
STEP_1 = np.array([3.0, 3.1, 3.2, 3.3, 3.4, -1.0, -1.1, -1.2, -1.3, -1.4])
STEP_2 = np.array([-1.01, -1.03, -1.05, -1.07, -1.09, 3.02, 3.04, 3.06, 3.08, 3.10])


def _view(ranked: list[RankedEntry]) -> list[tuple[str, int, bool]]:
    return [(e.name, e.rank, e.tied) for e in ranked]


def test_identical_entries_tie():
    ranked = tied_ranks({"A": BASE, "B": BASE.copy()})
    assert _view(ranked) == [("A", 1, True), ("B", 1, True)]
    assert ranked[0].p_next == ranked[0].p_next_raw == 1.0
    assert ranked[1].p_next is None and ranked[1].p_next_raw is None


def test_better_in_every_episode_ranks_first_alone():
    ranked = tied_ranks({"worse": BASE + JITTER, "better": BASE})
    assert _view(ranked) == [("better", 1, False), ("worse", 2, False)]
    assert ranked[0].p_next_raw == ranked[0].p_next == ALL_ONE_SIGN_10  # Holm over 1 test
    assert ranked[0].median == float(np.median(BASE))
    assert ranked[1].median == float(np.median(BASE + JITTER))


def test_ties_chain_through_neighbours():
    a, b = BASE + 10, BASE + 10 + STEP_1
    c = b + STEP_2
    assert paired_pvalue(c, a) == ALL_ONE_SIGN_10  # a and c alone would be told apart ...
    ranked = tied_ranks({"C": c, "A": a, "B": b})
    assert [e.p_next_raw for e in ranked[:2]] == [0.232421875, 0.232421875]  # 238/1024
    assert [e.p_next for e in ranked[:2]] == [0.46484375, 0.46484375]  # Holm, m = 2
    # ... but neither neighbour step is significant, so all three share rank 1.
    assert _view(ranked) == [("A", 1, True), ("B", 1, True), ("C", 1, True)]


def test_competition_ranks_one_eq2_eq2_four():
    a = BASE
    b = a + 5 + JITTER  # worse than a in every episode
    c = b + STEP_1  # not told apart from b
    d = c + 5 + JITTER  # worse than c in every episode
    ranked = tied_ranks({"D": d, "C": c, "B": b, "A": a})
    assert _view(ranked) == [("A", 1, False), ("B", 2, True), ("C", 2, True), ("D", 4, False)]
    # Holm over 3: 2/1024·3 and max(2/1024·2, that) for the two one-sign steps.
    assert [e.p_next for e in ranked[:3]] == pytest.approx([6 / 1024, 238 / 1024, 6 / 1024],
                                                           rel=REL)
    assert ranked[3].p_next is None


def test_the_given_order_breaks_exact_ties_not_the_names():
    rng = np.random.default_rng(1)
    # Same median and mean (permutations of one sample), given in reverse alphabetical order.
    scores = {name: rng.permutation(BASE) for name in ("zulu", "yankee", "xray")}
    assert [e.name for e in tied_ranks(scores)] == ["zulu", "yankee", "xray"]
    assert [e.rank for e in tied_ranks(scores)] == [1, 1, 1]
    # The mean breaks a tie of medians before the given order does.
    high_tail = BASE.copy()
    high_tail[-1] += 1.0  # same median, larger mean
    assert [e.name for e in tied_ranks({"zulu": high_tail, "alpha": BASE})] == ["alpha", "zulu"]


def test_a_significant_difference_against_the_median_order_does_not_split():
    upper = np.arange(1.0, 11.0)
    # Eight episodes better, two (those at the median) slightly worse: the median rises from
    # 5.5 to 5.515 while the signed-rank sum of lower − upper is −(55 − 3) = −49 < 0.
    lower = upper + np.array([-0.3, -0.4, -0.5, -0.6, 0.01, 0.02, -0.7, -0.8, -0.9, -0.25])
    assert signed_rank_sum(lower, upper) == -49.0
    ranked = tied_ranks({"lower": lower, "upper": upper})
    assert [e.name for e in ranked] == ["upper", "lower"]  # the median order
    assert ranked[0].p_next == 10 / 1024 < 0.05  # W+ = 3: 5 of 1024 sign patterns, two-sided
    assert _view(ranked) == [("upper", 1, True), ("lower", 1, True)]


def test_tied_ranks_bad_input_raises():
    assert tied_ranks({}) == []
    with pytest.raises(ValueError, match=r"^tied_ranks: every entry needs the same number "
                                         r"\(>= 1\) of episode scores; 'A' has 10, 'B' has "
                                         r"shape \(9,\)$"):
        tied_ranks({"A": BASE, "B": BASE[:9]})
    with pytest.raises(ValueError, match=r"^tied_ranks: 'B' has a non-finite score$"):
        tied_ranks({"A": BASE, "B": np.full(10, math.inf)})
    with pytest.raises(ValueError, match=r"^tied_ranks: alpha must be in \(0, 1\], got 0$"):
        tied_ranks({"A": BASE}, alpha=0)


# --- average_ranks and mean_rank_interval -------------------------------------------------


def test_average_ranks_equals_rankdata():
    x = np.random.default_rng(3).integers(0, 4, size=(200, 7)).astype(float)  # many ties
    x[0, 0] = math.inf
    assert np.array_equal(average_ranks(x), scipy.stats.rankdata(x, method="average", axis=-1))


def _suite(n_scenarios=6, offsets=(0.0, 0.4, 0.8, 1.2), episodes=(10,)) -> dict:
    rng = np.random.default_rng(11)
    return {f"s{i}": {f"e{j}": rng.normal(off, 1.0, episodes[i % len(episodes)])
                      for j, off in enumerate(offsets)}
            for i in range(n_scenarios)}


def _mean_rank_reference(scores, *, n_resamples, seed, confidence):
    """A readable twin of `mean_rank_interval`: one scenario draw at a time, scipy's rankdata
    and np.median, and the same random draws (scenarios for all replicates first, then the
    episode indices for each episode count in increasing order, slot by slot)."""
    scenarios = list(scores)
    entries = list(scores[scenarios[0]])
    table = {s: np.array([scores[s][e] for e in entries]) for s in scenarios}
    estimate = np.mean([scipy.stats.rankdata(np.median(table[s], axis=1)) for s in scenarios],
                       axis=0)
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, len(scenarios), size=(n_resamples, len(scenarios)))
    ranks = np.empty((n_resamples, len(scenarios), len(entries)))
    for n in sorted({t.shape[1] for t in table.values()}):
        slots = [(r, j) for r in range(n_resamples) for j in range(len(scenarios))
                 if table[scenarios[drawn[r, j]]].shape[1] == n]
        picks = rng.integers(0, n, size=(len(slots), 1, n))
        for (r, j), pick in zip(slots, picks, strict=True):
            episodes = table[scenarios[drawn[r, j]]][:, pick[0]]
            ranks[r, j] = scipy.stats.rankdata(np.median(episodes, axis=1))
    means = ranks.mean(axis=1)
    low, high = np.quantile(means, [(1 - confidence) / 2, (1 + confidence) / 2], axis=0)
    return {e: Interval(float(estimate[i]), float(low[i]), float(high[i]))
            for i, e in enumerate(entries)}


def test_mean_rank_interval_equals_its_readable_twin():
    scores = _suite(n_scenarios=5, episodes=(10, 6))  # two episode counts
    scores["s0"]["e3"] = scores["s0"]["e2"].copy()  # exact ties in one scenario
    got = mean_rank_interval(scores, n_resamples=60, seed=2, confidence=0.9)
    # Same draws, exact half-integer ranks, the same means and quantiles: equal bits.
    assert got == _mean_rank_reference(scores, n_resamples=60, seed=2, confidence=0.9)


def test_mean_rank_interval_is_deterministic_and_contains_the_estimate():
    scores = _suite(n_scenarios=20)
    first = mean_rank_interval(scores, seed=5)
    assert first == mean_rank_interval(scores, seed=5)
    assert first != mean_rank_interval(scores, seed=6)
    assert list(first) == ["e0", "e1", "e2", "e3"]
    # Resampling episodes blurs the medians and pulls replicate ranks toward the middle, so a
    # percentile interval need not contain the estimate in general; with these well separated
    # entries it does.
    for interval in first.values():
        assert interval.low <= interval.estimate <= interval.high
        assert 1.0 <= interval.low and interval.high <= 4.0
    e3 = first["e3"]  # the estimate can sit on a bound: 78/20, with 3.35 below it
    assert (e3.estimate, e3.low, e3.high) == pytest.approx((3.9, 3.35, 3.9), rel=REL)


def test_a_dominant_entry_has_mean_rank_one_and_ties_average():
    scores = _suite()
    for table in scores.values():
        table["best"] = np.min(list(table.values()), axis=0) - 1.0  # best in every episode
        table["twin"] = table["best"].copy()
        table["solo"] = table["best"] - 1.0  # better still in every episode
    got = mean_rank_interval(scores, n_resamples=200)
    assert got["solo"] == Interval(1.0, 1.0, 1.0)
    assert got["best"] == got["twin"] == Interval(2.5, 2.5, 2.5)  # ranks 2 and 3 averaged


def test_mean_rank_interval_bad_input_raises():
    scores = _suite(n_scenarios=2)
    del scores["s1"]["e3"]
    with pytest.raises(ValueError, match=r"^mean_rank_interval: scenario 's1' has entries "):
        mean_rank_interval(scores)
    with pytest.raises(ValueError, match=r"^mean_rank_interval: no scenarios$"):
        mean_rank_interval({})
    bad = _suite(n_scenarios=1)
    bad["s0"]["e0"] = bad["s0"]["e0"][:5]
    with pytest.raises(ValueError, match=r"^mean_rank_interval: in scenario 's0' every entry "):
        mean_rank_interval(bad)


# --- performance_profile ------------------------------------------------------------------


def test_performance_profile_hand_computed():
    values = {
        "s1": {"A": 1.0, "B": 2.0, "C": math.inf},  # ratios 1, 2, inf
        "s2": {"A": 0.0, "B": 0.0, "C": 3.0},  # best cost 0: ratios 1, 1, inf
        "s3": {"A": 4.0, "B": 2.0, "C": 3.0},  # ratios 2, 1, 1.5
    }
    taus, rho = performance_profile(values)
    assert taus.tolist() == [1.0, 1.5, 2.0]  # 3/2 and 4/2 are exact in binary
    assert list(rho) == ["A", "B", "C"]
    assert rho["A"].tolist() == [2 / 3, 2 / 3, 1.0]  # counts / 3, the same division: equal
    assert rho["B"].tolist() == [2 / 3, 2 / 3, 1.0]
    assert rho["C"].tolist() == [0.0, 1 / 3, 1 / 3]


def test_a_scenario_every_entry_failed_counts_in_the_denominator():
    taus, rho = performance_profile({"s1": {"A": 2.0, "B": math.inf},
                                     "s2": {"A": math.inf, "B": math.inf}})
    assert taus.tolist() == [1.0]
    assert rho["A"].tolist() == [0.5]
    assert rho["B"].tolist() == [0.0]


def test_performance_profile_bad_input_raises():
    with pytest.raises(ValueError, match=r"^performance_profile: no scenarios$"):
        performance_profile({})
    with pytest.raises(ValueError, match=r"^performance_profile: scenario 's1': costs must be "
                                         r">= 0 or inf, got \[-1.0, 1.0\]$"):
        performance_profile({"s1": {"A": -1.0, "B": 1.0}})
    with pytest.raises(ValueError, match=r"^performance_profile: scenario 's2' has entries"):
        performance_profile({"s1": {"A": 1.0}, "s2": {"B": 1.0}})
