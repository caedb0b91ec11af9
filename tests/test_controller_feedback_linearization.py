"""Feedback linearisation (Spong 1987): exactness, tracking, the NDO, purity, gains."""

import numpy as np
import pytest

from fjmj import dynamics as dyn
from fjmj import observers
from fjmj.constraints import ConstantBounds
from fjmj.controllers import Controller
from fjmj.controllers import feedback_linearization as fl
from fjmj.disturbances import Constant
from fjmj.params import RobotParams, paper_2link
from fjmj.plant import make_plant
from fjmj.references import Sine
from fjmj.runner import run_closed_loop

DT = 1e-3
EXACT = observers.ObserverParams(kind="exact", gain=20.0)


def run(params: RobotParams, gains: fl.Gains, duration: float, *, level: float = 0.0):
    """The brief's closed loop: analytic plant, 1 ms control, 0.5 sin t, bounds 5, d = level."""
    n = params.n
    controller = fl.LAW.make(params, dyn.ChainModel.from_params(params), gains)
    return run_closed_loop(
        make_plant("analytic", params, timestep=DT), controller,
        reference=Sine(n=n, amplitude=0.5, frequency=1.0),
        constraints=ConstantBounds(n=n, lower=5.0, upper=5.0),
        disturbance=Constant(n=n, level=level),
        x0=np.zeros(4 * n), duration=duration, control_period=DT,
    )


def tracking_error(result, t_from: float) -> float:
    """max |q - x_d| over joints and samples with t >= t_from, rad."""
    n = result["u"].shape[1]
    window = result["t"] >= t_from - 1e-9
    return float(np.max(np.abs(result["x"][window, :n] - result["ref"][window, 0])))


def arm(n: int) -> RobotParams:
    """A physically sensible n-link arm: point masses 1.0 ... 0.4 kg, 0.5 m links, J = 0.05
    kg·m², B = 0.05 N·m·s/rad, and each joint's stiffness sized to its load: 20 (N·m/rad per
    N·m) times the largest static gravity torque on it (arm outstretched), i.e. a static
    deflection of at most 1/20 rad. (A uniform 100 N·m/rad, the paper's, is far too soft for the
    base of a 3.5 m, 4.9 kg arm: gravity alone would bend it by 0.8 rad, and the n = 7 run then
    breaks the rotor-velocity bound within 5 ms.)
    """
    mass = np.linspace(1.0, 0.4, n)
    length = 0.5
    lever = np.clip(np.arange(n)[None, :] - np.arange(n)[:, None] + 1, 0, None) * length
    stiffness = 20.0 * 9.8 * (lever @ mass)  # lever[j, i] = distance from joint j to mass i
    return RobotParams(mass=mass, length=np.full(n, length), stiffness=stiffness,
                       rotor_inertia=np.full(n, 0.05), rotor_damping=np.full(n, 0.05))


def test_paper_robot_tracks_the_sine_to_within_1e3_rad_after_5_s():
    """Acceptance: Table 1 arm, 0.5 sin t, no disturbance, 10 s, default gains.

    Measured (bandwidth 10 rad/s): max |q - x_d| = 3.97e-5 rad for t >= 5 s. The residual is
    the zero-order hold (u held over 1 ms); in continuous time the error decays as (s + p)⁻⁴
    from its initial value. The largest transient is 0.068 rad and the closest approach to a
    bound is the rotor velocity (2.55 of 5 rad/s) at the start.
    """
    result = run(paper_2link(), fl.Gains(n=2), 10.0)
    assert result.status == "completed", result.message
    assert tracking_error(result, 5.0) <= 1e-3


@pytest.mark.parametrize("n", [3, 7])
def test_longer_arms_complete(n):
    """n = 3 and n = 7 (see `arm`) run 2 s inside the bounds.

    Measured max |q - x_d| over the last 0.25 s: 2.4e-3 rad (n = 3), 1.7e-2 rad (n = 7). Much
    more than the paper arm: with stiff joints and light rotors (K/J up to 3.3e4 1/s²) the
    rotor acceleration drifts by K(q̇ - θ̇)/J over the held 1 ms, which the continuous-time law
    does not foresee. The bound asserted, 0.05 rad, only checks convergence is under way
    (the initial transient peaks at 0.08 and 0.30 rad).
    """
    result = run(arm(n), fl.Gains(n=n), 2.0)
    assert result.status == "completed", result.message
    assert tracking_error(result, 1.75) <= 0.05


