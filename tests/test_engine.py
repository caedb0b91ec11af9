"""The compiled path against the numpy path: kernels, the time grid, and whole closed loops.

"Relative" is per step and element: |Δ| <= 1e-12 · max(|a|, 1), a the numpy path's value. The
two paths run the same kernel functions, compiled and not, on IEEE-identical operations (no
BLAS, no reordered sums, no exp/tanh inside a kernel), so the differences are expected to be
exactly zero, and every closed-loop comparison also asserts bit equality.

Every registered controller (and its "exact" observer where it has an observer option and
another default) runs 20 s on the analytic plant, on the paper scenario and on the issue's
n = 5 arm, on both paths. The numpy path costs 6-17 s per run, so the "exact" observer
variants of laws whose default observer is another one run 5 s (the compiled code is the same
kernel with another integer code; the 20 s runs of every law keep the long horizon).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fjmj import compiled, observers, references, runner, sensors
from fjmj import constraints as cons
from fjmj import disturbances as dist
from fjmj import dynamics as dyn
from fjmj import kinematics as kin
from fjmj.controllers import CONTROLLERS, paper
from fjmj.controllers.law import Diagnostic
from fjmj.crosscheck import random_params, random_state, relative_difference
from fjmj.scenario import load_scenario

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")

ROOT = Path(__file__).resolve().parent.parent
PAPER = str(ROOT / "scenarios" / "paper_2link.toml")
PAPER_DOWN = str(ROOT / "scenarios" / "suite" / "paper_down.toml")
ARM5 = str(ROOT / "scenarios" / "suite" / "arm5.toml")
#: The issue's n = 5 arm: masses 1.0 -> 0.6 kg, lengths 0.5 -> 0.25 m, K 200 -> 100 N·m/rad,
#: J 0.1 -> 0.05 kg·m², B 0.1 N·m·s/rad, hanging at q = 0.
ARM5_OVERRIDES = [
    "robot.mass=[1.0, 0.9, 0.8, 0.7, 0.6]",
    "robot.length=[0.5, 0.4375, 0.375, 0.3125, 0.25]",
    "robot.stiffness=[200.0, 175.0, 150.0, 125.0, 100.0]",
    "robot.rotor_inertia=[0.1, 0.0875, 0.075, 0.0625, 0.05]",
    "robot.rotor_damping=[0.1, 0.1, 0.1, 0.1, 0.1]",
    'robot.zero_angle="down"',
]
TOL = 1e-12


def same(a, b, *, bits=False):
    """Both results, compared: same status and length, every array within TOL relative (and
    bit for bit with `bits`); the worst relative difference per array."""
    assert b.engine == "compiled" and a.engine == "numpy"
    assert a.status == b.status and a.message == b.message
    assert a.n_samples == b.n_samples
    assert a.violation == b.violation
    assert a.arrays.keys() == b.arrays.keys()
    worst = {key: relative_difference(a[key], b[key]) for key in a.arrays}
    for key in a.arrays:
        assert np.array_equal(np.isnan(a[key]), np.isnan(b[key])), key
    assert max(worst.values()) <= TOL, worst
    if bits:
        for key in a.arrays:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    return worst


# --- kernels, compiled vs uncompiled at random states -----------------------------------------


@pytest.mark.parametrize("n", [1, 2, 5, 7])
def test_dynamics_kernels_are_bit_identical(n):
    rng = np.random.default_rng(10 + n)
    p = random_params(rng, n)
    c = dyn.ChainModel.from_params(p).arrays
    for _ in range(3):
        x = random_state(rng, n)
        q, dq = x[:n], x[n:2 * n]
        u, d = rng.normal(size=n), rng.normal(size=n)
        M = dyn.mass_matrix_k(c, q)
        cases = [
            (dyn.mass_matrix_k, (c, q)), (dyn.coriolis_k, (c, q, dq)), (dyn.gravity_k, (c, q)),
            (dyn.spring_k, (c, q, x[2 * n:3 * n])), (dyn.solve_spd_k, (M, u)),
            (dyn.rk4_k, (c, x, u, d, 1e-3)), (dyn.rk4_steps_k, (c, x, u, d, 1e-3, 3)),
            (kin.tip_forces_torque_k, (c, q, rng.normal(size=(n, 3)))),
            (kin.tip_levers_k, (c, q)),
            (sensors.measure_k, (x, rng.normal(size=4 * n) * 1e-3,
                                 np.where(rng.random(4 * n) < 0.5, 1e-3, 0.0))),
        ]
        for func, args in cases:
            ref = func(*args)
            got = compiled.jit(func)(*args)
            np.testing.assert_array_equal(got, ref, err_msg=func.__name__)


@pytest.mark.parametrize("kind", observers.OBSERVER_KINDS)
@pytest.mark.parametrize("n", [2, 5])
def test_paper_law_kernel_is_bit_identical(kind, n):
    rng = np.random.default_rng(n)
    p = random_params(rng, n)
    gains = paper.PaperGains(n=n, observer=observers.ObserverParams(
        kind=kind, gain=1.0 if kind == "paper" else 3.0))
    b = cons.ConstantBounds(n=n).evaluate(0.0)
    model = dyn.ChainModel.from_params(p)
    twin = compiled.jit(paper.paper_law_k)
    for _ in range(3):
        x = 0.2 * random_state(rng, n)
        ref = rng.normal(size=(5, n)) * 0.1
        state = (rng.normal(size=(3, n)) * 0.01, rng.normal(size=n))
        params = paper.step_params(gains, model, 1e-3)
        outs = []
        for f in (paper.paper_law_k, twin):
            copies = tuple(a.copy() for a in state)
            u, diagnostics = f(x, ref, b.lower, b.upper, b.d_lower, b.d_upper, np.array([1.3]),
                               params, copies)
            outs.append((u, *diagnostics, *copies))
        for r, g in zip(*outs, strict=True):
            np.testing.assert_array_equal(g, r)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_into_kernels_overwrite_dirty_buffers_as_their_returning_forms_return(n):
    """Each `_into` kernel, compiled and not, writes into NaN-filled (and then into reused)
    buffers exactly the bits its returning form returns: no output relies on a fresh or
    zeroed array, which the compiled paper law's one workspace per run needs."""
    rng = np.random.default_rng(30 + n)
    model = dyn.ChainModel.from_params(random_params(rng, n))
    c = model.arrays
    obs = observers.ObserverParams(kind="exact", gain=3.0)
    b = cons.ConstantBounds(n=n).evaluate(0.0)
    gains = paper.PaperGains(n=n)

    def dirty(*shapes):
        return tuple(np.full(shape, np.nan) for shape in shapes)

    for _ in range(2):
        x = 0.2 * random_state(rng, n)
        q, dq = x[:n], x[n:2 * n]
        M, C, G = dyn.mass_matrix_k(c, q), dyn.coriolis_k(c, q, dq), dyn.gravity_k(c, q)
        rhs, noise = rng.normal(size=n), rng.normal(size=4 * n) * 1e-3
        step = np.where(rng.random(4 * n) < 0.5, 1e-3, 0.0)
        v = cons.constrained_quantities_k(x, rng.normal(size=n) * 0.1)
        nn, n1 = (n, n), (n,)
        cases = [
            (dyn.mass_matrix_into_k, (c.D, c.inertia_sum, q), dirty(n1, nn, nn), M),
            (dyn.coriolis_into_k, (c.D, c.sign, q, dq), dirty(n1, nn, nn, (n, n, n), nn), C),
            (dyn.gravity_into_k, (c.cos0, c.sin0, c.gravity, c.E, q), dirty(n1, n1), G),
            (dyn.solve_spd_into_k, (M, rhs), dirty(nn, n1), dyn.solve_spd_k(M, rhs)),
            (dyn.cumulative_into_k, (q,), dirty(n1), dyn.cumulative_k(q)),
            (observers.estimate_into_k, (0, obs.gain, rhs, M, dq), dirty(n1),
             np.zeros(n)),
            (observers.estimate_into_k, (obs.code, obs.gain, rhs, M, dq), dirty(n1),
             observers.estimate_k(obs.code, obs.gain, rhs, M, dq)),
            (observers.observer_input_into_k, (0, 1.0, c.K, x, M, C, G), dirty(n1),
             np.zeros(n)),
            (observers.observer_input_into_k, (obs.code, obs.gain, c.K, x, M, C, G),
             dirty(n1), observers.observer_input_k(c, obs.code, obs.gain, x, M, C, G)),
            (observers.advance_into_k, (rhs, G, 0.9, obs.gain), dirty(n1),
             observers.advance_k(rhs, G, 0.9, obs.gain)),
            (cons.margins_into_k, (v, b.lower, b.upper), dirty((4, n)),
             cons.margins_k(v, b.lower, b.upper)),
            (sensors.measure_into_k, (x, noise, step), dirty((4 * n,)),
             sensors.measure_k(x, noise, step)),
            (paper.sdf_into_k, (v, b.lower, b.upper, b.d_lower, b.d_upper),
             dirty((4, n), (4, n), (4, n), (4, n)),
             paper.sdf_k(v, b.lower, b.upper, b.d_lower, b.d_upper)),
        ]
        for func, args, outs, want in cases:
            for f in (func, compiled.jit(func)):
                f(*args, *outs)
                f(*args, *outs)  # the same buffers again
                got = outs[-1] if func is not paper.sdf_into_k else outs
                np.testing.assert_array_equal(got, want, err_msg=func.__name__)
        # The law's kernel into a NaN-filled workspace, twice, against a fresh one.
        ref = rng.normal(size=(5, n)) * 0.1
        state = (rng.normal(size=(3, n)) * 0.01, rng.normal(size=n))
        law_args = (x, ref, b.lower, b.upper, b.d_lower, b.d_upper, np.array([1.3]))
        params = paper.step_params(gains, model, 1e-3)
        want_u, want = paper.paper_law_k(*law_args, params, tuple(a.copy() for a in state))
        dirty_params = (*params[:9], *(np.full_like(a, np.nan) for a in params[9:]))
        for f in (paper.paper_law_k, compiled.jit(paper.paper_law_k)):
            for _ in range(2):  # the same buffers again
                u, got = f(*law_args, dirty_params, tuple(a.copy() for a in state))
                np.testing.assert_array_equal(u, want_u)
                for g, w in zip(got, want, strict=True):
                    np.testing.assert_array_equal(g, w)


