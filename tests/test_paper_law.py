"""The paper's law: SDF dynamics (7), stiff filters (9), initial state, purity, conditions."""

import numpy as np
import pytest

from fjmj import dynamics as dyn
from fjmj.constraints import ConstantBounds, ExponentialFunnel, constrained_quantities
from fjmj.controllers import paper
from fjmj.params import paper_2link
from fjmj.references import Sine

from .conftest import EPS

P = paper_2link()
MODEL = dyn.ChainModel.from_params(P)
REF = Sine(n=2, amplitude=0.5, frequency=1.0)


def test_transformed_dynamics_eq7_matches_finite_difference_of_s():
    """ṡ from eq. (7) against a central difference of s along the plant, with shrinking bounds."""
    funnel = ExponentialFunnel(n=2, initial=5.0, final=2.0, rate=0.7)
    rng = np.random.default_rng(0)
    h = 1e-5
    for _ in range(20):
        x = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-1.5, 1.5, 2),
                            rng.uniform(-1, 1, 2), rng.uniform(-1.5, 1.5, 2)])
        t = rng.uniform(0, 3)
        u, d = rng.normal(0, 3, 2), rng.normal(0, 1, 2)

        def s_at(tt, xx):
            b = funnel.evaluate(tt)
            return paper.sdf(constrained_quantities(xx, REF.derivatives(tt)[0], 2), b).s

        def central(step, x=x, u=u, d=d, t=t):
            xp = dyn.rk4_step(MODEL, x, u, d, step)
            xm = dyn.rk4_step(MODEL, x, u, d, -step)
            return (s_at(t + step, xp) - s_at(t - step, xm)) / (2 * step)

        # Richardson-extrapolated central difference: O(h⁴) truncation. The stiff spring makes
        # the state's 4th derivative ~1e5, so a plain central difference is off by ~1e-3 at
        # h = 1e-5; extrapolated, the error measured ~2e-9 (scaling as h⁴), rounding ~1e-10.
        fd = (4 * central(h / 2) - central(h)) / 3
        rates = paper.transformed_rates(x, REF.derivatives(t), funnel.evaluate(t), MODEL, u, d)
        np.testing.assert_allclose(rates, fd, rtol=1e-8, atol=1e-8)


def test_filter_exact_step_is_stable_where_explicit_euler_diverges():
    """ω = 1e-4, Δt = 1 ms, β = 1: explicit Euler multiplies e by (1 - 10 e²) and blows up."""
    omega, dt, beta = np.array([[1e-4]]), 1e-3, 1.0  # (3, n)-shaped like the law's, 1 × 1 here
    a = np.array([[0.0]])
    g_exact, g_euler = np.array([[1.0]]), np.array([[1.0]])
    for _ in range(5):
        g_exact = paper.filter_advance(a, g_exact, beta, omega, dt)
        g_euler = g_euler + dt * paper.filter_rate(a, g_euler, beta, omega)
    assert abs(g_euler[0, 0]) > 1e100 or not np.isfinite(g_euler[0, 0])
    assert 0 < g_exact[0, 0] < 0.1
    # It is the exact solution of ė = -(β³/ω)e³: compare with a fine RK4 reference.
    e, sub = 1.0, 200000
    hstep = dt / sub
    for _ in range(sub):
        k1 = -(e**3) / 1e-4
        k2 = -((e + hstep / 2 * k1) ** 3) / 1e-4
        k3 = -((e + hstep / 2 * k2) ** 3) / 1e-4
        k4 = -((e + hstep * k3) ** 3) / 1e-4
        e += hstep / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    one = paper.filter_advance(a, np.array([[1.0]]), beta, omega, dt)[0, 0]
    assert abs(one - 1 / np.sqrt(21.0)) <= 4 * EPS
    assert abs(one - e) <= 1e-9  # RK4 reference error at 5 ns steps


