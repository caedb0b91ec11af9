"""The MCAP's display-rate protobuf messages of a block, encoded all at once.

Every display message is a Timestamp (field 1, the only part whose length varies) followed by
a body of fixed length: packed ``repeated double`` arrays, nested messages of such arrays,
constant strings and ``optional double`` fields. The body is a byte template with 8-byte slots;
a block's slot values are gathered into one (rows, slots) float64 array and copied into the
templates of all its rows in one numpy assignment, and each message is its row's Timestamp
bytes followed by its row of the template. The bytes equal ``SerializeToString()`` of the
message built with the classes of `fjmj.recording.mcap.messages` (`tests/test_recording.py` compares
them over random values, zeros, -0.0 and NaN): fields in number order, doubles as their
little-endian bits, so NaN stays NaN.

The view-rate /tf messages (whose quaternions protobuf omits when a component is +0.0) are built
with Foxglove's classes, as is the one /scene message.
"""

from __future__ import annotations

import numpy as np

from fjmj.params import RobotParams
from fjmj.recording.mcap import foxglove
from fjmj.recording.mcap import messages as pb

#: The display topics, in the order each display row writes them.
DISPLAY_TOPICS = ("/state", "/reference", "/control", "/disturbance", "/constraints",
                  "/joint_states")
#: Field names, from the one definition in `fjmj.recording.mcap.messages`.
STATE_KEYS = pb.field_names("JointVectors")  # q, dq, theta, dtheta
REFERENCE_KEYS = pb.field_names("Reference")  # x_d … d4x_d
CONSTRAINED = pb.field_names("Constraints")  # z1, x2, x3, x4
BOUND_KEYS = pb.field_names("Bound")  # value, min, max, margin
_LEN, _I64 = 2, 1  # wire types: length-delimited, 64-bit