def test_twins_are_keyed_by_the_source_of_every_kernel_they_call():
    key = compiled.source_key(paper.paper_law_k)
    assert key == compiled.source_key(paper.paper_law_k)
    assert key != compiled.source_key(dyn.mass_matrix_k)
    with pytest.raises(ValueError, match="is not a kernel"):
        compiled.jit(dyn.mass_matrix)


# --- the time grid ------------------------------------------------------------------------------


def _variants(n):
    yield from (references.Sine(n=n, amplitude=0.3, offset=0.1),
                references.MultiSine(n=n, amplitudes=[[0.1], [0.2]], frequencies=[[1.0], [3.0]]),
                references.QuinticStep(n=n), references.ConstantReference(n=n, value=0.2))


@pytest.mark.parametrize("n", [2, 3])
def test_time_grid_equals_per_t_evaluation(n):
    t = np.arange(3000) * 1e-3
    for ref in _variants(n):
        grid = runner.evaluate_grid(ref, "derivatives", t)
        np.testing.assert_array_equal(grid, [ref.derivatives(tk) for tk in t.tolist()])
    for bounds in (cons.ConstantBounds(n=n), cons.ExponentialFunnel(n=n)):
        grid = runner.evaluate_grid(bounds, "evaluate", t)
        for k in (0, 1, 1234, 2999):
            point = bounds.evaluate(float(t[k]))
            for key in ("lower", "upper", "d_lower", "d_upper", "dd_lower", "dd_upper"):
                np.testing.assert_array_equal(getattr(grid, key)[k], getattr(point, key))
    signals = (dist.PaperDecay(n=n), dist.Constant(n=n, level=0.3), dist.Step(n=n),
               dist.Sinusoid(n=n), dist.BandLimitedNoise(n=n, seed=3))
    total = dist.Sum(signals, n)
    for signal in (*signals, total):
        grid = runner.evaluate_grid(signal, "value", t)
        np.testing.assert_array_equal(grid, [signal.value(tk) for tk in t.tolist()])


