"""The physics-in-the-loop loop: sense, reference, disturbance, control, actuate, step, record.

One loop drives either plant: `MujocoPlant` (the benchmark) or `AnalyticPlant` (the paper's own
kind of simulation: eq. (2) integrated by RK4 with the same dt and held inputs). Samples go into
preallocated arrays; a run stops with one of the statuses in `STATUSES` and keeps every sample up
to the stop.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fjmj import dynamics as dyn
from fjmj.constraints import STATE_NAMES, constrained_quantities, margins
from fjmj.params import RobotParams
from fjmj.plant import MujocoPlant

STATUSES = ("completed", "constraint_violated", "diverged", "interrupted")


class AnalyticPlant:
    """Eq. (2) integrated by classical RK4 with u and d held over each step (no MuJoCo)."""

    def __init__(self, params: RobotParams, *, timestep: float) -> None:
        self.params = params
        self.model = dyn.ChainModel.from_params(params)
        self.dt = float(timestep)
        self._x = np.zeros(4 * params.n)
        self._u = np.zeros(params.n)
        self._d = np.zeros(params.n)

    @property
    def n(self) -> int:
        """Number of links."""
        return self.params.n

    def reset(self, x0: np.ndarray | None = None, *, time: float = 0.0) -> None:
        self._x = np.zeros(4 * self.n) if x0 is None else np.array(x0, dtype=np.float64)

    def measured_state(self) -> np.ndarray:
        return self._x.copy()

    def state(self) -> np.ndarray:
        return self._x.copy()

    def set_ctrl(self, u: np.ndarray) -> None:
        self._u = np.array(u, dtype=np.float64)

    def set_joint_disturbance(self, d: np.ndarray) -> None:
        self._d = np.array(d, dtype=np.float64)

    def step(self, nstep: int = 1) -> None:
        for _ in range(nstep):
            self._x = dyn.rk4_step(self.model, self._x, self._u, self._d, self.dt)

    def warnings(self) -> dict[str, int]:
        return {}


def make_plant(kind: str, params: RobotParams, *, timestep: float, integrator: str = "RK4",
               ctrl_limit: np.ndarray | None = None):
    """A plant of `kind` "mujoco" or "analytic"."""
    if kind == "mujoco":
        return MujocoPlant(params, timestep=timestep, integrator=integrator,
                           ctrl_limit=ctrl_limit)
    if kind == "analytic":
        if integrator != "RK4":
            raise ValueError("plant: the analytic plant integrates with RK4 only")
        return AnalyticPlant(params, timestep=timestep)
    raise ValueError(f"plant: expected 'mujoco' or 'analytic', got {kind!r}")


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything a run produced. Arrays hold the samples up to the stop (first axis: sample)."""

    status: str  # one of STATUSES
    message: str  # one line explaining the status
    plant: str  # "mujoco" or "analytic"
    n_samples: int  # recorded control steps
    dt: float  # s, control period (one sample per control step)
    wall_time: float  # s, wall-clock time of the loop
    violation: dict | None  # for constraint_violated: state, joint, time, amount
    arrays: dict[str, np.ndarray] = field(repr=False)  # t (s), x, x_d, u, d, margins, ...

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def duration(self) -> float:
        """s, simulated time covered by the samples."""
        return self.n_samples * self.dt


