"""Baseline laws pd_gravity, singular_perturbation and dsc_model on the analytic plant."""

import numpy as np
import pytest

from fjmj import dynamics as dyn
from fjmj.constraints import ConstantBounds, ExponentialFunnel
from fjmj.controllers import dsc_model, paper, pd_gravity, singular_perturbation
from fjmj.disturbances import Constant
from fjmj.params import RobotParams, paper_2link
from fjmj.plant import make_plant
from fjmj.references import ConstantReference, Sine
from fjmj.runner import run_closed_loop

from .conftest import EPS

P2 = paper_2link()
MODULES = {"pd_gravity": pd_gravity, "singular_perturbation": singular_perturbation,
           "dsc_model": dsc_model}


def arm(n: int) -> RobotParams:
    """An n-link test arm: 0.5 m point-mass links of 1.0 … 0.4 kg, hanging at q = 0.

    Springs of 1000 N·m/rad and rotors of 0.5 kg·m² (link-side, as a geared motor reflects
    them): for n = 7 the gravity gradient at the base reaches about 80 N·m/rad and M_00 about
    25 kg·m², so 100 N·m/rad springs would barely hold the arm up. With 100 N·m/rad and
    0.05 kg·m² rotors, the 7-link arm breaks the 5 rad/s rotor-speed bound within 40 ms under
    singular_perturbation and dsc_model (the initial velocity error ẋ_d(0) = 0.2 rad/s asks
    for a torque step that a light rotor turns into speed).
    """
    return RobotParams(mass=np.linspace(1.0, 0.4, n), length=np.full(n, 0.5),
                       stiffness=np.full(n, 1000.0), rotor_inertia=np.full(n, 0.5),
                       rotor_damping=np.full(n, 0.05))


def run(module, params, reference, duration, **gains):
    model = dyn.ChainModel.from_params(params)
    n = params.n
    controller = module.LAW.make(params, model, module.Gains(n=n, **gains))
    result = run_closed_loop(
        make_plant("analytic", params, timestep=1e-3), controller, reference=reference,
        constraints=ConstantBounds(n=n, lower=5.0, upper=5.0),
        disturbance=Constant(n=n, level=0.0), x0=np.zeros(4 * n), duration=duration,
        control_period=1e-3)
    return result


def late_error(result, start):
    """max |q - q_d| per joint over t >= start."""
    late = result["t"] >= start
    return np.abs(result["x"][late, : result["ref"].shape[2]] - result["ref"][late, 0]).max(axis=0)


# --- acceptance on the paper's arm ---------------------------------------------------------


def test_dsc_model_tracks_the_paper_sine():
    """0.5 sin t from rest, no disturbance: max |q - q_d| over 5-10 s below 5e-3 rad.

    Measured with the defaults: [8.7e-4, 3.4e-3] rad. Little margin is available: the peak
    rotor speed is 4.93 rad/s against the bound 5 (the start-up transient from ẋ_d(0) = 0.5
    rad/s), and the neighbouring k_2 = 12 diverges (see the module docstring).
    """
    result = run(dsc_model, P2, Sine(n=2, amplitude=0.5, frequency=1.0), 10.0)
    assert result.status == "completed", result.message
    err = late_error(result, 5.0)
    assert np.all(err < 5e-3), err


def test_pd_gravity_holds_a_constant_set_point():
    """q_d = 0.5 rad from rest: max |q - q_d| over 5-8 s below 1e-3 rad.

    Measured with the defaults: 1.6e-4 rad. The set point is also an exact equilibrium.
    """
    result = run(pd_gravity, P2, ConstantReference(n=2, value=0.5), 8.0)
    assert result.status == "completed", result.message
    err = late_error(result, 5.0)
    assert np.all(err < 1e-3), err


def test_pd_gravity_set_point_is_an_equilibrium():
    model = dyn.ChainModel.from_params(P2)
    gains = pd_gravity.Gains(n=2)
    ref = ConstantReference(n=2, value=[0.5, -0.3]).derivatives(0.0)
    theta_d = ref[0] + dyn.gravity_vector(model, ref[0]) / model.K
    x = np.concatenate([ref[0], np.zeros(2), theta_d, np.zeros(2)])
    u, _, diag = pd_gravity.LAW.evaluate(0.0, x, ref, ConstantBounds(n=2).evaluate(0.0), (),
                                         gains, model, 1e-3)
    np.testing.assert_array_equal(diag["theta_d"], theta_d)
    np.testing.assert_allclose(dyn.state_derivative(model, x, u, np.zeros(2)), 0.0,
                               atol=64 * EPS)


