"""References and constraint bounds: analytic derivatives against finite differences."""

import numpy as np
import pytest

from fjmj import constraints, references

REFS = [
    references.Sine(n=2, amplitude=[0.5, 0.3], frequency=[1.0, 2.0], phase=0.3, offset=0.1),
    references.MultiSine(n=2, amplitudes=[[0.5, 0.2], [0.1, 0.3]],
                         frequencies=[[1.0, 0.5], [3.0, 2.0]], phases=[[0, 1], [2, 3]]),
    references.QuinticStep(n=2, start=0.0, end=[0.5, -0.5], t0=1.0, duration=2.0),
    references.ConstantReference(n=2, value=[0.2, -0.1]),
]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_each_derivative_is_the_rate_of_the_previous(ref):
    """Central difference with h = 1e-5 s: truncation h²/6 |x⁽ᵏ⁺³⁾| ≲ 1e-8 for these
    frequencies (≤ 3 rad/s), rounding eps|x⁽ᵏ⁾|/h ≲ 1e-9; tolerance 1e-6 of the scale."""
    h = 1e-5
    for t in np.linspace(0.1, 5.0, 23):
        if isinstance(ref, references.QuinticStep) and min(abs(t - 1.0), abs(t - 3.0)) < 1e-3:
            continue  # the 3rd and 4th derivatives jump at the ends of the quintic
        d0, dp, dm = ref.derivatives(t), ref.derivatives(t + h), ref.derivatives(t - h)
        fd = (dp[:-1] - dm[:-1]) / (2 * h)
        scale = max(1.0, np.abs(d0).max())
        np.testing.assert_allclose(d0[1:], fd, rtol=0, atol=1e-6 * scale)


def test_quintic_reaches_its_end_smoothly():
    q = REFS[2]
    np.testing.assert_array_equal(q.derivatives(0.0)[0], [0.0, 0.0])
    np.testing.assert_allclose(q.derivatives(10.0)[0], [0.5, -0.5], rtol=0, atol=1e-15)
    np.testing.assert_allclose(q.derivatives(3.0)[1:3], 0.0, atol=1e-12)


def test_funnel_derivatives_and_margins():
    f = constraints.ExponentialFunnel(n=2, initial=5.0, final=1.0, rate=0.5)
    h = 1e-5
    for t in (0.0, 1.0, 4.0):
        b, bp, bm = f.evaluate(t), f.evaluate(t + h), f.evaluate(t - h)
        np.testing.assert_allclose(b.d_upper, (bp.upper - bm.upper) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(b.dd_lower, (bp.d_lower - bm.d_lower) / (2 * h), atol=1e-8)
    b = constraints.ConstantBounds(n=1, lower=2.0, upper=3.0).evaluate(0.0)
    vals = np.array([[0.0], [2.5], [-1.5], [-2.5]])
    np.testing.assert_array_equal(constraints.margins(vals, b)[:, 0], [2.0, 0.5, 0.5, -0.5])
    with pytest.raises(ValueError, match="every bound must be finite and > 0"):
        constraints.ConstantBounds(n=2, lower=0.0)