def test_exact_observer_removes_the_offset_of_a_constant_disturbance():
    """d = 1 N·m on both joints, 3 s, bandwidth 10 rad/s; error measured over t >= 1.5 s.

    Without an observer the law is off by M⁻¹d in q̈ (and by terms in Ṁ M⁻¹d in q⃛), which the
    error dynamics turn into an offset of order (k2/k0)|M⁻¹d| ≈ 0.06|M⁻¹d|: measured 0.039 rad.
    The exact NDO (gain 20 1/s) converges as e^{-20t} in continuous time; after 1.5 s only its
    sampling bias is left (|d̂ - d| ≈ 0.033 N·m, first order in Δt), measured 3.3e-4 rad.
    The thresholds leave a factor 2 (without) and 6 (with) on the measured values.
    """
    gains = dict(n=2, bandwidth=10.0)
    without = run(paper_2link(), fl.Gains(**gains), 3.0, level=1.0)
    with_ndo = run(paper_2link(), fl.Gains(**gains, observer=EXACT), 3.0, level=1.0)
    assert without.status == with_ndo.status == "completed"
    e_without, e_with = tracking_error(without, 1.5), tracking_error(with_ndo, 1.5)
    assert e_without >= 0.02
    assert e_with <= 2e-3
    assert e_with * 10 <= e_without
    late = with_ndo["t"] >= 1.5
    assert np.max(np.abs(with_ndo["diag/d_hat"][late] - 1.0)) <= 0.1
    assert np.all(without["diag/d_hat"] == 0.0)


def test_law_makes_the_fourth_derivative_of_q_equal_v():
    """In continuous time, with d̂ = d held, q⁽⁴⁾ = v (and q̈, q⃛ are the law's), link damping on.

    q̈ along the plant's flow (u, d held; RK4 with 8 substeps) is differentiated by Richardson
    extrapolated central differences. Their truncation error falls as h⁴ (the ratio between
    h = 2 ms and 1 ms is checked to exceed 8: 16 expected), and at h = 1 ms it is measured at
    ≤ 5e-8 |v|; rounding adds ≈ 23 δ/h² with δ ≈ 1e-13 rad/s² on q̈. 1e-6 |v| bounds both.
    """
    params = paper_2link().replace(link_damping=[0.3, 0.2])
    model = dyn.ChainModel.from_params(params)
    gains = fl.Gains(n=2, observer=EXACT)
    bounds = ConstantBounds(n=2).evaluate(0.0)
    rng = np.random.default_rng(5)

    def flow(x, u, d, t):
        for _ in range(8):
            x = dyn.rk4_step(model, x, u, d, t / 8)
        return x

    for _ in range(5):
        y, ref, d = rng.uniform(-1, 1, 8), rng.uniform(-1, 1, (5, 2)), rng.normal(0, 1, 2)
        state = fl.initial_state(y, gains, model, d_hat0=d)
        u, _, diag = fl.LAW.evaluate(0.0, y, ref, bounds, state, gains, model, DT)
        np.testing.assert_allclose(diag["d_hat"], d, rtol=0, atol=1e-14)

        def acc(t, y=y, u=u, d=d):
            return dyn.accelerations(model, flow(y, u, d, t), u, d)[0]

        a0 = acc(0.0)
        np.testing.assert_allclose(diag["ddq"], a0, rtol=1e-13, atol=1e-13)

        def richardson(h, a0=a0, acc=acc):
            ap, am, ap2, am2 = acc(h), acc(-h), acc(h / 2), acc(-h / 2)
            d3 = (4 * (ap2 - am2) / h - (ap - am) / (2 * h)) / 3
            d4 = (4 * (ap2 - 2 * a0 + am2) / (h / 2) ** 2 - (ap - 2 * a0 + am) / h**2) / 3
            return d3, d4

        (d3_1, d4_1), (_, d4_2) = richardson(1e-3), richardson(2e-3)
        scale = np.max(np.abs(diag["v"]))
        assert np.max(np.abs(d4_1 - diag["v"])) <= 1e-6 * scale
        assert np.max(np.abs(d3_1 - diag["dddq"])) <= 1e-6 * scale
        assert np.max(np.abs(d4_2 - diag["v"])) >= 8 * np.max(np.abs(d4_1 - diag["v"]))


