"""Native Rerun recording of a run: the 3D arm, Figures 2-7 as time series, and a blueprint.

Everything goes through ``send_columns`` over the whole run (never a per-step call), on two
timelines: ``sim_time`` (timedelta64[ns]) and ``step`` (control step index). Time series are at
the full control rate; the 3D view is decimated to the scenario's view rate.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from fjmj import kinematics as kin
from fjmj import mjcf
from fjmj.params import RobotParams
from fjmj.recording.columns import PAPER_DIAGNOSTICS, diagnostic_series
from fjmj.recording.mcap import foxglove
from fjmj.recording.writer import PARTIAL_SUFFIX
from fjmj.runner import RunResult

APPLICATION_ID = "fjmj"
TRAIL_SECONDS = 2.0  # s of tip path shown behind the tip
TORQUE_ARROW_SCALE = 0.2  # m per N·m for the joint disturbance couples
FORCE_ARROW_SCALE = 0.2  # m per N for tip forces
RED, LIGHT, BLUE, ORANGE = [220, 50, 50], [225, 225, 225], [60, 120, 220], [230, 130, 40]
STATES = (("x1", "rad"), ("x2", "rad/s"), ("x3", "rad"), ("x4", "rad/s"))
#: (entity folder, tab title) of each figure, in the paper's order.
FIGURES = (("fig2_link_states", "Fig. 2 link states x1, x2"),
           ("fig3_rotor_states", "Fig. 3 rotor states x3, x4"),
           ("fig4_virtual_controls", "Fig. 4 virtual controls α"),
           ("fig5_filters", "Fig. 5 filter states γ"),
           ("fig6_disturbance", "Fig. 6 d̂ and d"),
           ("fig7_input", "Fig. 7 control input u"),
           ("margins", "constraint margins"),
           ("diagnostics", "controller diagnostics"))
#: Bytes the .rrd's file system must have free before Rerun opens the file. Rerun's `save`
#: can block for ever when its file writer fails during it (the writer's thread is gone while
#: the flush that `save` makes waits for its answer; seen with 4 KiB free), so a file system
#: with less than this, several times what `save` writes (the header and blueprint: 90 KiB for
#: 2 links, 165 KiB for 7), is refused here, as ENOSPC. A 20 s run's .rrd is megabytes; a
#: very short run's (450 KiB for 0.3 s of the 7-link arm) that would still have fitted is
#: refused the same way.
MIN_FREE_BYTES = 1 << 20
#: s a flush may wait for Rerun's file writer (its default waits for ever, the same hang).
FLUSH_TIMEOUT = 120.0


@dataclass(frozen=True)
class _Panel:
    """One time-series panel: k series sharing an entity (and one copy of the time columns)."""

    entity: str
    names: list[str]
    colors: list[list[int]]
    widths: list[float]
    values: Callable[[dict], list[np.ndarray]]  # the block's arrays -> k (T,) series


PALETTE = ([60, 120, 220], [230, 130, 40], [60, 170, 90], [150, 90, 200], [200, 60, 140],
           [90, 90, 90], [30, 180, 200])


def _palette(count: int) -> list[list[int]]:
    return [PALETTE[i % len(PALETTE)] for i in range(count)]


def panels_of(shapes: dict[str, tuple[int, ...]], n: int) -> list[_Panel]:
    """Every figure's panels for a run whose arrays have these per-step `shapes`.

    The constraint bounds are series of their own in each state panel (red), beside the value
    (blue) and, for x1, the reference x_d.
    """
    out: list[_Panel] = []

    def add(folder: str, panel: str, values, names, colors, widths) -> None:
        out.append(_Panel(f"/plots/{folder}/{panel}", names, colors, widths, values))

    def state(j: int, i: int):
        def values(a: dict) -> list[np.ndarray]:
            lo, hi = -a["lower"][:, j, i], a["upper"][:, j, i]
            if j == 0:
                ref = a["ref"][:, 0, i]
                return [a["x"][:, i], ref, ref + lo, ref + hi]
            return [a["x"][:, j * n + i], lo, hi]
        return values

    for j, (sym, unit) in enumerate(STATES):
        folder = FIGURES[0][0] if j < 2 else FIGURES[1][0]
        for i in range(n):
            names, colors, widths = [f"{sym},{i + 1} [{unit}]"], [BLUE], [1.5]
            if j == 0:
                names.append(f"x_d{i + 1} [rad]")
                colors.append(LIGHT)
                widths.append(1.0)
            add(folder, f"{sym}_{i + 1}", state(j, i), [*names, "lower bound", "upper bound"],
                [*colors, RED, RED], [*widths, 1.0, 1.0])
    paper = all(key in shapes for key in PAPER_DIAGNOSTICS)
    for folder, key, sym, steps in (("fig4_virtual_controls", "diag/alpha", "alpha", (1, 2, 3)),
                                    ("fig5_filters", "diag/gamma", "gamma", (2, 3, 4))):
        if not paper:
            continue
        for r, j in enumerate(steps):
            add(folder, f"{sym}_{j}",
                lambda a, key=key, r=r: [a[key][:, r, i] for i in range(n)],
                [f"{sym}_{j},{i + 1}" for i in range(n)], _palette(n), [1.5] * n)
    for j, (sym, unit) in enumerate(STATES):
        add("margins", f"{sym}", lambda a, j=j: [a["margin"][:, j, i] for i in range(n)],
            [f"margin {sym},{i + 1} [{unit}]" for i in range(n)], _palette(n), [1.5] * n)
    if not paper:
        for key in sorted(k for k in shapes if k.startswith("diag/")):
            names = list(diagnostic_series(np.zeros((1, *shapes[key]))))
            if names:
                add("diagnostics", key.removeprefix("diag/"),
                    lambda a, key=key, names=names: [diagnostic_series(a[key])[k]
                                                     for k in names],
                    names, _palette(len(names)), [1.5] * len(names))
    hat = "diag/d_hat" in shapes
    for i in range(n):
        names, colors = [f"d{i + 1} [N·m]"], [LIGHT]
        if hat:
            names.append(f"d̂{i + 1} [N·m]")
            colors.append(ORANGE)
        add("fig6_disturbance", f"joint_{i + 1}",
            lambda a, i=i: [a["d"][:, i], *([a["diag/d_hat"][:, i]] if hat else [])],
            names, colors, [2.0, 1.5][:len(names)])
    add("fig7_input", "u", lambda a: [a["u"][:, i] for i in range(n)],
        [f"u{i + 1} [N·m]" for i in range(n)], _palette(n), [1.5] * n)
    return out


class _KeyLog(dict):
    """A dict that notes which keys are read."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.read: set[str] = set()

    def __getitem__(self, key: str):
        self.read.add(key)
        return super().__getitem__(key)