def test_initial_filter_error_is_zero_and_law_is_pure():
    gains = paper.PaperGains(n=2, H=2.0)
    bounds = ConstantBounds(n=2).evaluate(0.3)
    x = np.array([0.1, -0.2, 0.3, 0.1, 0.05, -0.1, 0.2, 0.0])
    ref = REF.derivatives(0.3)
    st = paper.initial_state(0.3, x, ref, bounds, gains, MODEL)
    u1, nxt1, diag1 = paper.LAW.evaluate(0.3, x, ref, bounds, st, gains, MODEL, 1e-3)
    np.testing.assert_allclose(diag1["y"], 0.0, atol=16 * EPS)
    np.testing.assert_array_equal(diag1["dgamma"], np.zeros((3, 2)))
    np.testing.assert_allclose(diag1["d_hat"], 0.0, atol=16 * EPS)
    u2, nxt2, _ = paper.LAW.evaluate(0.3, x, ref, bounds, st, gains, MODEL, 1e-3)
    np.testing.assert_array_equal(u1, u2)  # same inputs, same outputs
    np.testing.assert_array_equal(nxt1.gamma, nxt2.gamma)
    assert set(diag1) >= {"s", "w", "zeta", "alpha", "gamma", "dgamma", "y", "d_hat", "beta"}


def test_zero_error_at_rest_gives_zero_control():
    """x = 0 and x_d(0) = 0: s1 = 0, so α1 = 0, every γ = 0 and u = 0."""
    gains = paper.PaperGains(n=2, H=2.0)
    b = ConstantBounds(n=2).evaluate(0.0)
    st = paper.initial_state(0.0, np.zeros(8), REF.derivatives(0.0), b, gains, MODEL)
    u, _, _ = paper.LAW.evaluate(0.0, np.zeros(8), REF.derivatives(0.0), b, st, gains, MODEL, 1e-3)
    np.testing.assert_array_equal(np.abs(u), np.zeros(2))


def test_scaling_function_properties():
    gains = paper.PaperGains(n=2, H=3.0, lam=0.8)
    ts = np.linspace(0, 40, 401)
    betas = np.array([paper.scaling(gains, t) for t in ts])
    assert np.all(np.diff(betas[:, 0]) > 0) and betas[0, 0] >= 0.5
    assert np.all(betas[:, 1] <= gains.lam * betas[:, 0] + 1e-15)
    # H - H tanh(a) = 2H/(e^{2a} + 1) <= 2H e^{-2a}, a = (1 + λt)/H.
    assert 0 < 3.0 - betas[-1, 0] <= 6.0 * np.exp(-2 * (1 + 0.8 * 40) / 3.0)


def test_printed_parameters_violate_the_omega_condition_after_18():
    """At x = 0, h2 = 25: 1/ω2 = 1000 against h2⁴/(2 r1) = 390625/0.002 ≈ 1.95e8."""
    gains = paper.PaperGains(n=2, H=2.0)
    h = np.full((1, 4, 2), 25.0)
    rows = {r["condition"]: r for r in paper.design_conditions(gains, h, np.array([2.0]))}
    expected = 1000 - (25.0**4 / 0.002 + 0.25 + 0.64 / 2.0)
    assert rows["omega*_2 > 0"]["worst_margin"] == pytest.approx(expected, rel=1e-12)
    assert not rows["omega*_2 > 0"]["held"]
    assert rows["omega*_3 > 0"]["held"]  # 1/0.0015 - 0.25 - 0.32 > 0
    assert rows["k_ji > 0"]["held"]


def test_gain_validation():
    with pytest.raises(ValueError, match="H: expected a finite value > 1"):
        paper.PaperGains(n=2, H=1.0)
    with pytest.raises(ValueError, match=r"omega: expected finite values > 0, got \[\[0.0, 0.0\]"):
        paper.PaperGains(n=2, H=2.0, omega=0.0)
    with pytest.raises(ValueError, match="k: expected a scalar, 4 values or a 4x2 table"):
        paper.PaperGains(n=2, H=2.0, k=[1.0, 2.0])
    g = paper.PaperGains(n=2, H=2.0)
    np.testing.assert_array_equal(g.k, [[2.5, 2.5], [4.5, 4.5], [0.1, 0.15], [5, 25]])