def test_singular_perturbation_error_is_the_quasi_static_order_one_over_k_term():
    """0.5 sin t from rest: the error after 5 s is the O(1/K) term the rigid law leaves.

    Summing the link and rotor equations with θ = q + δ gives (M + J)(q̈ - q̈_cmd) =
    -J δ̈ - (B + K_f) δ̇: the spring deflection δ ≈ K⁻¹(M q̈_d + C q̇_d + G(q_d)) (O(1/K)) drives
    the slow loop, and K_f (q̇ - θ̇) = -K_f δ̇ acts on it too. Through ë + 2ζωė + ω²e at 1 rad/s
    that predicts [0.014, 0.019] rad with the tuned defaults (ω = 5 rad/s, ζ_f = 1); measured
    [0.023, 0.021] rad. The estimate is first order in the time-scale ratio: the slow bandwidth
    is half the fast mode sqrt(K/J) = 10 rad/s here, so the neglected terms are of relative size
    (ω/ω_fast)² ≈ 0.25 and more with the gravity gradient it also omits; the test asks for
    agreement within a factor of 2 (measured ratios 1.64 and 1.11). With the provisional gains
    (ω = 3, ζ_f = 0.5) the ratios were 1.0 and 0.88.
    """
    result = run(singular_perturbation, P2, Sine(n=2, amplitude=0.5, frequency=1.0), 10.0)
    assert result.status == "completed", result.message
    err = late_error(result, 5.0)

    model = dyn.ChainModel.from_params(P2)
    gains = singular_perturbation.Gains(n=2)
    ref = Sine(n=2, amplitude=0.5, frequency=1.0)
    h = 1e-3
    t = np.arange(0.0, 2 * np.pi, h)
    rows = [ref.derivatives(tt) for tt in t]
    delta = np.array([(dyn.mass_matrix(model, r[0]) @ r[2] + dyn.bias_torque(model, r[0], r[1]))
                      / model.K for r in rows])
    d_delta = np.gradient(delta, h, axis=0)
    dd_delta = np.gradient(d_delta, h, axis=0)
    k_fast = 2 * gains.zeta_fast * np.sqrt(model.K * model.J)
    forcing = np.array([
        np.linalg.solve(dyn.mass_matrix(model, r[0]) + np.diag(model.J),
                        model.J * dd + (model.B + k_fast) * d)
        for r, d, dd in zip(rows, d_delta, dd_delta, strict=True)
    ])
    w, z = gains.bandwidth, gains.zeta
    gain_at_1 = 1.0 / np.abs(w**2 - 1.0 + 2j * z * w)
    predicted = np.abs(forcing).max(axis=0) * gain_at_1
    assert np.all(err < 0.05), err
    assert np.all((err > 0.5 * predicted) & (err < 2.0 * predicted)), (err, predicted)


# --- other arms ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 7])
@pytest.mark.parametrize("name", sorted(MODULES))
def test_runs_on_other_arms(name, n):
    """The arm-independent defaults run 2 s of a 0.2 rad sine on 3- and 7-link arms."""
    module = MODULES[name]
    result = run(module, arm(n), Sine(n=n, amplitude=0.2, frequency=1.0), 2.0)
    assert result.status == "completed", result.message
    assert np.all(np.isfinite(result["u"]))


# --- purity, reset, initial state, algebra ---------------------------------------------------


def _inputs(n=2, seed=1):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n),
                        rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n)])
    funnel = ExponentialFunnel(n=n, initial=5.0, final=2.0, rate=0.7)
    t = 0.4
    return t, x, Sine(n=n, amplitude=0.5, frequency=1.0).derivatives(t), funnel.evaluate(t)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_law_is_pure_and_reset_restores_the_initial_behaviour(name):
    module = MODULES[name]
    law = module.LAW.evaluate
    model = dyn.ChainModel.from_params(P2)
    gains = module.Gains(n=2)
    t, x, ref, bounds = _inputs()
    controller = module.LAW.make(P2, model, gains)
    controller.reset(t, x, ref, bounds)
    state = controller.state
    before = [np.array(s, copy=True) for s in state]
    x_copy, ref_copy = x.copy(), ref.copy()
    out1 = law(t, x, ref, bounds, state, gains, model, 1e-3)
    out2 = law(t, x, ref, bounds, state, gains, model, 1e-3)
    np.testing.assert_array_equal(out1[0], out2[0])
    for a, b in zip(out1[1], out2[1], strict=True):
        np.testing.assert_array_equal(a, b)
    assert out1[2].keys() == out2[2].keys()
    for key in out1[2]:
        np.testing.assert_array_equal(out1[2][key], out2[2][key])
    for a, b in zip(state, before, strict=True):  # inputs untouched
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(x, x_copy)
    np.testing.assert_array_equal(ref, ref_copy)

    def three_steps():
        outs = []
        for k in range(3):
            u, diag = controller(t + k * 1e-3, x + 1e-3 * k, ref, bounds, 1e-3)
            outs.append((u.copy(), {key: np.array(v, copy=True) for key, v in diag.items()}))
        return outs

    controller.reset(t, x, ref, bounds)
    first = three_steps()
    controller.reset(t, x, ref, bounds)
    second = three_steps()
    for (u1, d1), (u2, d2) in zip(first, second, strict=True):
        np.testing.assert_array_equal(u1, u2)
        for key in d1:
            np.testing.assert_array_equal(d1[key], d2[key])
    shapes, units = controller.diagnostic_shapes(), controller.diagnostic_units()
    assert shapes.keys() == units.keys() == first[0][1].keys()
    for key, shape in shapes.items():
        assert first[0][1][key].shape == shape, key
        assert len(units[key]) in (1, shape[0]), key