def test_law_is_pure_and_reset_restores_the_initial_behaviour():
    params = paper_2link()
    model = dyn.ChainModel.from_params(params)
    gains = fl.Gains(n=2, observer=EXACT)
    bounds = ConstantBounds(n=2).evaluate(0.0)
    ref = Sine(n=2)
    rng = np.random.default_rng(1)
    y = rng.uniform(-0.5, 0.5, 8)
    state = fl.FLState(z=rng.normal(0, 1, 2))
    inputs = (y.copy(), ref.derivatives(0.3), state.z.copy())
    first = fl.LAW.evaluate(0.3, y, ref.derivatives(0.3), bounds, state, gains, model, DT)
    second = fl.LAW.evaluate(0.3, y, ref.derivatives(0.3), bounds, state, gains, model, DT)
    assert np.array_equal(first[0], second[0])
    assert np.array_equal(first[1].z, second[1].z)
    assert first[2].keys() == second[2].keys()
    for key in first[2]:
        assert np.array_equal(first[2][key], second[2][key]), key
    # Inputs untouched.
    assert np.array_equal(y, inputs[0]) and np.array_equal(state.z, inputs[2])

    controller = fl.LAW.make(params, model, gains)
    y0 = np.zeros(8)
    controller.reset(0.0, y0, ref.derivatives(0.0), bounds)
    u0, d0 = controller(0.0, y0, ref.derivatives(0.0), bounds, DT)
    for k in range(1, 20):
        controller(k * DT, y + k * 1e-3, ref.derivatives(k * DT), bounds, DT)
    controller.reset(0.0, y0, ref.derivatives(0.0), bounds)
    u1, d1 = controller(0.0, y0, ref.derivatives(0.0), bounds, DT)
    assert np.array_equal(u0, u1)
    for key in d0:
        assert np.array_equal(d0[key], d1[key]), key


def test_controller_contract_and_diagnostics():
    params = arm(3)
    model = dyn.ChainModel.from_params(params)
    controller = fl.LAW.make(params, model, fl.Gains(n=3, observer=EXACT))
    assert isinstance(controller, Controller)
    bounds = ConstantBounds(n=3).evaluate(0.0)
    ref = Sine(n=3).derivatives(0.0)
    y = np.zeros(12)
    controller.reset(0.0, y, ref, bounds)
    u, diag = controller(0.0, y, ref, bounds, DT)
    assert u.shape == (3,)
    shapes = controller.diagnostic_shapes()
    units = controller.diagnostic_units()
    assert shapes.keys() == diag.keys() == units.keys()
    for key, shape in shapes.items():
        assert np.shape(diag[key]) == shape, key
        assert len(units[key]) in (1, shape[0]), key
    assert np.array_equal(diag["d_hat"], np.zeros(3))  # d̂(0) = 0


def test_error_gains_place_all_poles_at_minus_bandwidth():
    p = 7.0
    k0, k1, k2, k3 = fl.Gains(n=1, bandwidth=p).error_gains()
    np.testing.assert_allclose(np.roots([1.0, k3, k2, k1, k0]), -p, rtol=0, atol=1e-2 * p)
    np.testing.assert_array_equal([k0, k1, k2, k3], [p**4, 4 * p**3, 6 * p**2, 4 * p])
    assert fl.Gains(n=2).bandwidth == fl.DEFAULT_BANDWIDTH
    assert fl.Gains(n=2).observer.kind == "none"


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(n=0), "n: expected an integer >= 1, got 0"),
    (dict(n=2.0), "n: expected an integer >= 1, got 2.0"),
    (dict(n=2, bandwidth=0.0), "bandwidth: expected a finite value > 0 rad/s, got 0.0"),
    (dict(n=2, bandwidth=float("inf")), "bandwidth: expected a finite value > 0 rad/s, got inf"),
    (dict(n=2, bandwidth="10"), "bandwidth: expected a finite value > 0 rad/s, got '10'"),
    (dict(n=2, observer="exact"), "observer: expected an ObserverParams, got 'exact'"),
])
def test_gains_are_validated(kwargs, message):
    with pytest.raises(ValueError) as info:
        fl.Gains(**kwargs)
    assert str(info.value) == message


def test_make_rejects_gains_for_another_arm():
    params = paper_2link()
    with pytest.raises(ValueError) as info:
        fl.LAW.make(params, dyn.ChainModel.from_params(params), fl.Gains(n=3))
    assert str(info.value) == "n: expected 2 (the model's joints), got 3"
