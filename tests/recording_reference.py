"""The recorder written the plain way, kept as the slow reference for the bulk one.

One message object per message, built with the protobuf classes (Foxglove's and fjmj's),
``SerializeToString`` and ``mcap.Writer.add_message`` per message, schemas registered by
mcap-protobuf-support: the plain reading of docs/recording.md. `tests/test_recording.py`
checks that `McapRecorder` writes the same bytes (rollout_test's ``py_rollout`` pattern).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from fjmj.params import RobotParams
from fjmj.recording import columns
from fjmj.recording.mcap import foxglove
from fjmj.recording.mcap import messages as pb
from fjmj.recording.mcap.recorder import (
    BLOCK_ENCODING,
    BLOCK_HEADER,
    BLOCK_SCHEMA,
    BLOCK_TOPIC,
    CHUNK_SIZE,
    PROTO_CHANNELS,
    block_schema,
)


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


class ReferenceRecorder:
    """The first McapRecorder: writes `path` directly (no .partial, no timing)."""

    def __init__(self, path: str | Path, *, params: RobotParams, layout: list[columns.ArraySpec],
                 control_period: float, display_rate: float, view_rate: float,
                 metadata: dict[str, dict[str, str]]) -> None:
        self.path = Path(path)
        self.params, self.layout, self.n = params, layout, params.n
        self.dt = control_period
        self.dt_ns = round(control_period * 1e9)
        self.display_stride = max(1, round(1.0 / (display_rate * control_period)))
        self.view_stride = max(1, round(1.0 / (view_rate * control_period)))
        self.offsets = foxglove.frame_offsets(params).tolist()
        self._blocks = 0  # block messages written
        self._file = open(self.path, "wb")
        self.writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                             enable_data_crcs=True)
        self.writer.start(profile="", library="fjmj")
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)
        sid = self.writer.register_schema(BLOCK_SCHEMA, "jsonschema", json.dumps(
            block_schema(layout), separators=(",", ":")).encode())
        self.block_channel = self.writer.register_channel(BLOCK_TOPIC, BLOCK_ENCODING, sid)
        self.ch = {topic: self.writer.register_channel(topic, "protobuf",
                                                        register_schema(self.writer, cls))
                   for topic, cls in PROTO_CHANNELS.items()}
        self._add(self.ch["/scene"], 0, foxglove.arm_scene(params))
        self.writer.flush()

    def _add(self, channel: int, ns: int, message) -> None:
        self.writer.add_message(channel, log_time=ns, data=message.SerializeToString(),
                                publish_time=ns)

    def write_block(self, arrays: dict[str, np.ndarray], start: int, stop: int) -> None:
        """Write rows start..stop-1 (full rate, display rate, view rate) and flush them."""
        block = columns.flatten(arrays, self.layout, start, stop)
        payload = BLOCK_HEADER.pack(start, stop - start, block.shape[0]) + \
            block.astype("<f8", copy=False).tobytes()
        ns0 = start * self.dt_ns
        self.writer.add_message(self.block_channel, log_time=ns0, data=payload,
                                publish_time=ns0, sequence=self._blocks)
        self._blocks += 1
        self._display(arrays, start, stop)
        self._view(arrays, start, stop)
        self.writer.flush()

    def _rows(self, start: int, stop: int, stride: int) -> np.ndarray:
        return np.arange(-(-start // stride) * stride, stop, stride)

    def _display(self, arrays: dict, start: int, stop: int) -> None:
        rows = self._rows(start, stop, self.display_stride)
        n = self.n
        ch = self.ch
        keys = ("q", "dq", "theta", "dtheta")
        for k in rows.tolist():
            ns = k * self.dt_ns
            x = arrays["x"][k].reshape(4, n).tolist()
            y = arrays["y"][k].reshape(4, n).tolist()
            ref = arrays["ref"][k].tolist()
            u = arrays["u"][k].tolist()
            self._add(ch["/state"], ns, pb.State(
                timestamp=_stamp(ns), **dict(zip(keys, x, strict=True)),
                measured=pb.JointVectors(**dict(zip(keys, y, strict=True)))))
            self._add(ch["/reference"], ns, pb.Reference(
                timestamp=_stamp(ns), x_d=ref[0], dx_d=ref[1], ddx_d=ref[2], d3x_d=ref[3],
                d4x_d=ref[4]))
            self._add(ch["/control"], ns, pb.Control(timestamp=_stamp(ns), u=u))
            d_hat = arrays["diag/d_hat"][k].tolist() if "diag/d_hat" in arrays else []
            self._add(ch["/disturbance"], ns, pb.Disturbance(
                timestamp=_stamp(ns), d=arrays["d"][k].tolist(), d_hat=d_hat,
                f_tip=arrays["f_tip"][k].reshape(-1).tolist()))
            value = [arrays["x"][k, :n] - arrays["ref"][k, 0], arrays["x"][k, n:2 * n],
                     arrays["x"][k, 2 * n:3 * n], arrays["x"][k, 3 * n:]]
            self._add(ch["/constraints"], ns, pb.Constraints(timestamp=_stamp(ns), **{
                name: pb.Bound(value=value[j].tolist(), min=(-arrays["lower"][k, j]).tolist(),
                               max=arrays["upper"][k, j].tolist(),
                               margin=arrays["margin"][k, j].tolist())
                for j, name in enumerate(("z1", "x2", "x3", "x4"))}))
            # Accelerations: backward differences of the velocities over one control period.
            xk = arrays["x"][k]
            acc = (xk - arrays["x"][k - 1]) / self.dt if k > 0 else None
            spring = self.params.stiffness * (xk[2 * n:3 * n] - xk[:n])
            message = pb.JointStates(timestamp=_stamp(ns))
            joints = [(f"link_joint_{i}", x[0][i], x[1][i], n + i, float(spring[i]))
                      for i in range(n)]
            joints += [(f"rotor_joint_{i}", x[2][i], x[3][i], 3 * n + i, u[i])
                       for i in range(n)]
            for name, pos, vel, a, effort in joints:
                joint = message.joints.add(name=name, position=pos, velocity=vel, effort=effort)
                if acc is not None:
                    joint.acceleration = float(acc[a])
            self._add(ch["/joint_states"], ns, message)

    def _view(self, arrays: dict, start: int, stop: int) -> None:
        rows = self._rows(start, stop, self.view_stride)
        n = self.n
        links, rotors = foxglove.frame_names(n)
        parents = ["world", *links[:-1]]
        for k in rows.tolist():
            ns = k * self.dt_ns
            xv = arrays["x"][k]
            q_rot = foxglove.y_rotation(np.nan_to_num(xv[:n])).tolist()
            t_rot = foxglove.y_rotation(np.nan_to_num(xv[2 * n:3 * n])).tolist()
            message = pb.FrameTransforms()
            for i in range(n):
                trans = pb.Vector3(**dict(zip("xyz", self.offsets[i], strict=True)))
                for child, quat in ((links[i], q_rot[i]), (rotors[i], t_rot[i])):
                    message.transforms.add(
                        timestamp=_stamp(ns), parent_frame_id=parents[i], child_frame_id=child,
                        translation=trans,
                        rotation=pb.Quaternion(**dict(zip("xyzw", quat, strict=True))))
            self._add(self.ch["/tf"], ns, message)

    def close(self, result_metadata: dict[str, str]) -> Path:
        """Write the run's outcome and finish the indexed file."""
        self.writer.add_metadata("fjmj.result", result_metadata)
        self.writer.finish()
        self._file.close()
        return self.path
