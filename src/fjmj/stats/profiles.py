"""Dolan–Moré performance profiles of entries over a set of scenarios."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from fjmj.stats.tables import scenario_entries


def performance_profile(values: Mapping[str, Mapping[str, float]]
                        ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Dolan–Moré performance profiles: for each entry, the fraction of scenarios it solves
    within a factor τ of the best entry there.

    In each scenario s, entry e's ratio is r_se = c_se / min_e' c_se' for the costs c (lower is
    better, math.inf for a failure). When the best cost is 0, entries with cost 0 get ratio 1
    and the others inf; when every entry failed (all costs inf) every ratio is inf, and the
    scenario still counts in the denominator. ρ_e(τ) = #{s: r_se <= τ} / #scenarios
    (Dolan & Moré 2002, "Benchmarking optimization software with performance profiles").

    Args:
        values: scenario -> (entry -> cost >= 0 or math.inf); every scenario has the same
            entries.

    Returns:
        (taus, rho): taus, shape (m,), the sorted distinct finite ratios, starting with 1.0
        (1.0 alone when no scenario has a finite cost); rho, entry -> shape (m,), ρ_e at each
        τ, non-decreasing in [0, 1], in the first scenario's entry order. ρ_e is a step
        function, constant between consecutive taus and equal to rho[e][-1] beyond the last.

    Raises:
        ValueError: no scenarios or entries, scenarios with different entries, or a cost that
            is negative or NaN.
    """
    scenarios, entries = scenario_entries(values, "performance_profile")
    ratios = np.empty((len(scenarios), len(entries)))
    for i, s in enumerate(scenarios):
        row = values[s]
        cost = np.array([row[e] for e in entries], dtype=np.float64)
        if np.any(np.isnan(cost)) or np.any(cost < 0):
            raise ValueError(f"performance_profile: scenario {s!r}: costs must be >= 0 or "
                             f"inf, got {cost.tolist()}")
        best = cost.min()
        if math.isinf(best):
            ratios[i] = math.inf
        elif best == 0.0:
            ratios[i] = np.where(cost == 0.0, 1.0, math.inf)
        else:
            ratios[i] = cost / best
    finite = ratios[np.isfinite(ratios)]
    taus = np.unique(np.concatenate([[1.0], finite]))
    counts = np.count_nonzero(ratios[:, :, None] <= taus, axis=0)  # (entries, m)
    return taus, {e: counts[j] / len(scenarios) for j, e in enumerate(entries)}
