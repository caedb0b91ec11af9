"""The recorder as it was first written, kept as the slow reference for the bulk one.

One dict per message, ``json.dumps`` and ``mcap.Writer.add_message`` per message: the plain
reading of docs/recording.md. `tests/test_recording.py` checks that `McapRecorder` writes the
same bytes (rollout_test's ``py_rollout`` pattern).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from fjmj.params import RobotParams
from fjmj.recording import columns, foxglove
from fjmj.recording.mcap_writer import (
    BLOCK_ENCODING,
    BLOCK_HEADER,
    BLOCK_TOPIC,
    CHUNK_SIZE,
    JSON_CHANNELS,
    block_schema,
)


def _lists(a: np.ndarray) -> list:
    """a.tolist() with non-finite values as null (JSON has no NaN)."""
    if np.all(np.isfinite(a)):
        return a.tolist()
    obj = a.astype(object)
    obj[~np.isfinite(a)] = None
    return obj.tolist()


class ReferenceRecorder:
    """The first McapRecorder: writes `path` directly (no .partial, no timing)."""

    def __init__(self, path: str | Path, *, params: RobotParams, layout: list[columns.ArraySpec],
                 control_period: float, display_rate: float, view_rate: float,
                 metadata: dict[str, dict[str, str]]) -> None:
        self.path = Path(path)
        self.params, self.layout, self.n = params, layout, params.n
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
        self.block_channel = self._channel(BLOCK_TOPIC, block_schema(layout), BLOCK_ENCODING)
        self.json_channels = {topic: self._channel(topic, schema, "json")
                              for topic, schema in JSON_CHANNELS.items()}
        self.joint_channel = self._channel("/joint_states", foxglove.JOINT_STATES, "json")
        self.tf_channel = self._channel("/tf", foxglove.FRAME_TRANSFORMS, "json")
        scene = self._channel("/scene", foxglove.SCENE_UPDATE, "json")
        self._add(scene, 0, foxglove.arm_scene(params))
        self.writer.flush()

    def _channel(self, topic: str, schema: dict, encoding: str) -> int:
        sid = self.writer.register_schema(schema["title"], "jsonschema",
                                          foxglove.schema_bytes(schema))
        return self.writer.register_channel(topic, encoding, sid)

    def _add(self, channel: int, ns: int, message: dict) -> None:
        data = json.dumps(message, separators=(",", ":")).encode()
        self.writer.add_message(channel, log_time=ns, data=data, publish_time=ns)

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
        if rows.size == 0:
            return
        n = self.n
        x = _lists(arrays["x"][rows].reshape(-1, 4, n))
        y = _lists(arrays["y"][rows].reshape(-1, 4, n))
        ref = _lists(arrays["ref"][rows])
        u = _lists(arrays["u"][rows])
        d = _lists(arrays["d"][rows])
        has_hat = "diag/d_hat" in arrays
        d_hat = _lists(arrays["diag/d_hat"][rows]) if has_hat else None
        f_tip = _lists(arrays["f_tip"][rows])
        xv = arrays["x"][rows]
        values = np.stack([xv[:, :n] - arrays["ref"][rows, 0], xv[:, n:2 * n],
                           xv[:, 2 * n:3 * n], xv[:, 3 * n:]], axis=1)
        lo = _lists(-arrays["lower"][rows])
        hi = _lists(arrays["upper"][rows])
        margin = _lists(arrays["margin"][rows])
        values = _lists(values)
        spring = _lists(self.params.stiffness * (xv[:, 2 * n:3 * n] - xv[:, :n]))
        names = ("q", "dq", "theta", "dtheta")
        ch = self.json_channels
        for r, k in enumerate(rows.tolist()):
            ns = k * self.dt_ns
            ts = foxglove.stamp(ns)
            state = dict(zip(names, x[r], strict=True))
            state["measured"] = dict(zip(names, y[r], strict=True))
            state["timestamp"] = ts
            self._add(ch["/state"], ns, state)
            self._add(ch["/reference"], ns, {
                "timestamp": ts, "x_d": ref[r][0], "dx_d": ref[r][1], "ddx_d": ref[r][2],
                "d3x_d": ref[r][3], "d4x_d": ref[r][4]})
            self._add(ch["/control"], ns, {"timestamp": ts, "u": u[r]})
            self._add(ch["/disturbance"], ns, {"timestamp": ts, "d": d[r],
                                                "d_hat": d_hat[r] if has_hat else None,
                                                "f_tip": f_tip[r]})
            self._add(ch["/constraints"], ns, {"timestamp": ts, **{
                name: {"value": values[r][j], "min": lo[r][j], "max": hi[r][j],
                       "margin": margin[r][j]}
                for j, name in enumerate(("z1", "x2", "x3", "x4"))}})
            joints = [{"name": f"link_joint_{i}", "position": x[r][0][i],
                       "velocity": x[r][1][i], "effort": spring[r][i]} for i in range(n)]
            joints += [{"name": f"rotor_joint_{i}", "position": x[r][2][i],
                        "velocity": x[r][3][i], "effort": u[r][i]} for i in range(n)]
            self._add(self.joint_channel, ns, {"timestamp": ts, "joints": joints})

    def _view(self, arrays: dict, start: int, stop: int) -> None:
        rows = self._rows(start, stop, self.view_stride)
        if rows.size == 0:
            return
        n = self.n
        xv = arrays["x"][rows]
        q_rot = foxglove.y_rotation(np.nan_to_num(xv[:, :n])).tolist()
        t_rot = foxglove.y_rotation(np.nan_to_num(xv[:, 2 * n:3 * n])).tolist()
        links, rotors = foxglove.frame_names(n)
        parents = ["world", *links[:-1]]
        for r, k in enumerate(rows.tolist()):
            ns = k * self.dt_ns
            ts = foxglove.stamp(ns)
            tfs = []
            for i in range(n):
                trans = dict(zip("xyz", self.offsets[i], strict=True))
                for child, quat in ((links[i], q_rot[r][i]), (rotors[i], t_rot[r][i])):
                    tfs.append({"timestamp": ts, "parent_frame_id": parents[i],
                                "child_frame_id": child, "translation": trans,
                                "rotation": dict(zip("xyzw", quat, strict=True))})
            self._add(self.tf_channel, ns, {"transforms": tfs})

    def close(self, result_metadata: dict[str, str]) -> Path:
        """Write the run's outcome and finish the indexed file."""
        self.writer.add_metadata("fjmj.result", result_metadata)
        self.writer.finish()
        self._file.close()
        return self.path
