"""The physics-in-the-loop runner: plants agree, statuses, held inputs, kept samples."""

from pathlib import Path

import numpy as np
import pytest

from fjmj import dynamics as dyn
from fjmj.constraints import ConstantBounds
from fjmj.disturbances import Constant, PaperDecay
from fjmj.plant import make_plant
from fjmj.runner import run_closed_loop
from fjmj.scenario import load_scenario

from .conftest import EPS

SCEN = Path(__file__).resolve().parent.parent / "scenarios" / "paper_2link.toml"


def test_mujoco_and_analytic_plants_agree_under_the_paper_law():
    """Same law, same RK4 and dt: only rounding separates them. Rounding enters at c eps |x|
    per step (c ~ 100 flops) and the closed loop amplified a 1e-8 perturbation by < 1e2 in
    2 s, so after N = 2000 steps the bound is N c eps |x| 1e2 ≈ 5e-9 (measured: ~1e-15)."""
    scen = load_scenario(SCEN, overrides=["run.duration=2.0"])
    a = scen.simulate(plant="mujoco")
    b = scen.simulate(plant="analytic")
    assert a.status == b.status == "completed"
    scale = max(1.0, np.abs(b["x"]).max())
    bound = 2000 * 100 * EPS * scale * 1e2
    assert np.abs(a["x"] - b["x"]).max() <= bound
    assert np.abs(a["u"] - b["u"]).max() <= bound * 100  # u has gains up to ~1e2 on x


class _Scripted:
    """A controller that returns scripted torques (and raises on cue)."""

    def __init__(self, n, *, value=0.0, nan_at=None, interrupt_at=None):
        self.n, self.value, self.nan_at, self.interrupt_at, self.calls = n, value, nan_at, \
            interrupt_at, 0

    def diagnostic_shapes(self):
        return {}

    def reset(self, t, x, ref, bounds):
        self.calls = 0

    def __call__(self, t, x, ref, bounds, dt):
        self.calls += 1
        if self.interrupt_at is not None and self.calls == self.interrupt_at:
            raise KeyboardInterrupt
        if self.nan_at is not None and self.calls == self.nan_at:
            return np.full(self.n, np.nan), {}
        return np.full(self.n, self.value), {}


class _Zero:
    n = 2

    def derivatives(self, t):
        return np.zeros((5, 2))


def _run(controller, *, bounds=5.0, d=0.0, duration=1.0, control_period=1e-3, plant="mujoco"):
    scen = load_scenario(SCEN)
    return run_closed_loop(make_plant(plant, scen.params, timestep=1e-3), controller,
                           reference=_Zero(), constraints=ConstantBounds(n=2, lower=bounds,
                                                                         upper=bounds),
                           disturbance=Constant(n=2, level=d), x0=np.zeros(8),
                           duration=duration, control_period=control_period)


def test_constraint_violation_stops_with_details_and_keeps_samples():
    # A 20 N·m torque swings the rotors past a 0.3 rad bound within a second.
    res = _run(_Scripted(2, value=20.0), bounds=0.3)
    assert res.status == "constraint_violated"
    v = res.violation
    assert v.amount > 0 and v.side == "upper" and v.joint in (1, 2)
    assert v.state in ("z1", "x2", "x3", "x4")
    assert "left its bounds" in res.message
    k = res.n_samples - 1
    assert res["t"][k] == pytest.approx(v.time)
    assert np.all(np.isfinite(res["x"][: k + 1]))
    assert np.all(np.isnan(res["u"][k]))  # no control computed outside the region
    assert np.min(res["margin"][k]) == pytest.approx(-v.amount)
    assert np.all(res["margin"][:k] > 0)


def test_diverged_on_non_finite_control():
    res = _run(_Scripted(2, nan_at=50))
    assert res.status == "diverged" and "non-finite control" in res.message
    assert res.n_samples == 50


def test_interrupted_keeps_samples():
    res = _run(_Scripted(2, interrupt_at=100))
    assert res.status == "interrupted"
    assert res.n_samples == 100
    assert np.all(np.isfinite(res["x"][:100]))


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
def test_control_period_holds_input_over_substeps(plant):
    res = _run(_Scripted(2, value=1.0), control_period=4e-3, duration=0.2, plant=plant)
    assert res.status == "completed" and res.n_samples == 50
    np.testing.assert_allclose(np.diff(res["t"]), 4e-3, rtol=1e-12)
    # One control step is 4 RK4 physics steps with u and d held.
    scen = load_scenario(SCEN)
    x = np.zeros(8)
    for _ in range(4):
        x = dyn.rk4_step(scen.params, x, np.ones(2), np.zeros(2), 1e-3)
    np.testing.assert_allclose(res["x"][1], x, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="not a whole multiple"):
        _run(_Scripted(2), control_period=1.5e-3)