# --- whole closed loops -------------------------------------------------------------------------


def _pair(path, overrides, plant, duration):
    scen = load_scenario(path, overrides=[*overrides, f"run.duration={duration}"])
    return (scen.simulate(plant=plant, engine="numpy"),
            scen.simulate(plant=plant, engine="compiled"))


def _laws():
    """(kind, observer) for every registered controller: its defaults, and the "exact"
    observer where the law has an observer option whose default is another kind."""
    for kind, spec in sorted(CONTROLLERS.items()):
        yield pytest.param(kind, None, id=kind)
        default = getattr(spec.gains(n=2), "observer", None) if spec.gains else None
        if default is not None and default.kind != "exact":
            yield pytest.param(kind, "exact", id=f"{kind}-exact")


ARMS = {"paper": (PAPER_DOWN, []), "arm5": (ARM5, ARM5_OVERRIDES)}
#: Runs that stop early on both paths, and why: feedback linearisation drives the rotor of
#: joint 5 (the lightest, J = 0.05 kg·m²) past its 5 rad/s bound within about 35 ms on the
#: n = 5 arm, with or without the observer (and at any bandwidth from 2 to 10 rad/s).
STOPS_EARLY = {("feedback_linearization", "arm5")}


@pytest.mark.parametrize("arm", sorted(ARMS))
@pytest.mark.parametrize(("kind", "observer"), list(_laws()))
def test_every_law_compiled_reproduces_numpy_on_the_analytic_plant(kind, observer, arm):
    path, extra = ARMS[arm]
    table = {"kind": kind} if observer is None else {"kind": kind, "observer": {"kind": observer}}
    duration = 20.0 if observer is None else 5.0
    scen = load_scenario(path, controller=table, overrides=[*extra, f"run.duration={duration}"])
    a = scen.simulate(plant="analytic", engine="numpy")
    b = scen.simulate(plant="analytic", engine="compiled")
    if (kind, arm) in STOPS_EARLY:
        assert a.status == "constraint_violated" and a.n_samples > 20, a.message
    else:
        assert a.n_samples == round(duration / scen.run.control_period), a.message
    worst = same(a, b, bits=True)
    assert worst["u"] == 0.0


