"""The compiled path of the closed loop: control steps in numba, MuJoCo's C mj_step by pointer.

`run_steps_k` is one kernel for every law and both plants: it reads the plant's state, applies
the sensor model, checks the constraints, calls the law's step kernel, writes u and the
disturbance wrenches and advances the plant, writing every recorded row into the runner's
preallocated arrays. It returns to Python between chunks of steps (at most one block, one
simulated second), where the runner calls the recorder, reports progress and sees Ctrl-C.

On MuJoCo the kernel calls ``mj_step`` of MuJoCo's own shared library through a ctypes
function pointer, with the raw ``mjModel*`` / ``mjData*`` addresses; qpos, qvel, ctrl,
xfrc_applied and the warning counters are numpy views of that same C memory. What the numpy
path computes between steps (the couple axes, the tip-force levers, the warning check) is the
same kernels here, so both paths feed MuJoCo the same bits.

A law takes part through `CompiledLaw` (its step kernel, constant parameters, mutable state and
the table of its time-only inputs); a law without one runs on the numpy path.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from fjmj import compiled
from fjmj.compiled import kernel
from fjmj.constraints import constrained_quantities_into_k, margins_into_k
from fjmj.disturbances import joint_couple_wrenches, tip_wrenches
from fjmj.dynamics import rk4_k
from fjmj.kinematics import tip_forces_torque_k, tip_levers_k
from fjmj.sensors import measure_into_k

law_step = read = advance = None  # bound per law and plant by compiled.jit (see run_steps_k)

#: Codes `run_steps_k` returns, with the step index at which it stopped.
RAN, BAD_STATE, VIOLATED, BAD_CONTROL, WARNED = 0, 1, 2, 3, 4


class CompiledLaw(NamedTuple):
    """A law's compiled path, built by its controller for one run (after reset).

    Attributes:
        name: what it is, for the progress line ("the paper law").
        step: the law's step kernel, called as step(t, y, ref, lower, upper, d_lower, d_upper,
            table_row, params, state, u_out, diag_row): it writes u (n,) into u_out and the
            diagnostics, flattened in the order of diagnostic_shapes(), into diag_row,
            advances `state` in place and returns how many diagnostic values it wrote
            (`check_law` compares that with the runner's width before the loop: compiled code
            does no bounds checks).
        params: tuple of the law's constants (arrays, floats, ints, `ChainArrays`), and any
            scratch arrays its step overwrites at every step (the paper law's
            `PaperWorkspace`: built once per run, so the compiled step allocates nothing).
        state: tuple of arrays, the law's state, updated in place.
        table: (steps, m) values that depend only on t, one row per control step.
    """

    name: str
    step: Callable
    params: tuple
    state: tuple
    table: np.ndarray


def check_law(law: CompiledLaw, *, steps: int, n: int, width: int, first: tuple | None) -> None:
    """Run the law's step once uncompiled (numpy checks every index) on copies of its state and
    make sure it writes u (n,) and exactly `width` diagnostic values, and has a table row for
    each of the `steps` steps.

    Args:
        law: the compiled path.
        steps: control steps of the run.
        n: joints.
        width: diagnostic values per step the runner allocated (from diagnostic_shapes()).
        first: (t, y, ref, lower, upper, d_lower, d_upper) at the first step (None when
            steps is 0).

    Raises:
        RuntimeError: an internal error (the law's declared diagnostics and its step disagree).
    """
    table = np.asarray(law.table)
    if table.ndim != 2 or table.shape[0] != steps:
        raise RuntimeError(f"internal error: {law.name} has a table of shape {table.shape} for "
                           f"{steps} steps")
    if first is None:
        return
    row = np.full(width, np.nan)
    state = tuple(np.array(part, copy=True) for part in law.state)
    try:
        with np.errstate(all="ignore"):
            written = law.step(*first, table[0], law.params, state, np.empty(n), row)
    except (IndexError, ValueError) as exc:
        raise RuntimeError(f"internal error: the step of {law.name} does not fit u ({n},) and "
                           f"the {width} diagnostic values of diagnostic_shapes(): {exc}") from None
    if written != width:
        raise RuntimeError(f"internal error: the step of {law.name} writes {written} diagnostic "
                           f"values, diagnostic_shapes() declares {width}")


# Plants, as the kernel sees them: read(plant, x_out) and advance(plant, u, d, f_tip, q, tip,
# tip_chain) -> 1 if MuJoCo raised a warning, else 0. Compiled, each array in the plant tuple
# costs a reference count each time read or advance binds it (twice a step), so the tuples
# hold few arrays.


@kernel(inline=True)
def analytic_read_k(plant, x_out):
    """The analytic plant's state into x_out (4n,)."""
    x_out[:] = plant[1]


@kernel
def analytic_advance_k(plant, u, d, f_tip, q, tip, tip_chain):
    """`AnalyticPlant.step` with d + J_tipᵀ F held (the numpy path's set_* calls and step);
    the tip forces act through the plant's own chain (tip_chain is unused)."""
    c, x, dt, substeps = plant
    extra = np.zeros(d.shape[0])
    if tip:
        extra = tip_forces_torque_k(c, q, f_tip)
    held = d + extra
    state = x.copy()
    for _ in range(substeps):
        state = rk4_k(c, state, u, held, dt)
    x[:] = state
    return 0


#: Rows of the MuJoCo plant's (7, n) index array (`plant_kernels`).
LINK_QPOS, LINK_DOF, ROTOR_QPOS, ROTOR_DOF, ACTUATOR, LINK_BODY, PARENT_BODY = range(7)


@kernel(inline=True)
def mujoco_read_k(plant, x_out):
    """(q, q̇, θ, θ̇) from qpos/qvel into x_out (4n,) (`MujocoPlant.state`)."""
    qpos = plant[4]
    qvel = plant[5]
    idx = plant[6]
    n = idx.shape[1]
    for i in range(n):
        x_out[i] = qpos[idx[LINK_QPOS, i]]
        x_out[n + i] = qvel[idx[LINK_DOF, i]]
        x_out[2 * n + i] = qpos[idx[ROTOR_QPOS, i]]
        x_out[3 * n + i] = qvel[idx[ROTOR_DOF, i]]


@kernel(inline=True)
def mujoco_advance_k(plant, u, d, f_tip, q, tip, tip_chain):
    """MujocoPlant's set_ctrl, set_joint_disturbance, set_tip_forces and step(forward=False);
    tip_chain is the arm's chain (`plant_chain`, the same as MujocoPlant.chain)."""
    mj_step, model, data, substeps = plant[0], plant[1], plant[2], plant[3]
    idx, ctrl, xfrc, axes, warning = plant[6], plant[7], plant[8], plant[9], plant[10]
    for i in range(idx.shape[1]):
        ctrl[idx[ACTUATOR, i]] = u[i]
    link_bodies = idx[LINK_BODY]
    joint_couple_wrenches(d, axes, link_bodies, idx[PARENT_BODY], xfrc)
    if tip:
        tip_wrenches(f_tip, tip_levers_k(tip_chain, q), link_bodies, xfrc)
    for _ in range(substeps):
        mj_step(model, data)
    for i in range(warning.shape[0]):
        if warning[i] > 0:
            return 1
    return 0


@kernel(inline=True)
def all_finite_k(a):
    """np.all(np.isfinite(a)) of a 1-D array, without a temporary."""
    for i in range(a.shape[0]):
        if not np.isfinite(a[i]):
            return False
    return True


@kernel(inline=True)
def all_positive_k(a):
    """not np.any(a <= 0) of a 2-D array (NaN counts as positive, as there), without a temporary."""
    for j in range(a.shape[0]):
        for i in range(a.shape[1]):
            if a[j, i] <= 0.0:
                return False
    return True


@kernel(inline=True)
def observe_k(k, ideal, noise, resolution, rows, plant, tip_chain, tip, values):
    """The sensing half of control step k: rows k of x (the plant's state, `read`), y (the
    sensor model), d (the disturbance, with the tip forces' J_tipᵀ F) and margin; RAN, or
    BAD_STATE (a non-finite x, no margin written) or VIOLATED. values (4, n) is scratch."""
    x_all, y_all, ref_all, d_all, f_all = rows[1], rows[2], rows[3], rows[5], rows[6]
    lower, upper, margin_all, d_signal = rows[7], rows[8], rows[11], rows[13]
    n = ref_all.shape[2]
    # Each step's quantities are computed straight into its rows (no temporaries).
    x = x_all[k]
    read(plant, x)
    if ideal:
        y = y_all[k]
        for i in range(4 * n):
            y[i] = x[i]
    else:
        measure_into_k(x, noise[k], resolution, y_all[k])
    d = d_all[k]
    signal = d_signal[k]
    if tip:
        extra = tip_forces_torque_k(tip_chain, x[:n], f_all[k])
        for i in range(n):
            d[i] = signal[i] + extra[i]
    else:
        for i in range(n):
            d[i] = signal[i]
    if not all_finite_k(x):
        return BAD_STATE
    margin = margin_all[k]
    margins_into_k(constrained_quantities_into_k(x, ref_all[k, 0], values), lower[k],
                   upper[k], margin)
    if not all_positive_k(margin):
        return VIOLATED
    return RAN


@kernel(inline=True)
def actuate_k(k, rows, plant, tip_chain, tip):
    """The acting half of control step k, with row k of u written: RAN, or BAD_CONTROL (a
    non-finite u, nothing applied) or WARNED (MuJoCo warned while it advanced)."""
    x_all, u_all, f_all, d_signal = rows[1], rows[4], rows[6], rows[13]
    n = u_all.shape[1]
    u = u_all[k]
    if not all_finite_k(u):
        return BAD_CONTROL
    if advance(plant, u, d_signal[k], f_all[k], x_all[k][:n], tip, tip_chain):
        return WARNED
    return RAN


@kernel
def run_steps_k(k0, k1, delay, ideal, noise, resolution, rows, law_params, law_state, table,
                plant, tip_chain, tip):
    """Control steps k0..k1-1 (see the module docstring): `observe_k`, the law, `actuate_k`;
    returns (code, k) where it stopped.

    The law's step kernel and the plant's read and advance kernels are the global names
    `law_step`, `read` and `advance`, bound when the loop is compiled (`compiled.jit`'s
    bind): one compiled loop per law and plant, each cached on disk.

    rows = (t, x, y, ref, u, d, f_tip, lower, upper, d_lower, d_upper, margin, diag, d_signal)
    are the runner's arrays (the first axis the step); everything that depends only on t is
    already in them. code is RAN (k = k1) or the reason the run stops at step k.
    """
    t_all, y_all, ref_all, u_all = rows[0], rows[2], rows[3], rows[4]
    lower, upper, d_lower, d_upper, diag_all = rows[7], rows[8], rows[9], rows[10], rows[12]
    values = np.empty((4, ref_all.shape[2]))  # the constrained quantities of each step
    for k in range(k0, k1):
        code = observe_k(k, ideal, noise, resolution, rows, plant, tip_chain, tip, values)
        if code != RAN:
            return code, k
        law_step(t_all[k], y_all[max(k - delay, 0)], ref_all[k], lower[k], upper[k],
                 d_lower[k], d_upper[k], table[k], law_params, law_state, u_all[k],
                 diag_all[k])
        code = actuate_k(k, rows, plant, tip_chain, tip)
        if code != RAN:
            return code, k
    return RAN, k1


@kernel(inline=True)
def env_terms_k(x, x_d, u, z1_scale, torque_scale):
    """The reward's terms of an environment's step: (Σ ((q - x_d)/b)², Σ (u/τ)²), summed over
    the joints in order, with q = x[:n] (4n,), x_d (n,), u (n,) N·m, b = z1_scale rad and
    τ = torque_scale (n,) N·m."""
    tracking = 0.0
    control = 0.0
    for i in range(u.shape[0]):
        z = (x[i] - x_d[i]) / z1_scale
        v = u[i] / torque_scale[i]
        tracking += z * z
        control += v * v
    return tracking, control


@kernel(inline=True)
def env_torque_k(action, clip, bound, normalize, torque_scale, u):
    """u (n,) N·m of an environment's action (n,): clipped to ±bound where `clip`, times
    torque_scale where `normalize`; False (u untouched) when an entry is not finite."""
    n = u.shape[0]
    for i in range(n):
        if not np.isfinite(action[i]):
            return False
    for i in range(n):
        a = action[i]
        if clip:
            a = min(max(a, -bound[i]), bound[i])
        u[i] = a * torque_scale[i] if normalize else a
    return True


@kernel
def env_step_k(k, action, clip, bound, normalize, ideal, noise, resolution, rows, plant,
               tip_chain, tip, z1_scale, torque_scale):
    """An environment's step from its observation at k: row k of u from the action
    (`env_torque_k`), `actuate_k` of step k, then `observe_k` of step k + 1. Returns (code,
    the step it stopped at, and the reward's terms `env_terms_k` of the step's observation):
    (RAN, k + 1, …), or BAD_CONTROL (a non-finite action: nothing done), or the code of step
    k's acting (at k) or of step k + 1's sensing (at k + 1). The observation is row k + 1, or
    row k where the step diverged. The plant's `read` and `advance` are bound as for
    `run_steps_k`."""
    x_all, ref_all, u_all = rows[1], rows[3], rows[4]
    if not env_torque_k(action, clip, bound, normalize, torque_scale, u_all[k]):
        return BAD_CONTROL, k, 0.0, 0.0
    at = k
    code = actuate_k(k, rows, plant, tip_chain, tip)
    if code == RAN:
        at = k + 1
        values = np.empty((4, ref_all.shape[2]))
        code = observe_k(at, ideal, noise, resolution, rows, plant, tip_chain, tip, values)
    row = at if code == RAN or code == VIOLATED else k
    tracking, control = env_terms_k(x_all[row], ref_all[row, 0], u_all[k], z1_scale,
                                    torque_scale)
    return code, at, tracking, control


_MJ_STEP: list = []


def mj_step_pointer():
    """MuJoCo's C ``mj_step(const mjModel*, mjData*)`` as a ctypes function of two addresses.

    It comes from the shared library the ``mujoco`` package ships and its extension is linked
    against, so it is the same loaded library (one set of globals and callbacks).

    Raises:
        OSError: the library is not where the package keeps it.
    """
    if not _MJ_STEP:
        import mujoco

        folder = os.path.dirname(mujoco.__file__)
        found = sorted(glob.glob(os.path.join(folder, "libmujoco.so*"))
                       + glob.glob(os.path.join(folder, "libmujoco*.dylib"))
                       + glob.glob(os.path.join(folder, "mujoco.dll")))
        if not found:
            raise OSError(f"no MuJoCo shared library in {folder}")
        lib = ctypes.CDLL(found[0])
        proto = ctypes.CFUNCTYPE(None, ctypes.c_uint64, ctypes.c_uint64)
        _MJ_STEP.append(proto(("mj_step", lib)))
    return _MJ_STEP[0]


def plant_kernels(plant, substeps: int):
    """(read, advance, plant tuple) of `plant` for `run_steps_k`, or None if it has none."""
    from fjmj.plant import AnalyticPlant, MujocoPlant

    if isinstance(plant, AnalyticPlant):
        state = np.ascontiguousarray(plant._x, dtype=np.float64).copy()
        plant._x = state  # the kernel advances this array in place
        return (analytic_read_k, analytic_advance_k,
                (plant.model.arrays, state, float(plant.dt), int(substeps)))
    if isinstance(plant, MujocoPlant):
        m, d = plant.model, plant.data
        i64 = np.int64
        idx = np.ascontiguousarray(np.stack([  # rows LINK_QPOS .. PARENT_BODY
            plant.link_qpos, plant.link_dof, plant.rotor_qpos, plant.rotor_dof,
            plant.actuators, plant.link_bodies, plant.parent_bodies]).astype(i64))
        return (mujoco_read_k, mujoco_advance_k, (
            mj_step_pointer(), m._address, d._address, int(substeps), d.qpos, d.qvel, idx,
            d.ctrl, d.xfrc_applied, plant.axes, plant.warning_counts))
    return None


def _plant_binding(plant, substeps: int) -> tuple[dict, tuple]:
    """(the bind of `read` and `advance` for `plant`, its plant tuple) (`plant_kernels`).

    Raises:
        ValueError: the plant has no compiled kernels.
    """
    kernels = plant_kernels(plant, substeps)
    if kernels is None:
        raise ValueError(f"no compiled path for the plant {type(plant).__name__}")
    read, advance, plant_tuple = kernels
    return {"read": read, "advance": advance}, plant_tuple


class Loop:
    """The compiled loop of one run: `run(k0, k1)` -> (code, k)."""

    def __init__(self, law: CompiledLaw, plant, substeps: int, *, rows: tuple, noise, sensors,
                 delay: int, tip: bool) -> None:
        bind, plant_tuple = _plant_binding(plant, substeps)
        self.law = law
        self._fn = compiled.jit(run_steps_k, bind={"law_step": law.step, **bind})
        self._args = (
            int(delay), bool(sensors.ideal), noise, np.ascontiguousarray(sensors.step),
            rows, law.params, law.state, np.ascontiguousarray(law.table, dtype=np.float64),
            plant_tuple, plant_chain(plant), bool(tip))

    def run(self, k0: int, k1: int) -> tuple[int, int]:
        """Control steps k0..k1-1; (code, k) as `run_steps_k` returns it."""
        code, k = self._fn(k0, k1, *self._args)
        return int(code), int(k)

    def prepare(self, notify: Callable[[str], None] | None, what: str) -> tuple[float, str]:
        """Compile the loop, or load it from numba's disk cache, with an empty run.

        A compile that takes longer than half a second is announced to `notify` before and
        after, so a first compile is never a silent wait; a cache load (about 0.5-1 s, mostly
        numba importing its own implementations) is not announced.

        Returns:
            (wall time s, source): source "compiled", "cache" or "memory" (this process had
            the loop already), from numba's statistics of the loop's dispatcher.
        """
        fn = self._fn
        if fn.overloads:
            start = time.perf_counter()
            self.run(0, 0)
            return time.perf_counter() - start, "memory"
        cached = _cache_has_entries(fn)
        shown = []

        def announce() -> None:
            shown.append(True)
            if notify is not None:
                notify(f"compiling {self.law.name} for {what} (first run only)…")

        timer = threading.Timer(0.5, announce)
        timer.daemon = True
        start = time.perf_counter()
        if not cached:
            timer.start()
        try:
            self.run(0, 0)
        finally:
            timer.cancel()
        elapsed = time.perf_counter() - start
        source = "cache" if sum(fn.stats.cache_hits.values()) and \
            not sum(fn.stats.cache_misses.values()) else "compiled"
        if source == "compiled" and (shown or elapsed > 0.5) and notify is not None:
            notify(f"compiled {self.law.name} for {what} in {elapsed:.1f} s (cached for later "
                   "runs)")
        return elapsed, source


class EnvStep:
    """An environment's step compiled (`env_step_k`) on one episode's rows and plant:
    `step(k)` -> (code, the step it stopped at, tracking, control)."""

    def __init__(self, plant, substeps: int, *, rows: tuple, noise, sensors, tip: bool,
                 z1_scale: float, torque_scale: np.ndarray, bound: np.ndarray | None,
                 normalize: bool) -> None:
        bind, plant_tuple = _plant_binding(plant, substeps)
        self._fn = compiled.jit(env_step_k, bind=bind)
        scale = np.ascontiguousarray(torque_scale, dtype=np.float64)
        self._action = (bound is not None, scale if bound is None else
                        np.ascontiguousarray(bound, dtype=np.float64), bool(normalize))
        self._args = (bool(sensors.ideal), noise, np.ascontiguousarray(sensors.step), rows,
                      plant_tuple, plant_chain(plant), bool(tip), float(z1_scale), scale)

    def step(self, k: int, action: np.ndarray) -> tuple[int, int, float, float]:
        """Step k with `action` (n,) float64 (`env_step_k`)."""
        return self._fn(k, action, *self._action, *self._args)


def _cache_has_entries(fn) -> bool:
    """Whether numba's disk cache holds a fresh index for the dispatcher `fn` (one written for
    the source file as it is now: numba then loads from there unless the index lacks this
    signature); False when that cannot be told."""
    try:
        return bool(fn._cache._cache_file._load_index())
    except (AttributeError, OSError, ValueError, EOFError):  # other internals: announce
        return False


def plant_chain(plant):
    """The chain whose tip kinematics J_tipᵀ F uses: the plant's true robot."""
    from fjmj import dynamics as dyn

    return dyn.ChainModel.from_params(plant.params).arrays