def keys_used(panels: list[_Panel], shapes: dict[str, tuple[int, ...]]) -> set[str]:
    """The arrays the panels read (by calling them on one row of zeros), and what the 3D arm
    and the time columns read."""
    log = _KeyLog({key: np.zeros((1, *shape)) for key, shape in shapes.items()})
    for panel in panels:
        panel.values(log)
    return log.read | {"t", "x", "d", "f_tip"}


#: A one-row example of each archetype's columns, as Rerun builds them (`_column_kinds`).
_EXAMPLES = {
    "scalars": lambda: rr.Scalars.columns(scalars=np.zeros(1)),
    "transform": lambda: rr.Transform3D.columns(translation=np.zeros((1, 3)),
                                                quaternion=[[0.0, 0.0, 0.0, 1.0]]),
    "arrows": lambda: rr.Arrows3D.columns(origins=np.zeros((1, 3)), vectors=np.zeros((1, 3))),
}


@functools.cache
def _column_kinds(archetype: str) -> tuple[tuple[str, object, pa.DataType], ...]:
    """(field, descriptor, Arrow type) of each column of an `_EXAMPLES` archetype, in Rerun's
    order."""
    return tuple((str(c.component_descriptor()).rsplit(":", 1)[-1], c.component_descriptor(),
                  c.as_arrow_array().type) for c in _EXAMPLES[archetype]())