@pytest.mark.parametrize("scenario", ["paper", "tip_push", "sensor_noise", "delayed_measurement",
                                      "hardening_spring"])
def test_compiled_reproduces_numpy_bit_for_bit_on_mujoco(scenario):
    path = PAPER if scenario == "paper" else str(ROOT / "scenarios" / "suite" / f"{scenario}.toml")
    # tip_push pushes from t = 8 s on.
    duration = 8.5 if scenario == "tip_push" else 1.5
    a, b = _pair(path, ['controller.kind="paper"'], "mujoco", duration)
    if scenario == "tip_push":
        assert np.any(a["f_tip"])
    same(a, b)
    for key in a.arrays:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_compiled_stops_where_numpy_stops():
    # Bounds too tight for the start-up transient: a constraint violation on both paths.
    a, b = _pair(PAPER, ["constraints.lower=0.5", "constraints.upper=0.5"], "mujoco", 2.0)
    assert a.status == "constraint_violated"
    same(a, b)


def test_a_controller_without_a_compiled_path_runs_on_numpy():
    scen = load_scenario(PAPER, overrides=["run.duration=0.05"])
    ctrl = scen.build_controller()

    class Plain:  # the same law, seen through the protocol only (like a plug-in)
        def diagnostic_shapes(self):
            return ctrl.diagnostic_shapes()

        def reset(self, *args):
            ctrl.reset(*args)

        def __call__(self, *args):
            return ctrl(*args)

    result = runner.run_closed_loop(
        scen.build_plant(), Plain(), reference=scen.reference, constraints=scen.constraints,
        disturbance=scen.disturbance(), x0=scen.x0(), duration=0.05, control_period=1e-3,
        engine="compiled")
    assert result.engine == "numpy" and result.n_samples == 50


def test_first_compile_is_announced_and_kept_out_of_the_loop_time():
    scen = load_scenario(PAPER, overrides=["run.duration=0.01"])
    messages = []
    result = scen.simulate(engine="compiled", notify=messages.append)
    assert result.engine == "compiled"
    assert result.compile_time >= 0.0
    # A first compile (more than half a second) is announced before and after; a cache hit
    # says nothing.
    assert len(messages) in (0, 2)
    if messages:
        assert messages[0].startswith("compiling the paper law") and "first run only" in messages[0]


def test_unknown_engine_is_refused():
    scen = load_scenario(PAPER, overrides=["run.duration=0.01"])
    with pytest.raises(ValueError, match="engine: expected one of"):
        scen.simulate(engine="fortran")


def test_compiled_reports_a_divergence_like_numpy():
    a, b = _pair(PAPER, ["constraints.lower=0.05", "constraints.upper=0.05"], "mujoco", 1.0)
    assert a.status == "diverged"
    same(a, b)


@pytest.mark.parametrize("change", ["one more", "one less"])
def test_a_step_that_disagrees_with_its_declared_diagnostics_is_an_internal_error(change):
    # Compiled code does no bounds checks: the runner runs the step once uncompiled first.
    scen = load_scenario(PAPER_DOWN, controller={"kind": "pd_gravity"},
                         overrides=["run.duration=0.01"])
    ctrl = scen.build_controller()
    diagnostics = dict(ctrl.law.diagnostics)
    if change == "one more":
        diagnostics.pop("kd")
    else:
        diagnostics["extra"] = Diagnostic((), ("1",))
    ctrl.law = dataclasses.replace(ctrl.law, diagnostics=diagnostics)
    with pytest.raises(RuntimeError, match=r"^internal error: the step of the pd_gravity law"):
        runner.run_closed_loop(
            scen.build_plant(kind="analytic"), ctrl, reference=scen.reference,
            constraints=scen.constraints, disturbance=scen.disturbance(), x0=scen.x0(),
            duration=0.01, control_period=1e-3, engine="compiled")
