"""Multiple comparisons: Holm's step-down adjustment of a family of p-values."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input order.

    With the m p-values sorted ascending, p_(1) <= … <= p_(m), the adjusted value of p_(i) is
    max over j <= i of (m − j + 1)·p_(j), capped at 1 (Holm 1979). Rejecting the hypotheses
    whose adjusted value is below α controls the family-wise error rate at α under any
    dependence between the tests. Equal p-values keep their input order (stable sort), which
    does not change the result.

    Args:
        pvalues: shape (m,), each in [0, 1].

    Returns:
        The m adjusted p-values, each in [0, 1] and >= its raw value; [] for no p-values.

    Raises:
        ValueError: a p-value is outside [0, 1] or NaN.
    """
    p = np.asarray(pvalues, dtype=np.float64).reshape(-1)
    if p.size == 0:
        return []
    if not np.all((p >= 0.0) & (p <= 1.0)):
        raise ValueError(f"holm: p-values must be in [0, 1], got {p.tolist()}")
    m = p.size
    order = np.argsort(p, kind="stable")
    stepped = np.maximum.accumulate(p[order] * np.arange(m, 0, -1, dtype=np.float64))
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(stepped, 1.0)
    return adjusted.tolist()