def run_closed_loop(
    plant,
    controller,
    *,
    reference,
    constraints,
    disturbance,
    x0: np.ndarray,
    duration: float,
    control_period: float,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run a controller on a plant.

    At every control step k (t = k·control_period): read the measured state; evaluate the
    reference, the bounds and the disturbance; stop if the state is outside the constraints;
    compute u; write u and the disturbance; advance the plant by control_period/dt physics
    steps with both held; record.

    Args:
        plant: `MujocoPlant`-like (reset, measured_state, set_ctrl, set_joint_disturbance, step).
        controller: callable (t, x, ref, bounds, dt) -> (u, diagnostics), with reset() and
            diagnostic_shapes().
        reference: has derivatives(t) -> (5, n).
        constraints: has evaluate(t) -> Bounds.
        disturbance: has value(t) -> (n,) (joint-space d(t), N·m).
        x0: (4n,) initial state.
        duration: s.
        control_period: s, a whole multiple of the plant's dt.
        progress: optional callback with the simulated time, called about 100 times.

    Returns:
        The `RunResult`.
    """
    n = plant.n
    substeps = round(control_period / plant.dt)
    if substeps < 1 or abs(substeps * plant.dt - control_period) > 1e-9 * control_period:
        raise ValueError(f"run.control_period: {control_period} s is not a whole multiple of "
                         f"the timestep {plant.dt} s")
    steps = round(duration / control_period)
    shapes = controller.diagnostic_shapes()
    arrays = {
        "t": np.full(steps, np.nan),
        "x": np.full((steps, 4 * n), np.nan),
        "ref": np.full((steps, 5, n), np.nan),
        "u": np.full((steps, n), np.nan),
        "d": np.full((steps, n), np.nan),
        "lower": np.full((steps, 4, n), np.nan),
        "upper": np.full((steps, 4, n), np.nan),
        "margin": np.full((steps, 4, n), np.nan),
    }
    for key, shape in shapes.items():
        arrays[f"diag/{key}"] = np.full((steps, *shape), np.nan)

    plant.reset(x0)
    x = plant.measured_state()
    controller.reset(0.0, x, reference.derivatives(0.0), constraints.evaluate(0.0))
    status, message, violation = "completed", f"ran {duration:g} s", None
    report_every = max(1, steps // 100)
    recorded = 0  # samples written so far
    start = _time.perf_counter()
    try:
        for k in range(steps):
            t = k * control_period
            x = plant.measured_state()
            ref = reference.derivatives(t)
            bounds = constraints.evaluate(t)
            d = disturbance.value(t)
            arrays["t"][k] = t
            arrays["x"][k] = x
            arrays["ref"][k] = ref
            arrays["d"][k] = d
            arrays["lower"][k] = bounds.lower
            arrays["upper"][k] = bounds.upper
            recorded = k + 1
            if not np.all(np.isfinite(x)):
                status, message = "diverged", f"non-finite state at t = {t:.6g} s"
                break
            margin = margins(constrained_quantities(x, ref[0], n), bounds)
            arrays["margin"][k] = margin
            if np.any(margin <= 0.0):
                violation = _violation(margin, t, constrained_quantities(x, ref[0], n), bounds)
                status = "constraint_violated"
                message = (f"{violation['state']} of joint {violation['joint']} left its bounds "
                           f"at t = {t:.6g} s by {violation['amount']:.3g}")
                break
            # A law that blows up is reported as "diverged" below, not as numpy warnings.
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                u, diag = controller(t, x, ref, bounds, control_period)
            arrays["u"][k] = u
            for key in shapes:
                arrays[f"diag/{key}"][k] = diag[key]
            if not np.all(np.isfinite(u)):
                status, message = "diverged", f"non-finite control at t = {t:.6g} s"
                break
            plant.set_ctrl(u)
            plant.set_joint_disturbance(d)
            plant.step(substeps)
            warnings = plant.warnings()
            if warnings:
                status, message = "diverged", f"MuJoCo warning {warnings} after t = {t:.6g} s"
                break
            if progress is not None and k % report_every == 0:
                progress(t)
    except KeyboardInterrupt:
        status = "interrupted"
        message = f"interrupted at t = {recorded * control_period:.6g} s"
    wall = _time.perf_counter() - start
    n_samples = recorded
    trimmed = {key: arr[:n_samples] for key, arr in arrays.items()}
    return RunResult(status=status, message=message,
                     plant="analytic" if isinstance(plant, AnalyticPlant) else "mujoco",
                     n_samples=n_samples, dt=control_period, wall_time=wall,
                     violation=violation, arrays=trimmed)


def _violation(margin: np.ndarray, t: float, values: np.ndarray, bounds) -> dict:
    j, i = np.unravel_index(int(np.argmin(margin)), margin.shape)
    value = float(values[j, i])
    side = "upper" if value > 0 else "lower"
    bound = float(bounds.upper[j, i]) if side == "upper" else -float(bounds.lower[j, i])
    return {
        "state": STATE_NAMES[j].split(" ")[0],
        "description": STATE_NAMES[j],
        "joint": int(i) + 1,
        "time": float(t),
        "value": value,
        "bound": bound,
        "side": side,
        "amount": float(-margin[j, i]),
    }