@dataclass(frozen=True, eq=False)
class _ArrowColumn:
    """A component column already in Arrow form: Rerun's ComponentBatchLike interface over
    `array` (what ``send_columns`` reads of a column), without the archetype's conversions."""

    descriptor: object
    array: pa.Array

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def arrow_columns(archetype: str, per_row: int, **fields: np.ndarray) -> list[_ArrowColumn]:
    """The columns of `archetype` ("scalars", "transform" or "arrows") whose rows each hold
    `per_row` instances: `fields` maps each column's field name to its values, (R·per_row,)
    for scalars or (R·per_row, width) for fixed-size vectors. The same descriptors, Arrow
    types and values as ``rr.Scalars.columns(...)`` (or Transform3D's, Arrows3D's)
    ``.partition([per_row] * R)`` build, built directly (vectors rounded to float32 as
    Rerun does)."""
    rows = len(next(iter(fields.values()))) // per_row
    offsets = pa.array(np.arange(0, rows * per_row + 1, per_row, dtype=np.int32))
    out = []
    for field, descriptor, arrow_type in _column_kinds(archetype):
        values = np.asarray(fields[field])
        item = arrow_type.value_type
        if pa.types.is_fixed_size_list(item):
            flat = pa.FixedSizeListArray.from_arrays(
                np.ascontiguousarray(values, dtype=np.float32).reshape(-1), type=item)
        else:
            flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
        out.append(_ArrowColumn(descriptor, pa.ListArray.from_arrays(offsets, flat,
                                                                      type=arrow_type)))
    return out


def scalar_rows(values: list[np.ndarray]) -> _ArrowColumn:
    """The Scalars column of k (T,) series: one row of k scalars per step (what
    ``rr.Scalars.columns(scalars=(T, k) values).partition([k] * T)`` builds)."""
    count, k = len(values[0]), len(values)
    data = np.empty((count, k))
    for j, v in enumerate(values):
        data[:, j] = v
    return arrow_columns("scalars", k, scalars=data.reshape(-1))[0]


@functools.cache
def _strip_type() -> pa.DataType:
    """The Arrow type of Rerun's LineStrip3D batch (a list of 3-float points per strip)."""
    return rr.components.LineStrip3DBatch([[[0.0, 0.0, 0.0]]]).as_arrow_array().type


def _quat_z_to(direction: np.ndarray) -> list[float]:
    q = foxglove.z_axis_to(direction)
    return [q["x"], q["y"], q["z"], q["w"]]


def _arm_static(rec: rr.RecordingStream, params: RobotParams) -> None:
    """The arm's shapes, tip trail style and arrow colours (static)."""
    u = mjcf.link_direction(params)
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for i in range(params.n):
        rec.log(f"/world/link_{i}", rr.Capsules3D(
            lengths=[float(params.length[i])], radii=[mjcf.LINK_RADIUS],
            quaternions=[_quat_z_to(u)], colors=[BLUE]), static=True)
        rotor = f"/world/rotor_{i}"
        half = np.sqrt(0.5)
        rec.log(rotor, rr.Cylinders3D(lengths=[2 * mjcf.ROTOR_HALF_LENGTH],
                                      radii=[mjcf.ROTOR_RADIUS],
                                      centers=[[0.0, mjcf.ROTOR_OFFSET_Y, 0.0]],
                                      quaternions=[[half, 0.0, 0.0, half]], colors=[ORANGE]),
                static=True)
        rec.log(f"{rotor}/mark", rr.Boxes3D(centers=[0.06 * u + [0, mjcf.ROTOR_OFFSET_Y - 0.035,
                                                                  0]],
                                            half_sizes=[[0.01, 0.005, 0.01]],
                                            colors=[[255, 255, 255]], fill_mode="solid"),
                static=True)
    rec.log("/world/tip_trail", rr.LineStrips3D.from_fields(colors=[[240, 200, 60]],
                                                            radii=[0.008]), static=True)
    rec.log("/world/disturbance/joint_torque", rr.Arrows3D.from_fields(colors=[RED]),
            static=True)
    rec.log("/world/disturbance/tip_force", rr.Arrows3D.from_fields(colors=[[200, 0, 200]]),
            static=True)


