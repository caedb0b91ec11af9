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
from fjmj import kinematics as kin
from fjmj.constraints import STATE_NAMES, constrained_quantities, margins
from fjmj.disturbances import tip_forces
from fjmj.params import RobotParams
from fjmj.plant import MujocoPlant
from fjmj.sensors import SensorModel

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
        self._tip = np.zeros(params.n)  # N·m, J_tip^T F held over the control step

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

    def set_tip_forces(self, forces: np.ndarray) -> None:
        """Tip forces (n, 3) N as joint torques J_tip^T F at the current q, held over the step."""
        self._tip = kin.tip_forces_torque(self.params, self._x[: self.n], forces)

    def step(self, nstep: int = 1) -> None:
        d = self._d + self._tip
        for _ in range(nstep):
            self._x = dyn.rk4_step(self.model, self._x, self._u, d, self.dt)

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


BlockCallback = Callable[[dict, int, int], None]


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
    sensors: SensorModel | None = None,
    tip_force_parts: tuple = (),
    progress: Callable[[float], None] | None = None,
    on_block: BlockCallback | None = None,
    block_steps: int | None = None,
) -> RunResult:
    """Run a controller on a plant.

    At every control step k (t = k·control_period): read the true state x and the measured
    state y; evaluate the reference, the bounds and the disturbances; stop if x is outside the
    constraints; compute u from y; write u and the disturbances; advance the plant by
    control_period/dt physics steps with all of them held; record.

    Args:
        plant: `MujocoPlant` or `AnalyticPlant` (reset, state, set_ctrl, set_joint_disturbance,
            set_tip_forces, step, warnings).
        controller: callable (t, y, ref, bounds, dt) -> (u, diagnostics), with reset() and
            diagnostic_shapes().
        reference: has derivatives(t) -> (5, n).
        constraints: has evaluate(t) -> Bounds.
        disturbance: has value(t) -> (n,) (joint-space d(t), N·m).
        x0: (4n,) initial state.
        duration: s.
        control_period: s, a whole multiple of the plant's dt.
        sensors: noise and quantization of y (None: y = x).
        tip_force_parts: `disturbances.TipForce` instances (Cartesian forces at link tips).
        progress: optional callback with the simulated time, called about 100 times.
        on_block: optional callback (arrays, start, stop) after every `block_steps` control
            steps and once at the end; rows start..stop-1 of the arrays are then final. The
            recorder writes and flushes its blocks here, never per step.
        block_steps: control steps per block (default: one simulated second).

    Returns:
        The `RunResult`. Its arrays: t (s); x, y (4n) true and measured state; ref (5, n)
        x_d and its derivatives; u (n) N·m; d (n) N·m, the total joint-space disturbance
        (joint signals plus J_tip^T F); f_tip (n, 3) N; lower, upper, d_lower, d_upper,
        dd_lower, dd_upper (4, n) the bounds and their rates; margin (4, n); diag/* the
        controller's internals that produced u.
    """
    n = plant.n
    substeps = round(control_period / plant.dt)
    if substeps < 1 or abs(substeps * plant.dt - control_period) > 1e-9 * control_period:
        raise ValueError(f"run.control_period: {control_period} s is not a whole multiple of "
                         f"the timestep {plant.dt} s")
    steps = round(duration / control_period)
    block = block_steps or max(1, round(1.0 / control_period))
    sensors = sensors or SensorModel(n=n)
    noise = sensors.noise_samples(steps)
    ideal = sensors.ideal
    shapes = controller.diagnostic_shapes()
    arrays = allocate(steps, n, shapes)

    plant.reset(x0)
    x = plant.state()
    y = x if ideal else sensors.measure(x, noise[0])
    controller.reset(0.0, y, reference.derivatives(0.0), constraints.evaluate(0.0))
    status, message, violation = "completed", f"ran {duration:g} s", None
    report_every = max(1, steps // 100)
    recorded = flushed = 0  # samples written so far, samples handed to on_block
    start = _time.perf_counter()
    try:
        for k in range(steps):
            t = k * control_period
            x = plant.state()
            y = x if ideal else sensors.measure(x, noise[k])
            ref = reference.derivatives(t)
            bounds = constraints.evaluate(t)
            d = disturbance.value(t)
            if tip_force_parts:
                f_tip = tip_forces(tip_force_parts, n, t)
                d_total = d + kin.tip_forces_torque(plant.params, x[:n], f_tip)
                arrays["f_tip"][k] = f_tip
            else:
                d_total = d
            arrays["t"][k] = t
            arrays["x"][k] = x
            arrays["y"][k] = y
            arrays["ref"][k] = ref
            arrays["d"][k] = d_total
            arrays["lower"][k] = bounds.lower
            arrays["upper"][k] = bounds.upper
            arrays["d_lower"][k] = bounds.d_lower
            arrays["d_upper"][k] = bounds.d_upper
            arrays["dd_lower"][k] = bounds.dd_lower
            arrays["dd_upper"][k] = bounds.dd_upper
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
                u, diag = controller(t, y, ref, bounds, control_period)
            arrays["u"][k] = u
            for key in shapes:
                arrays[f"diag/{key}"][k] = diag[key]
            if not np.all(np.isfinite(u)):
                status, message = "diverged", f"non-finite control at t = {t:.6g} s"
                break
            plant.set_ctrl(u)
            plant.set_joint_disturbance(d)
            if tip_force_parts:
                plant.set_tip_forces(f_tip)
            plant.step(substeps)
            warnings = plant.warnings()
            if warnings:
                status, message = "diverged", f"MuJoCo warning {warnings} after t = {t:.6g} s"
                break
            if progress is not None and k % report_every == 0:
                progress(t)
            if on_block is not None and recorded - flushed >= block:
                on_block(arrays, flushed, recorded)
                flushed = recorded
    except KeyboardInterrupt:
        status = "interrupted"
        message = f"interrupted at t = {recorded * control_period:.6g} s"
    if on_block is not None and recorded > flushed:
        on_block(arrays, flushed, recorded)
    wall = _time.perf_counter() - start
    n_samples = recorded
    trimmed = {key: arr[:n_samples] for key, arr in arrays.items()}
    return RunResult(status=status, message=message,
                     plant="analytic" if isinstance(plant, AnalyticPlant) else "mujoco",
                     n_samples=n_samples, dt=control_period, wall_time=wall,
                     violation=violation, arrays=trimmed)


def allocate(steps: int, n: int, diag_shapes: dict[str, tuple[int, ...]]) -> dict:
    """NaN-filled arrays for `steps` samples of every recorded quantity (see run_closed_loop)."""
    arrays = {
        "t": np.full(steps, np.nan),
        "x": np.full((steps, 4 * n), np.nan),
        "y": np.full((steps, 4 * n), np.nan),
        "ref": np.full((steps, 5, n), np.nan),
        "u": np.full((steps, n), np.nan),
        "d": np.full((steps, n), np.nan),
        "f_tip": np.zeros((steps, n, 3)),
    }
    for key in ("lower", "upper", "d_lower", "d_upper", "dd_lower", "dd_upper", "margin"):
        arrays[key] = np.full((steps, 4, n), np.nan)
    for key, shape in diag_shapes.items():
        arrays[f"diag/{key}"] = np.full((steps, *shape), np.nan)
    return arrays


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