def test_same_scenario_same_result():
    scen = load_scenario(SCEN, overrides=["run.duration=0.3"])
    a, b = scen.simulate(), scen.simulate()
    np.testing.assert_array_equal(a["x"], b["x"])
    np.testing.assert_array_equal(a["u"], b["u"])


def test_disturbance_recorded_is_the_paper_signal():
    scen = load_scenario(SCEN, overrides=["run.duration=0.1"])
    res = scen.simulate()
    np.testing.assert_array_equal(res["d"], np.array([PaperDecay(n=2).value(t)
                                                      for t in res["t"]]))


def test_tip_force_plants_agree_to_first_order_in_dt(tmp_path):
    """MuJoCo applies a tip force at the moving site (its generalised force J(q)^T F follows q
    through the RK4 stages); the analytic plant holds J^T F over each step. The gap is that
    zero-order hold, so it must halve with dt (order 1), not stay put."""
    path = tmp_path / "tip.toml"
    path.write_text(SCEN.read_text() + "\n[[disturbance]]\nkind = \"tip_force\"\nlink = 2\n"
                    "force = [2.0, 0.0, 1.0]\n")
    gaps = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        scen = load_scenario(path, overrides=["run.duration=0.5", f"plant.timestep={dt}",
                                              f"run.control_period={dt}"])
        a, b = scen.simulate(plant="mujoco"), scen.simulate(plant="analytic")
        assert a.status == b.status == "completed"
        np.testing.assert_array_equal(a["d"][0], b["d"][0])  # same J^T F at the same x(0)
        gaps.append(np.max(np.abs(a["x"] - b["x"])))
    orders = np.log2(np.array(gaps[:-1]) / np.array(gaps[1:]))
    np.testing.assert_allclose(orders, 1.0, atol=0.1)


def test_allocate_for_the_grid_leaves_exactly_the_grid_arrays_unfilled():
    """prepare's allocate(grid=True) + fill_time_grid gives the same arrays, bit for bit and NaN
    for NaN, as NaN-filled arrays + fill_time_grid: every row the loop writes (x, y, u, d,
    margin, the diagnostics) starts NaN, so the rows a stopped run never reaches stay NaN."""
    from fjmj import runner
    from fjmj.controllers import paper

    scen = load_scenario(str(Path(__file__).resolve().parent.parent / "scenarios" / "suite"
                             / "funnel.toml"))
    shapes = paper.LAW.make(scen.params, dyn.ChainModel.from_params(scen.params),
                            paper.PaperGains(n=2)).diagnostic_shapes()
    steps = 500
    filled = []
    for grid in (False, True):
        arrays, diag = runner.allocate(steps, 2, shapes, flat=True, grid=grid)
        runner.fill_time_grid(arrays, steps, 1e-3, reference=scen.reference,
                              constraints=scen.constraints, disturbance=scen.disturbance(),
                              tip_force_parts=scen.tip_forces)
        filled.append((arrays, diag))
    (a, diag_a), (b, diag_b) = filled
    assert list(a) == list(b)
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key
    assert diag_a.tobytes() == diag_b.tobytes()
    for key in ("x", "y", "u", "d", "margin"):
        assert np.all(np.isnan(b[key])), key
    assert np.all(np.isnan(diag_b))


def test_a_state_exactly_on_its_bound_is_said_to_reach_it():
    """A margin of exactly 0 is a violation (the bounds are open); its message said "by -0"
    (issue 22, item 14). Amount 0.0 (not -0.0), and the side it reached."""
    from fjmj import runner
    from fjmj.constraints import Bounds

    n = 2
    upper = np.full((4, n), 0.5)
    bounds = Bounds(lower=upper.copy(), upper=upper, d_lower=np.zeros((4, n)),
                    d_upper=np.zeros((4, n)), dd_lower=np.zeros((4, n)),
                    dd_upper=np.zeros((4, n)))
    values = np.zeros((4, n))
    values[0, 1] = 0.5
    margin = np.ones((4, n))
    margin[0, 1] = 0.0
    v = runner._violation(margin, 0.25, values, bounds)
    assert v.amount == 0.0 and np.copysign(1.0, v.amount) == 1.0 and v.side == "upper"
    status, message, _, rows = runner._violated(v, 250)
    assert status == "constraint_violated" and rows == 251
    assert message == "z1 of joint 2 reached its upper bound at t = 0.25 s"
    margin[0, 1] = -0.125
    values[0, 1] = 0.625
    message = runner._violated(runner._violation(margin, 0.25, values, bounds), 250)[1]
    assert message == "z1 of joint 2 left its bounds at t = 0.25 s by 0.125"
