"""The physics-in-the-loop loop: sense, reference, disturbance, control, actuate, step, record.

One loop drives either plant of `fjmj.plant`: `MujocoPlant` (the benchmark) or `AnalyticPlant`
(the paper's own kind of simulation). Samples go into preallocated arrays; a run stops with one
`Status` and keeps every sample up to the stop.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from fjmj import compiled, interrupts
from fjmj import kinematics as kin
from fjmj.constraints import STATE_NAMES, Bounds, Constraints, constrained_quantities, margins
from fjmj.disturbances import Disturbance, tip_forces
from fjmj.errors import UserError
from fjmj.plant import AnalyticPlant, Plant
from fjmj.references import Reference
from fjmj.sensors import SensorModel

if TYPE_CHECKING:
    from fjmj.controllers import Controller


class Status(StrEnum):
    """How a run ended (a `str`, so it compares equal to its value and serialises as one)."""

    COMPLETED = "completed"  # ran the whole duration
    CONSTRAINT_VIOLATED = "constraint_violated"  # a constrained state left its bounds
    DIVERGED = "diverged"  # non-finite state or control, or a MuJoCo warning
    CONTROLLER_TIMEOUT = "controller_timeout"  # a call took longer than run.controller_budget
    CONTROLLER_ERROR = "controller_error"  # a plug-in broke the protocol (`controllers.guard`)
    INTERRUPTED = "interrupted"  # stopped by the user (Ctrl-C, SIGTERM)


class ControllerError(UserError, ValueError):
    """A controller that breaks the protocol (e.g. u of the wrong shape): one line."""


@dataclass(frozen=True)
class Violation:
    """Where a constraint was first violated.

    Attributes:
        state: "z1", "x2", "x3" or "x4" (the paper's state j).
        description: the state's name with what it is.
        joint: joint index, from 1 as in the paper.
        time: s, the sample at which it was found outside.
        value: the quantity's value there (units of the state).
        bound: the bound it crossed (signed: -F_j1 for the lower side).
        side: "upper" or "lower".
        amount: how far outside, >= 0 (0: on the bound; units of the state).
    """

    state: str
    description: str
    joint: int
    time: float
    value: float
    bound: float
    side: str
    amount: float

    def as_dict(self) -> dict:
        """Plain dict (for JSON)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything a run produced. Arrays hold the samples up to the stop (first axis: sample)."""

    status: Status  # how the run ended
    message: str  # one line explaining the status
    plant: str  # "mujoco" or "analytic"
    n_samples: int  # recorded control steps
    dt: float  # s, control period (one sample per control step)
    wall_time: float  # s, wall-clock time of the loop
    violation: Violation | None  # for constraint_violated: where, when and by how much
    arrays: dict[str, np.ndarray] = field(repr=False)  # t (s), x, x_d, u, d, margins, ...
    engine: str = "numpy"  # the path that ran: "numpy" or "compiled"
    compile_time: float = 0.0  # s, compiling (or loading) the compiled loop, outside wall_time
    #: where the compiled loop came from: "compiled" (numba compiled it), "cache" (loaded from
    #: numba's disk cache), "memory" (this process had it); None on the numpy path
    compile_source: str | None = None

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def duration(self) -> float:
        """s, simulated time covered by the samples."""
        return self.n_samples * self.dt


BlockCallback = Callable[[dict, int, int], None]

#: The loop's two paths: the general numpy one and the compiled one (`fjmj.engine`).
ENGINES = ("numpy", "compiled")


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    *,
    reference: Reference,
    constraints: Constraints,
    disturbance: Disturbance,
    x0: np.ndarray,
    duration: float,
    control_period: float,
    sensors: SensorModel | None = None,
    tip_force_parts: tuple = (),
    progress: Callable[[float], None] | None = None,
    on_block: BlockCallback | None = None,
    block_steps: int | None = None,
    measurement_delay: int = 0,
    engine: str | None = None,
    notify: Callable[[str], None] | None = None,
    controller_budget: float | None = None,
) -> RunResult:
    """Run a controller on a plant.

    At every control step k (t = k·control_period): read the true state x and the measured
    state y; take the reference, the bounds and the disturbances at t (all computed for the
    whole time grid before the loop); stop if x is outside the constraints; compute u from y;
    write u and the disturbances; advance the plant by control_period/dt physics steps with all
    of them held; record.

    Args:
        plant: `MujocoPlant` or `AnalyticPlant` (reset, state, set_ctrl, set_joint_disturbance,
            set_tip_forces, step, warnings).
        controller: callable (t, y, ref, bounds, dt) -> (u, diagnostics), with reset() and
            diagnostic_shapes(); optionally compiled(t, dt) -> `engine.CompiledLaw` | None.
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
        measurement_delay: control periods between a measurement and the control computed
            from it: u at step k uses y of step k - delay (y of step 0 before that).
        engine: "numpy" (the general path) or "compiled"; None: compiled where the controller
            has a compiled path (and numba is installed), else numpy. A controller without one
            runs on the numpy path whatever is asked (`RunResult.engine` says which ran).
        notify: optional callback for one-line messages (the first compile of a law).
        controller_budget: s of wall-clock time the controller's call may take at one step
            (None: no limit); a call that takes longer ends the run as
            ``controller_timeout`` (`interrupts.Budget`). Each call is timed on the numpy
            path, so a budget runs there (engine "compiled" is refused).

    Returns:
        The `RunResult`. Its arrays: t (s); x, y (4n) true and measured state; ref (5, n)
        x_d and its derivatives; u (n) N·m; d (n) N·m, the total joint-space disturbance
        (joint signals plus J_tip^T F); f_tip (n, 3) N; lower, upper, d_lower, d_upper,
        dd_lower, dd_upper (4, n) the bounds and their rates; margin (4, n); diag/* the
        controller's internals that produced u.

    A `ControllerError` inside the loop (a plug-in that raises or breaks the protocol, u of
    the wrong shape) ends the run as ``controller_error`` with its message; one before it
    (from diagnostic_shapes or reset) is raised.

    Raises:
        ValueError: an unknown engine, engine "compiled" with a controller budget, or a
            control period that is not a whole number of plant steps.
        ControllerError: the controller failed before the first step.
    """
    if engine not in (None, *ENGINES):
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    if controller_budget is not None and engine == "compiled":
        raise ValueError("engine 'compiled' cannot time each controller call; a controller "
                         "budget runs on the numpy path")
    ctx, diag_flat = prepare(plant, controller, reference=reference, constraints=constraints,
                             disturbance=disturbance, x0=x0, duration=duration,
                             control_period=control_period, sensors=sensors,
                             tip_force_parts=tip_force_parts,
                             measurement_delay=measurement_delay)
    arrays, n, steps, noise, sensors = ctx.arrays, ctx.n, ctx.steps, ctx.noise, ctx.sensors
    substeps = ctx.substeps
    block = block_steps or max(1, round(1.0 / control_period))
    x = plant.state()
    y = x if sensors.ideal else sensors.measure(x, noise[0])
    controller.reset(0.0, y, reference.derivatives(0.0), constraints.evaluate(0.0))
    law = None
    if controller_budget is None and engine != "numpy" and (engine == "compiled"
                                                            or compiled.available()):
        make = getattr(controller, "compiled", None)
        law = make(arrays["t"], control_period) if make is not None else None
    if law is not None:
        from fjmj.engine import Loop, check_law

        first = (float(arrays["t"][0]), y, arrays["ref"][0],
                 *(arrays[key][0] for key in _BOUND_KEYS[:4])) if steps else None
        check_law(law, steps=steps, n=n, width=diag_flat.shape[1], first=first)
        rows = compiled_rows(ctx, diag_flat)
        loop = Loop(law, plant, substeps, rows=rows, noise=noise, sensors=sensors,
                    delay=measurement_delay, tip=ctx.tip)
        plant_kind = "the analytic plant" if isinstance(plant, AnalyticPlant) else "MuJoCo"
        compile_time, source = loop.prepare(notify, plant_kind)
        return _drive(ctx, _compiled_chunk(ctx, loop), progress, on_block, block,
                      engine="compiled", compile_time=compile_time, compile_source=source)
    budget = None if controller_budget is None else interrupts.Budget(controller_budget)
    try:
        return _drive(ctx, _numpy_chunk(ctx, budget), progress, on_block, block,
                      engine="numpy", compile_time=0.0, compile_source=None)
    finally:
        if budget is not None:
            budget.close()


_ROW_KEYS = ("t", "x", "y", "ref", "u", "d", "f_tip", "lower", "upper", "d_lower", "d_upper",
             "margin")


def prepare(plant, controller, *, reference, constraints, disturbance, x0: np.ndarray,
            duration: float, control_period: float, sensors: SensorModel | None,
            tip_force_parts: tuple, measurement_delay: int, extra_rows: int = 0) -> tuple:
    """Everything before a run's first step: check the period, allocate and fill the grid,
    draw the noise, reset the plant to x0 (the arguments are those of `run_closed_loop`).

    Args:
        controller: the run's controller (for its diagnostic shapes), or None: no
            diagnostics (a policy from outside, `fjmj.envs`).
        extra_rows: rows past the run's round(duration / control_period) steps to allocate,
            fill and draw noise for (an environment observes the state at t = duration too);
            the first rows are the same whatever it is.

    Returns:
        (ctx, diag_flat): the `_Context` (ctx.steps is the run's step count, without
        `extra_rows`) and the (rows, D) array the diagnostics are views into.

    Raises:
        ValueError: a control period that is not a whole number of plant steps.
    """
    n = plant.n
    substeps = round(control_period / plant.dt)
    if substeps < 1 or abs(substeps * plant.dt - control_period) > 1e-9 * control_period:
        raise ValueError(f"run.control_period: {control_period} s is not a whole multiple of "
                         f"the timestep {plant.dt} s")
    steps = round(duration / control_period)
    rows = steps + extra_rows
    sensors = sensors or SensorModel(n=n)
    noise = sensors.noise_samples(rows)
    shapes = controller.diagnostic_shapes() if controller is not None else {}
    _check_memory(rows, n, shapes)
    arrays, diag_flat = allocate(rows, n, shapes, flat=True, grid=True)
    d_signal = fill_time_grid(arrays, rows, control_period, reference=reference,
                              constraints=constraints, disturbance=disturbance,
                              tip_force_parts=tip_force_parts)
    plant.reset(x0)
    ctx = _Context(plant=plant, controller=controller, arrays=arrays, n=n, steps=steps,
                   control_period=control_period, duration=duration, substeps=substeps,
                   sensors=sensors, noise=noise, d_signal=d_signal, shapes=shapes,
                   tip=bool(tip_force_parts), delay=measurement_delay)
    return ctx, diag_flat


def _check_memory(rows: int, n: int, shapes: dict) -> None:
    """Refuse a run whose samples, the controller's diagnostics included, would take more than
    `scenario.MAX_RUN_BYTES` (the loader checks the rest before any controller exists)."""
    from fjmj.scenario import MAX_RUN_BYTES, run_bytes_per_step

    numbers = sum(int(np.prod(shape, dtype=object)) for shape in shapes.values())
    need = rows * (run_bytes_per_step(n) + 8 * numbers)
    if need > MAX_RUN_BYTES:
        raise ControllerError(f"controller: its diagnostics ({numbers} numbers per control "
                              f"step) and the run's other samples need {need / 2**30:.3g} GiB "
                              f"for {rows} steps, over the {MAX_RUN_BYTES >> 30} GiB a run "
                              "may keep in memory")


@dataclass(eq=False)
class _Context:
    """What both paths of one run share."""

    plant: object
    controller: object
    arrays: dict
    n: int
    steps: int
    control_period: float
    duration: float
    substeps: int
    sensors: SensorModel
    noise: np.ndarray
    d_signal: np.ndarray
    shapes: dict
    tip: bool
    delay: int


#: A chunk runner: (k0, k1) -> (status, message, violation, recorded); status None: ran on.
Chunk = Callable[[int, int], tuple]


def _drive(ctx: _Context, chunk: Chunk, progress, on_block, block: int, *, engine: str,
           compile_time: float, compile_source: str | None) -> RunResult:
    """Run the chunks of the whole grid, with the progress and block callbacks between them.

    Under `interrupts.handled` (``fjmj run``) a SIGINT or SIGTERM ends the run after the chunk
    it came in (a step boundary) as ``interrupted``; a KeyboardInterrupt (Ctrl-C elsewhere)
    ends it where it is raised, keeping the rows whose state was written.
    """
    steps = ctx.steps
    # Chunks end at every block and, for the progress callback and for the numpy path (whose
    # steps can be slow, and signals wait for a chunk's end), at every 1 % of the run; a
    # compiled loop without a progress callback runs whole blocks (each chunk's call costs
    # tens of µs).
    report_every = max(1, steps // 100) if progress is not None or engine != "compiled" \
        else block
    status, message, violation = Status.COMPLETED, f"ran {ctx.duration:g} s", None
    recorded = flushed = 0  # samples written so far, samples handed to on_block
    signalled = interrupts.defer()  # under `fjmj run`: signals now wait for a step boundary
    start = _time.perf_counter()
    try:
        while recorded < steps:
            stop = min(steps, (recorded // block + 1) * block,
                       (recorded // report_every + 1) * report_every)
            stopped, text, where, recorded = chunk(recorded, stop)
            if stopped is not None:
                status, message, violation = stopped, text, where
                break
            if progress is not None:
                progress((recorded - 1) * ctx.control_period)
            if on_block is not None and recorded - flushed >= block:
                on_block(ctx.arrays, flushed, recorded)
                flushed = recorded
            if signalled is not None and signalled.signum is not None and recorded < steps:
                status = Status.INTERRUPTED  # a signal waited for this step boundary
                message = (f"interrupted by {signalled.name} at "
                           f"t = {recorded * ctx.control_period:.6g} s")
                break
    except KeyboardInterrupt:
        status = Status.INTERRUPTED
        recorded = _recorded_rows(ctx)
        message = f"interrupted at t = {recorded * ctx.control_period:.6g} s"
    if on_block is not None and recorded > flushed:
        on_block(ctx.arrays, flushed, recorded)
    wall = _time.perf_counter() - start
    trimmed = {key: arr[:recorded] for key, arr in ctx.arrays.items()}
    return RunResult(status=status, message=message,
                     plant="analytic" if isinstance(ctx.plant, AnalyticPlant) else "mujoco",
                     n_samples=recorded, dt=ctx.control_period, wall_time=wall,
                     violation=violation, arrays=trimmed, engine=engine,
                     compile_time=compile_time, compile_source=compile_source)


def _recorded_rows(ctx: _Context) -> int:
    """After an interrupt: the rows whose state was written (rows are written in order, and x
    stays NaN beyond them)."""
    return int(np.count_nonzero(~np.isnan(ctx.arrays["x"][:, 0]))) if ctx.steps else 0


def _numpy_chunk(ctx: _Context, budget: interrupts.Budget | None = None) -> Chunk:
    """The general path: any controller, step by step in Python (each call timed against
    `budget` when there is one)."""
    observe, actuate = control_step(ctx)
    controller, control_period = ctx.controller, ctx.control_period
    if budget is not None:
        def call(*args):
            return budget.call(ctx.controller, *args)
    else:
        call = controller

    def chunk(k0: int, k1: int) -> tuple:
        # A law that blows up is reported as "diverged" below, not as numpy warnings.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for k in range(k0, k1):
                stop, y_used, ref, bounds = observe(k)
                if stop is not None:
                    return stop
                try:
                    u, diag = call(k * control_period, y_used, ref, bounds, control_period)
                    stop = actuate(k, u, diag)
                except (ControllerError, interrupts.LoopStop) as exc:
                    return _controller_stop(exc, k, control_period, budget)
                if stop is not None:
                    return stop
        return None, "", None, k1

    return chunk


def _controller_stop(exc: BaseException, k: int, control_period: float,
                     budget: interrupts.Budget | None) -> tuple:
    """The stop tuple of a controller's call at step k that ended the run."""
    t = f"t = {k * control_period:.6g} s"
    if isinstance(exc, interrupts.Overrun):
        return (Status.CONTROLLER_TIMEOUT, f"the controller {exc} at {t}, over its budget "
                f"of {budget.seconds * 1e3:.6g} ms (run.controller_budget)", None, k + 1)
    if isinstance(exc, interrupts.Stuck):
        return (Status.INTERRUPTED, f"interrupted by {exc} at {t}: the controller had not "
                "returned, and a second signal ended its call", None, k + 1)
    return Status.CONTROLLER_ERROR, f"{exc} (at {t})", None, k + 1


#: Step k's sensing half: k -> (stop, y_used, ref, bounds); see `control_step`.
Observe = Callable[[int], tuple]
#: Step k's acting half: (k, u, diagnostics) -> stop; see `control_step`.
Actuate = Callable[[int, object, dict], tuple | None]


def _read_only(array: np.ndarray) -> np.ndarray:
    """A view of `array` that cannot be written through (its rows neither)."""
    view = array.view()
    view.flags.writeable = False
    return view


def control_step(ctx: _Context) -> tuple[Observe, Actuate]:
    """The two halves of one control step of the numpy path, on the rows of `ctx.arrays`.

    ``observe(k)`` reads the true state x at t_k = k·control_period and the measured y (sensor
    model, noise row k), writes rows k of x, y, d and (for a finite x) margin, and returns
    ``(stop, y_used, ref, bounds)``: `stop` is None, or the chunk's stop tuple ``(status,
    message, violation, k + 1)`` when x is non-finite or outside the constraints; `y_used`
    is y of step k - measurement_delay (of step 0 before that), what the controller is given;
    `ref` (5, n) and `bounds` are the grid's rows k. ``actuate(k, u, diag)`` checks u ((n,) N·m, a
    `ControllerError` otherwise), writes rows k of u and of the diagnostics, applies u and the
    disturbances and advances the plant by one control period; it returns None, or the stop
    tuple for a non-finite u or a MuJoCo warning. A caller runs them under
    ``np.errstate(over="ignore", invalid="ignore", divide="ignore")`` (a law that blows up is a
    "diverged" status, not a numpy warning).
    """
    from fjmj import engine as eng

    plant, arrays, n = ctx.plant, ctx.arrays, ctx.n
    sensors, noise, ideal, delay = ctx.sensors, ctx.noise, ctx.sensors.ideal, ctx.delay
    keys = [(key, arrays[f"diag/{key}"]) for key in ctx.shapes]
    x_all, y_all, ref_all = arrays["x"], arrays["y"], arrays["ref"]
    d_all, f_all, u_all, margin_all = arrays["d"], arrays["f_tip"], arrays["u"], arrays["margin"]
    bounds_all = [arrays[key] for key in _BOUND_KEYS]
    tip, d_signal, substeps = ctx.tip, ctx.d_signal, ctx.substeps
    # What the controller is given are read-only views: a controller that writes into y,
    # the reference or the bounds raises instead of changing the recorded rows.
    y_seen, ref_seen = _read_only(y_all), _read_only(ref_all)
    bounds_seen = [_read_only(b) for b in bounds_all]

    def observe(k: int) -> tuple:
        x = plant.state()
        y = x if ideal else sensors.measure(x, noise[k])
        ref = ref_seen[k]
        bounds = Bounds(*(b[k] for b in bounds_seen))
        x_all[k] = x
        y_all[k] = y
        if tip:
            d_all[k] = d_signal[k] + kin.tip_forces_torque(plant.params, x[:n], f_all[k])
        else:
            d_all[k] = d_signal[k]
        y_used = y_seen[max(k - delay, 0)]
        if not np.all(np.isfinite(x)):
            return step_stop(ctx, eng.BAD_STATE, k), y_used, ref, bounds
        margin = margins(constrained_quantities(x, ref[0], n), bounds)
        margin_all[k] = margin
        if np.any(margin <= 0.0):
            return step_stop(ctx, eng.VIOLATED, k), y_used, ref, bounds
        return None, y_used, ref, bounds

    def actuate(k: int, u, diag: dict) -> tuple | None:
        u = checked_control(u, n)
        u_all[k] = u
        for key, out in keys:
            out[k] = diag[key]
        if not np.all(np.isfinite(u)):
            return step_stop(ctx, eng.BAD_CONTROL, k)
        plant.set_ctrl(u)
        plant.set_joint_disturbance(d_signal[k])
        if tip:
            plant.set_tip_forces(f_all[k])
        plant.step(substeps, forward=False)
        if plant.warnings():
            return step_stop(ctx, eng.WARNED, k)
        return None

    return observe, actuate


def _compiled_chunk(ctx: _Context, loop) -> Chunk:
    """The compiled path: `engine.run_steps_k` over the chunk, statuses decoded here."""

    def chunk(k0: int, k1: int) -> tuple:
        code, k = loop.run(k0, k1)
        stop = step_stop(ctx, code, k)
        return (None, "", None, k1) if stop is None else stop

    return chunk


def step_stop(ctx: _Context, code: int, k: int) -> tuple | None:
    """The stop tuple (status, message, violation, k + 1) of step k's `code` (`engine.RAN`,
    BAD_STATE, VIOLATED, BAD_CONTROL, WARNED), from the rows it wrote (x, margin; the bounds
    and ref of the grid): both paths stop through it, the compiled loop with the code it
    returns and the numpy path's `control_step` with the same codes. None for RAN."""
    from fjmj import engine as eng

    if code == eng.RAN:
        return None
    arrays = ctx.arrays
    t = float(arrays["t"][k])
    if code == eng.BAD_STATE:
        return Status.DIVERGED, f"non-finite state at t = {t:.6g} s", None, k + 1
    if code == eng.VIOLATED:
        bounds = Bounds(*(arrays[key][k] for key in _BOUND_KEYS))
        values = constrained_quantities(arrays["x"][k], arrays["ref"][k, 0], ctx.n)
        return _violated(_violation(arrays["margin"][k], t, values, bounds), k)
    if code == eng.BAD_CONTROL:
        return Status.DIVERGED, f"non-finite control at t = {t:.6g} s", None, k + 1
    warnings = ctx.plant.warnings()
    return Status.DIVERGED, f"MuJoCo warning {warnings} after t = {t:.6g} s", None, k + 1


def compiled_rows(ctx: _Context, diag_flat: np.ndarray) -> tuple:
    """The rows tuple of the compiled kernels (`engine.run_steps_k`) over `ctx`'s arrays."""
    return (*(ctx.arrays[key] for key in _ROW_KEYS), diag_flat, ctx.d_signal)


def _violated(violation: Violation, k: int) -> tuple:
    where = f"{violation.state} of joint {violation.joint}"
    if violation.amount > 0:
        message = f"{where} left its bounds at t = {violation.time:.6g} s by {violation.amount:.3g}"
    else:  # a margin of exactly 0 (the bounds are open): on the bound, not "by -0"
        message = f"{where} reached its {violation.side} bound at t = {violation.time:.6g} s"
    return Status.CONSTRAINT_VIOLATED, message, violation, k + 1


_BOUND_KEYS = ("lower", "upper", "d_lower", "d_upper", "dd_lower", "dd_upper")


def fill_time_grid(arrays: dict, steps: int, control_period: float, *, reference, constraints,
                   disturbance, tip_force_parts: tuple) -> np.ndarray:
    """Write every recorded quantity that depends only on t, for the whole grid.

    t_k = k·control_period; ref, the bounds and f_tip go into `arrays`; the joint-space
    signal d(t) (before the tip forces' J_tipᵀ F, which depends on q) is returned, (steps, n).
    Each comes from the same function at the same t as a per-step evaluation would
    (`grid` where the variant vectorises, else one call per t).
    """
    t = np.arange(steps) * control_period
    arrays["t"][:] = t
    arrays["ref"][:] = evaluate_grid(reference, "derivatives", t)
    if steps:
        bounds = evaluate_grid(constraints, "evaluate", t)
        for key in _BOUND_KEYS:
            arrays[key][:] = getattr(bounds, key)
    d_signal = np.ascontiguousarray(evaluate_grid(disturbance, "value", t))
    if tip_force_parts:
        n = arrays["u"].shape[1]
        arrays["f_tip"][:] = [tip_forces(tip_force_parts, n, tk) for tk in t.tolist()]
    return d_signal.reshape(steps, -1)


def evaluate_grid(obj, method: str, t: np.ndarray):
    """obj.method at every t: `obj.grid_<method>(t)` where it exists, else one call per t.

    For `evaluate` the result is a `Bounds` of (T, 4, n) arrays; otherwise an array (T, ...).
    """
    fast = getattr(obj, f"grid_{method}", None)
    if fast is not None:
        return fast(t)
    values = [getattr(obj, method)(tk) for tk in t.tolist()]
    if method == "evaluate":
        return Bounds(*(np.array([getattr(b, key) for b in values]).reshape(len(t), 4, -1)
                        for key in _BOUND_KEYS))
    return np.array(values).reshape(len(t), *np.shape(getattr(obj, method)(0.0)))


def allocate(steps: int, n: int, diag_shapes: dict[str, tuple[int, ...]], *,
             flat: bool = False, grid: bool = False):
    """NaN-filled arrays for `steps` samples of every recorded quantity (see run_closed_loop).

    The diagnostics are views into one (steps, D) array, in the order of `diag_shapes`; with
    `flat` it is returned too (the compiled loop writes one row of it per step). With `grid`,
    the arrays `fill_time_grid` writes in full (t, ref and the bounds) are left uninitialised
    for it instead of filled twice; f_tip is zeros either way, and every row the loop writes
    (x, y, u, d, margin, the diagnostics) is NaN until it is written, so the rows of a run
    that stops early stay NaN.
    """
    fill = (lambda shape: np.empty(shape)) if grid else (lambda shape: np.full(shape, np.nan))
    arrays = {
        "t": fill(steps),
        "x": np.full((steps, 4 * n), np.nan),
        "y": np.full((steps, 4 * n), np.nan),
        "ref": fill((steps, 5, n)),
        "u": np.full((steps, n), np.nan),
        "d": np.full((steps, n), np.nan),
        "f_tip": np.zeros((steps, n, 3)),
    }
    for key in _BOUND_KEYS:
        arrays[key] = fill((steps, 4, n))
    arrays["margin"] = np.full((steps, 4, n), np.nan)
    sizes = [int(np.prod(shape)) for shape in diag_shapes.values()]
    diag = np.full((steps, sum(sizes)), np.nan)
    offset = 0
    for (key, shape), size in zip(diag_shapes.items(), sizes, strict=True):
        view = diag[:, offset : offset + size].reshape(steps, *shape)
        assert view.base is diag or view.base is diag.base or np.shares_memory(view, diag)
        arrays[f"diag/{key}"] = view
        offset += size
    return (arrays, diag) if flat else arrays


_KINDS = {"c": "complex", "U": "str", "S": "bytes", "O": "object", "M": "datetime64",
          "m": "timedelta64", "V": "void"}


def checked_control(u, n: int, *, name: str = "controller: u", unit: str = "N·m",
                     error: type[Exception] = ControllerError) -> np.ndarray:
    """u as a float64 (n,) array, or `error` naming the shape it had (`name` and `unit` word
    the message: an environment checks its actions with them, `fjmj.envs`)."""
    try:
        arr = np.asarray(u)
    except (TypeError, ValueError):
        raise error(f"{name} must be {n} numbers ({unit}), got {type(u).__name__}") from None
    if arr.dtype.kind not in "biuf":  # complex, strings, objects: not a torque
        what = type(u).__name__ if arr.ndim == 0 else \
            f"{_KINDS.get(arr.dtype.kind, arr.dtype.name)} values"
        raise error(f"{name} must be {n} numbers ({unit}), got {what}")
    if arr.dtype != np.float64:
        arr = arr.astype(np.float64)
    if arr.shape != (n,):
        raise error(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _violation(margin: np.ndarray, t: float, values: np.ndarray, bounds) -> Violation:
    j, i = np.unravel_index(int(np.argmin(margin)), margin.shape)
    value = float(values[j, i])
    side = "upper" if value > 0 else "lower"
    bound = float(bounds.upper[j, i]) if side == "upper" else -float(bounds.lower[j, i])
    return Violation(state=STATE_NAMES[j].split(" ")[0], description=STATE_NAMES[j],
                     joint=int(i) + 1, time=float(t), value=value, bound=bound, side=side,
                     amount=_outside(float(-margin[j, i])))


def _outside(amount: float) -> float:
    """How far outside: `amount`, or 0.0 (never -0.0) on the bound."""
    return amount if amount > 0 else 0.0