def test_dsc_initial_state_has_zero_filter_error_and_zero_estimate():
    model = dyn.ChainModel.from_params(P2)
    gains = dsc_model.Gains(n=2)
    t, x, ref, bounds = _inputs()
    state = dsc_model.initial_state(t, x, ref, bounds, gains, model)
    _, _, diag = dsc_model.LAW.evaluate(t, x, ref, bounds, state, gains, model, 1e-3)
    np.testing.assert_array_equal(diag["y"], np.zeros((3, 2)))
    np.testing.assert_array_equal(diag["dgamma"], np.zeros((3, 2)))
    np.testing.assert_allclose(diag["d_hat"], 0.0, atol=16 * EPS)


def test_dsc_each_step_gives_its_surface_the_rate_minus_k_w():
    """With the next state set to its command, ṡ from eq. (7) (`paper.transformed_rates`, tested
    against finite differences) gives ẇ_1 = -k_1 w_1 and ẇ_j = ṡ_j - γ̇_j = -k_j w_j.

    α_1 depends on z1 only, α_2 on (q, q̇), α_3 on (q, q̇, θ): each can be substituted into the
    state without changing itself. d = d̂ stands for an exact estimate; the bounds move.
    """
    model = dyn.ChainModel.from_params(P2)
    gains = dsc_model.Gains(n=2, k=[1.0, 2.0, 3.0, 4.0], omega=[0.01, 0.02, 0.03])
    t, x, ref, bounds = _inputs(seed=3)
    state = dsc_model.initial_state(t, x, ref, bounds, gains, model)
    state = dsc_model.State(gamma=state.gamma * 1.1 + 1e-3, z=state.z + 0.2)  # nonzero y, d̂
    law = dsc_model.LAW.evaluate
    _, _, diag = law(t, x, ref, bounds, state, gains, model, 1e-3)
    x = x.copy()
    x[2:4] = diag["alpha"][0]  # x2 = α1
    _, _, diag = law(t, x, ref, bounds, state, gains, model, 1e-3)
    x[4:6] = diag["alpha"][1]  # θ = α2
    _, _, diag = law(t, x, ref, bounds, state, gains, model, 1e-3)
    x[6:8] = diag["alpha"][2]  # θ̇ = α3
    u, _, diag = law(t, x, ref, bounds, state, gains, model, 1e-3)
    rates = paper.transformed_rates(x, ref, bounds, model, u, diag["d_hat"])
    w_rate = rates.copy()
    w_rate[1:] -= diag["dgamma"]
    np.testing.assert_allclose(w_rate, -gains.k * diag["w"], rtol=1e-10, atol=1e-12)
    assert np.all(np.abs(diag["d_hat"]) > 0.01)


def test_gains_reject_bad_values_with_one_line_messages():
    with pytest.raises(ValueError, match=r"^kp_ratio: expected values > 0, got \[-1.0, -1.0\]$"):
        pd_gravity.Gains(n=2, kp_ratio=-1.0)
    with pytest.raises(ValueError, match=r"^zeta_fast: expected values > 0, got \[0.0, 0.5\]$"):
        singular_perturbation.Gains(n=2, zeta_fast=[0.0, 0.5])
    with pytest.raises(ValueError, match=r"^k: expected a scalar, 4 values or a 4x2 table, "
                                         r"got shape \(3,\)$"):
        dsc_model.Gains(n=2, k=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"^omega: expected finite values > 0, got "):
        dsc_model.Gains(n=2, omega=[0.01, -0.01, 0.01])