def varint(value: int) -> bytes:
    """Protobuf's base-128 varint of a non-negative integer."""
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _tag(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


def timestamp_field(ns: int, parts: dict[int, bytes] | None = None) -> bytes:
    """Field 1 holding ``google.protobuf.Timestamp`` of `ns` (≥ 0) nanoseconds; zero parts are
    left out, as proto3 writes them. `parts` caches the encoded seconds (keys < 0) and nanos."""
    parts = {} if parts is None else parts
    sec, nsec = divmod(ns, 1_000_000_000)
    head = parts.get(~sec)
    if head is None:
        head = parts[~sec] = b"\x08" + varint(sec) if sec else b""
    tail = parts.get(nsec)
    if tail is None:
        tail = parts[nsec] = b"\x10" + varint(nsec) if nsec else b""
    return b"\x0a" + varint(len(head) + len(tail)) + head + tail


class Body:
    """A fixed-length message body: constant bytes and 8-byte double slots, each naming a
    column of the block's value array. Fields must be added in number order."""

    def __init__(self) -> None:
        self.parts: list[bytes | int] = []

    def __len__(self) -> int:
        return sum(8 if isinstance(p, int) else len(p) for p in self.parts)

    def doubles(self, field: int, columns) -> Body:
        """A packed ``repeated double`` of the values in `columns` (left out if empty)."""
        columns = list(columns)
        if columns:
            self.parts += [_tag(field, _LEN) + varint(8 * len(columns)), *columns]
        return self

    def double(self, field: int, column: int) -> Body:
        """An ``optional double`` (written whatever its value)."""
        self.parts += [_tag(field, _I64), column]
        return self

    def string(self, field: int, text: str) -> Body:
        data = text.encode()
        if data:
            self.parts.append(_tag(field, _LEN) + varint(len(data)) + data)
        return self

    def message(self, field: int, body: Body) -> Body:
        """A nested message (written even if empty, as a set message field is)."""
        self.parts.append(_tag(field, _LEN) + varint(len(body)))
        self.parts += body.parts
        return self


class Template:
    """Encodes rows of a (rows, W) value array with one `Body` per row, after its prefix."""

    def __init__(self, body: Body) -> None:
        self.size = len(body)
        template = bytearray()
        positions, columns = [], []
        for part in body.parts:
            if isinstance(part, int):
                positions.append(len(template))
                columns.append(part)
                template += bytes(8)
            else:
                template += part
        self.template = np.frombuffer(bytes(template), dtype=np.uint8)
        self.columns = np.array(columns, dtype=np.int64)
        self.bytes = (np.array(positions, dtype=np.int64)[:, None]
                      + np.arange(8)).reshape(-1)  # every byte of every slot

    def bodies(self, values: np.ndarray) -> bytes:
        """The bodies of all rows of `values`, concatenated (each `size` bytes)."""
        out = np.empty((values.shape[0], self.size), dtype=np.uint8)
        out[:] = self.template
        if self.columns.size and values.shape[0]:
            slots = np.ascontiguousarray(values[:, self.columns], dtype="<f8")
            out[:, self.bytes] = slots.view(np.uint8).reshape(values.shape[0], -1)
        return out.tobytes()


class BlockEncoder:
    """Display-rate (/state … /joint_states) and view-rate (/tf) messages of an n-link arm.

    The joint states' accelerations are backward differences of the recorded velocities,
    (v_k − v_{k−1})/Δt over the control period Δt; the encoder keeps the last velocities of each
    block for the next one (blocks come in order). At step 0 the field is left out.

    Args:
        params: the robot (its stiffness gives the link joints' effort; its links the frames).
        has_d_hat: whether the run records ``diag/d_hat`` (else /disturbance.d_hat is empty).
        control_period: s, Δt between recorded steps.
    """

    def __init__(self, params: RobotParams, *, has_d_hat: bool, control_period: float) -> None:
        self.n = n = params.n
        self.has_d_hat = has_d_hat
        self.dt = float(control_period)
        self.stiffness = np.asarray(params.stiffness, dtype=np.float64)
        self._previous: tuple[int, np.ndarray] | None = None  # (step, velocities (2n,))
        # Columns of the display value array (see `display`).
        col = iter(range(10**6))
        x = [next(col) for _ in range(4 * n)]
        y = [next(col) for _ in range(4 * n)]
        ref = [next(col) for _ in range(5 * n)]
        u = [next(col) for _ in range(n)]
        d = [next(col) for _ in range(n)]
        d_hat = [next(col) for _ in range(n)] if has_d_hat else []
        f_tip = [next(col) for _ in range(3 * n)]
        bounds = [[next(col) for _ in range(4 * n)] for _ in BOUND_KEYS]
        spring = [next(col) for _ in range(n)]
        accel = [next(col) for _ in range(2 * n)]
        self.display_width = next(col)

        def joint_rows(columns, message) -> Body:
            body = Body()
            for j, key in enumerate(STATE_KEYS):
                body.doubles(pb.field_number(message, key), columns[j * n:(j + 1) * n])
            return body

        f = pb.field_number
        state = joint_rows(x, pb.State).message(f(pb.State, "measured"),
                                                joint_rows(y, pb.JointVectors))
        reference = Body()
        for k, key in enumerate(REFERENCE_KEYS):
            reference.doubles(f(pb.Reference, key), ref[k * n:(k + 1) * n])
        control = Body().doubles(f(pb.Control, "u"), u)
        disturbance = (Body().doubles(f(pb.Disturbance, "d"), d)
                       .doubles(f(pb.Disturbance, "d_hat"), d_hat)
                       .doubles(f(pb.Disturbance, "f_tip"), f_tip))
        constraints = Body()
        for j, name in enumerate(CONSTRAINED):
            bound = Body()
            for m, key in enumerate(BOUND_KEYS):
                bound.doubles(f(pb.Bound, key), bounds[m][j * n:(j + 1) * n])
            constraints.message(f(pb.Constraints, name), bound)
        self._topics = [Template(b) for b in (state, reference, control, disturbance,
                                              constraints)]

        def joint_states(with_acceleration: bool) -> Template:
            joints = [(f"link_joint_{i}", x[i], x[n + i], accel[i], spring[i])
                      for i in range(n)]
            joints += [(f"rotor_joint_{i}", x[2 * n + i], x[3 * n + i], accel[n + i], u[i])
                       for i in range(n)]
            body = Body()
            for name, pos, vel, acc, effort in joints:
                joint = Body().string(f(pb.JointState, "name"), name)
                joint.double(f(pb.JointState, "position"), pos)
                joint.double(f(pb.JointState, "velocity"), vel)
                if with_acceleration:
                    joint.double(f(pb.JointState, "acceleration"), acc)
                joint.double(f(pb.JointState, "effort"), effort)
                body.message(f(pb.JointStates, "joints"), joint)
            return Template(body)

        self._joints = joint_states(True)
        self._joints_first = joint_states(False)  # step 0: no earlier velocity

        # One FrameTransforms, its fields set again for each /tf message (the bytes are those
        # of a fresh message: a proto3 double set to +0.0 is left out either way).
        links, rotors = foxglove.frame_names(n)
        self._tf = pb.FrameTransforms()
        for parent, link, rotor, offset in zip(["world", *links[:-1]], links, rotors,
                                               foxglove.frame_offsets(params).tolist(),
                                               strict=True):
            for child in (link, rotor):
                tf = self._tf.transforms.add(parent_frame_id=parent, child_frame_id=child)
                tf.timestamp.SetInParent()
                tf.translation.CopyFrom(pb.Vector3(x=offset[0], y=offset[1], z=offset[2]))
                tf.rotation.SetInParent()
        self._stamp_parts: dict[int, bytes] = {}

    def _accelerations(self, block: dict[str, np.ndarray], start: int) -> np.ndarray:
        """(rows, 2n) backward-difference accelerations of q and θ at every row of the block
        (NaN where the earlier velocity is unknown); remembers the block's last velocities."""
        n = self.n
        x = block["x"]
        v = np.concatenate([x[:, n:2 * n], x[:, 3 * n:]], axis=1)
        before = np.full((1, 2 * n), np.nan)
        if self._previous is not None and self._previous[0] == start - 1:
            before[0] = self._previous[1]
        acc = np.diff(np.concatenate([before, v]), axis=0) / self.dt
        if len(v):
            self._previous = (start + len(v) - 1, v[-1].copy())
        return acc

    def display(self, block: dict[str, np.ndarray], start: int,
                steps: np.ndarray, ns: np.ndarray) -> list[bytes]:
        """The display messages at `steps` (global step indices, int64, ascending, inside the
        block that begins at step `start`) and times `ns` (int64 ns): for each step, one
        message per topic of `DISPLAY_TOPICS`, in that order. Call it for every block, in
        order, also when `steps` is empty (the accelerations need the previous block)."""
        acc = self._accelerations(block, start)
        if steps.size == 0:
            return []
        n = self.n
        rows = steps - start
        xv = block["x"][rows]
        ref = block["ref"][rows]
        parts = [xv, block["y"][rows], ref.reshape(rows.size, -1), block["u"][rows],
                 block["d"][rows]]
        if self.has_d_hat:
            parts.append(block["diag/d_hat"][rows])
        parts.append(block["f_tip"][rows].reshape(rows.size, -1))
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's ±inf, recorded
            value = np.stack([xv[:, :n] - ref[:, 0], xv[:, n:2 * n], xv[:, 2 * n:3 * n],
                              xv[:, 3 * n:]], axis=1)
            spring = self.stiffness * (xv[:, 2 * n:3 * n] - xv[:, :n])
        parts += [value.reshape(rows.size, -1), (-block["lower"][rows]).reshape(rows.size, -1),
                  block["upper"][rows].reshape(rows.size, -1),
                  block["margin"][rows].reshape(rows.size, -1), spring, acc[rows]]
        values = np.concatenate(parts, axis=1)
        bodies = [t.bodies(values) for t in self._topics]
        sizes = [t.size for t in self._topics]
        first = steps[0] == 0
        joints = self._joints.bodies(values[1:] if first else values)
        out: list[bytes] = []
        for r, t in enumerate(ns.tolist()):
            stamp = timestamp_field(t, self._stamp_parts)
            out += [stamp + body[r * size:(r + 1) * size]
                    for body, size in zip(bodies, sizes, strict=True)]
            if first and r == 0:
                out.append(stamp + self._joints_first.bodies(values[:1]))
            else:
                i = r - 1 if first else r
                out.append(stamp + joints[i * self._joints.size:(i + 1) * self._joints.size])
        return out

    def view(self, block: dict[str, np.ndarray], start: int, steps: np.ndarray,
             ns: np.ndarray) -> list[bytes]:
        """The /tf messages at `steps` (inside the block that begins at `start`) at times `ns`
        (int64 ns), one ``foxglove.FrameTransforms`` per step."""
        if steps.size == 0:
            return []
        n = self.n
        xv = block["x"][steps - start]
        links = foxglove.y_rotation(np.nan_to_num(xv[:, :n]))  # (rows, n, 4)
        rotors = foxglove.y_rotation(np.nan_to_num(xv[:, 2 * n:3 * n]))
        quats = np.stack([links, rotors], axis=2).reshape(steps.size, 2 * n, 4).tolist()
        message, out = self._tf, []
        transforms = list(message.transforms)
        for r, t in enumerate(ns.tolist()):
            sec, nsec = divmod(t, 1_000_000_000)
            for tf, (qx, qy, qz, qw) in zip(transforms, quats[r], strict=True):
                tf.timestamp.seconds, tf.timestamp.nanos = sec, nsec
                rot = tf.rotation
                rot.x, rot.y, rot.z, rot.w = qx, qy, qz, qw
            out.append(message.SerializeToString())
        return out