def blueprint(panels: dict[str, list[str]], reach: float) -> rrb.Blueprint:
    """The default layout: 3D arm and scenario text left, one tab per paper figure right."""
    tabs = []
    for folder, title in FIGURES:
        views = [rrb.TimeSeriesView(origin=p, name=p.rsplit("/", 1)[-1])
                 for p in panels.get(folder, [])]
        if views:
            tabs.append(rrb.Grid(*views, name=title))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(
                origin="/world", name="arm",
                eye_controls=rrb.EyeControls3D(position=[0.3 * reach, -2.2 * reach, 0.3 * reach],
                                               look_target=[0.0, 0.0, 0.0],
                                               eye_up=[0.0, 0.0, 1.0])),
                         rrb.TextDocumentView(origin="/scenario", name="scenario"),
                         row_shares=[3, 2]),
            rrb.Tabs(*tabs, name="figures"),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=True,
    )


class RrdWriter:
    """Streams the Rerun recording of one run to ``path``.partial, block by block.

    The blueprint and the static parts go first; `write_rows` sends a block's time series
    (full rate) and 3D arm (view rate) with ``send_columns``, and Rerun's own threads encode
    and write them; `close` adds the scenario text with the run's status, flushes and renames
    the file to `path`. The same rows in one block or in many give the same recording. Each
    ``send_columns`` has a fixed cost, so blocks can be gathered (`add`) and sent together
    (`send`): `write_rows` sends once `batch_steps` steps are waiting.

    Args:
        path: the .rrd to write.
        params: the robot.
        shapes: per-step shape of every recorded array (key -> shape), as the run records them.
        dt: s, the control period.
        name: the scenario's name (the recording id is ``fjmj-<name>``).
        scenario_text: the scenario TOML, shown beside the 3D view.
        view_rate: Hz, the rate of the 3D view.
        batch_steps: steps gathered before `write_rows` sends them (0: send every block).
    """

    def __init__(self, path: str | Path, params: RobotParams, *,
                 shapes: dict[str, tuple[int, ...]], dt: float, name: str, scenario_text: str,
                 view_rate: float, batch_steps: int = 0) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.params, self.n, self.name, self.text = params, params.n, name, scenario_text
        self.dt_ns = round(dt * 1e9)
        self.stride = max(1, round(1.0 / (view_rate * dt)))
        self.keep = max(2, round(TRAIL_SECONDS / dt))  # trail length, control steps
        self.panels = panels_of(shapes, params.n)
        self._keys = keys_used(self.panels, shapes)  # what `add` keeps of a block
        self._tips = np.zeros((0, 3))  # the end effector at the last `keep` steps
        self._arm = False  # arm statics logged
        self.batch_steps = batch_steps
        self._waiting: list[dict[str, np.ndarray]] = []  # blocks added, not sent yet
        self._waiting_start = self._waiting_steps = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _check_room(self.partial)
        self.rec = rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"fjmj-{name}")
        folders: dict[str, list[str]] = {folder: [] for folder, _ in FIGURES}
        for panel in self.panels:
            folders[panel.entity.split("/")[2]].append(panel.entity)
        rec.save(self.partial,
                 default_blueprint=blueprint(folders, float(params.length.sum())))
        for panel in self.panels:
            rec.log(panel.entity, rr.SeriesLines(names=panel.names, colors=panel.colors,
                                                 widths=panel.widths), static=True)

    def write_rows(self, block: dict[str, np.ndarray], start: int) -> None:
        """Send a block whose arrays hold steps start, start + 1, … (once `batch_steps` steps
        are waiting, with the blocks added before it)."""
        if not self._waiting and len(block["t"]) >= self.batch_steps:
            self._send(block, start)
            return
        self.add(block, start)
        self.send(at_least=self.batch_steps)

    def copy(self, block: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A copy of the arrays of `block` the recording reads."""
        return {key: np.array(arr) for key, arr in block.items() if key in self._keys}

    def add(self, block: dict[str, np.ndarray], start: int, *, copy: bool = True) -> None:
        """Keep a block (steps start, start + 1, …) to send later, a copy of it unless `copy`
        is False (the caller hands it over); blocks are added in order."""
        if not self._waiting:
            self._waiting_start = start
        self._waiting.append(self.copy(block) if copy else block)
        self._waiting_steps += len(block["t"])

    def send(self, *, at_least: int = 0) -> None:
        """Send the blocks added so far, if at least `at_least` steps are waiting."""
        if not self._waiting or self._waiting_steps < at_least:
            return
        blocks, self._waiting, self._waiting_steps = self._waiting, [], 0
        block = blocks[0] if len(blocks) == 1 else {
            key: np.concatenate([b[key] for b in blocks]) for key in blocks[0]}
        self._send(block, self._waiting_start)

    def _send(self, block: dict[str, np.ndarray], start: int) -> None:
        rec = self.rec
        count = len(block["t"])
        steps = np.arange(start, start + count)
        full = [rr.TimeColumn("sim_time", duration=(steps * self.dt_ns).astype(
                    "timedelta64[ns]")),
                rr.TimeColumn("step", sequence=steps)]
        for panel in self.panels:
            rec.send_columns(panel.entity, indexes=full,
                             columns=[scalar_rows(panel.values(block))])
        self._send_arm(block, start, steps)

    def _send_arm(self, block: dict, start: int, steps: np.ndarray) -> None:
        """Links, rotors, tip trail and disturbance arrows at the view-rate steps of the
        block, in the world frame."""
        rec, n, stride = self.rec, self.n, self.stride
        x = np.nan_to_num(block["x"])
        q, theta = x[:, :n], x[:, 2 * n:3 * n]
        all_joints = kin.joint_positions(self.params, q)  # (T, n + 1, 3), every step
        tips = np.concatenate([self._tips, all_joints[:, -1]])  # steps first .. start + T - 1
        first = start - len(self._tips)
        self._tips = tips[-self.keep:]
        local = np.flatnonzero(steps % stride == 0)
        if local.size == 0:
            return
        if not self._arm:
            _arm_static(rec, self.params)
            self._arm = True
        rows = steps[local]
        times = [rr.TimeColumn("sim_time", duration=(rows * self.dt_ns).astype(
                     "timedelta64[ns]")),
                 rr.TimeColumn("step", sequence=rows)]
        joints = all_joints[local]
        psi = np.cumsum(q[local], axis=1)  # link rotation from the home pose
        for i in range(n):
            rec.send_columns(f"/world/link_{i}", indexes=times, columns=arrow_columns(
                "transform", 1, translation=joints[:, i],
                quaternion=foxglove.y_rotation(psi[:, i])))
            rotor_angle = (psi[:, i - 1] if i > 0 else 0.0) + theta[local, i]
            rec.send_columns(f"/world/rotor_{i}", indexes=times, columns=arrow_columns(
                "transform", 1, translation=joints[:, i],
                quaternion=foxglove.y_rotation(rotor_angle)))
        # Tip trail: the last TRAIL_SECONDS of the end effector's path, one strip per frame
        # (tips[max(0, k - keep) : k + 1 : stride] for each frame k, built as one Arrow list).
        begin = np.maximum(0, rows - self.keep) - first
        count = (rows + 1 - first - begin + stride - 1) // stride
        offsets = np.concatenate([[0], np.cumsum(count)])
        index = np.repeat(begin - stride * offsets[:-1], count) + stride * np.arange(offsets[-1])
        points = pa.FixedSizeListArray.from_arrays(
            np.ascontiguousarray(tips[index], dtype=np.float32).reshape(-1),
            type=_strip_type().value_type)
        strips = pa.ListArray.from_arrays(offsets.astype(np.int32), points,
                                          type=_strip_type())
        rec.send_columns("/world/tip_trail", indexes=times,
                         columns=rr.LineStrips3D.columns(strips=strips).partition(
                             np.ones(rows.size, dtype=np.int64)))
        # Disturbances: each joint couple d_i as a torque vector on its axis (right-hand
        # rule), each tip force at its tip; lengths scale with magnitude.
        d = np.nan_to_num(block["d"][local])
        f_tip = block["f_tip"][local]
        rec.send_columns("/world/disturbance/joint_torque", indexes=times,
                         columns=arrow_columns(
                             "arrows", n, origins=joints[:, :n].reshape(-1, 3),
                             vectors=(TORQUE_ARROW_SCALE * d[..., None] * kin.AXIS).reshape(
                                 -1, 3)))
        rec.send_columns("/world/disturbance/tip_force", indexes=times,
                         columns=arrow_columns(
                             "arrows", n, origins=joints[:, 1:].reshape(-1, 3),
                             vectors=(FORCE_ARROW_SCALE * f_tip).reshape(-1, 3)))

    def close(self, meta: dict[str, str], status: str, message: str) -> Path:
        """Add the scenario text with the run's `status` and `message`, finish the file and
        rename it to `path` (`meta`, the MCAP's result record, is not part of the .rrd)."""
        self.send()
        self.rec.log("/scenario", rr.TextDocument(
            f"# {self.name}\n\nstatus: **{status}**: {message}\n\n```toml\n{self.text}\n```\n",
            media_type=rr.MediaType.MARKDOWN), static=True)
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as exc:  # Rerun's file writer stopped: one of its writes failed
            raise _write_failed(self.partial, exc) from None
        self.rec.disconnect()
        self.partial.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Stop writing and remove the unfinished file."""
        self.rec.disconnect()
        self.partial.unlink(missing_ok=True)


def _check_room(path: Path) -> None:
    """Raise ENOSPC for `path` when its file system has less than MIN_FREE_BYTES free (for
    this user); a file system that cannot tell passes."""
    import errno

    try:
        stat = os.statvfs(path.parent)
    except (AttributeError, OSError):
        return
    if stat.f_bavail * stat.f_frsize < MIN_FREE_BYTES:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


def _write_failed(path: Path, exc: RuntimeError) -> OSError:
    """The OSError for a .rrd whose writer thread stopped (Rerun says why only in its log):
    ENOSPC when its file system has no room left, else EIO with Rerun's words."""
    import errno
    import shutil

    try:
        full = shutil.disk_usage(path.parent).free < 64 * 1024
    except OSError:
        full = False
    if full:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    return OSError(errno.EIO, f"Rerun's file writer stopped ({exc})", str(path))


def write_rrd(result: RunResult, params: RobotParams, path: str | Path, *, name: str,
              scenario_text: str, view_rate: float) -> Path:
    """Write the Rerun recording of `result` to `path` (.rrd) with its default blueprint."""
    writer = RrdWriter(path, params, shapes={k: v.shape[1:] for k, v in result.arrays.items()},
                       dt=result.dt, name=name, scenario_text=scenario_text,
                       view_rate=view_rate)
    try:
        if result.n_samples:
            writer.write_rows(result.arrays, 0)
    except BaseException:
        writer.abort()
        raise
    return writer.close({}, result.status, result.message)
