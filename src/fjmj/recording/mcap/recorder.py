"""Crash-safe MCAP recorder: Foxglove's protobuf messages, fjmj's display messages, a lossless
full-rate block log.

The recorder is the runner's ``on_block`` callback: once per block of control steps (one
simulated second by default) it writes that block and flushes a finished zstd chunk to the
file, so a killed run loses at most the block in progress. The file is written as
``run.mcap.partial`` and renamed to ``run.mcap`` by `McapRecorder.close`.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import time
from pathlib import Path

import numpy as np

from fjmj.params import RobotParams
from fjmj.recording import columns
from fjmj.recording.mcap import blocks, foxglove
from fjmj.recording.mcap import messages as pb
from fjmj.recording.mcap.chunks import ChunkedWriter
from fjmj.recording.writer import PARTIAL_SUFFIX

BLOCK_TOPIC = "/full_rate"
BLOCK_SCHEMA = "fjmj.ColumnBlock"
BLOCK_ENCODING = "fjmj.f64le-columns"  # custom: header + column-major float64 (see schema)
BLOCK_HEADER = struct.Struct("<QII")  # first step index, rows, columns
CHUNK_SIZE = 64 * 1024 * 1024  # bytes; large, so chunks end only where the recorder flushes
ZSTD_LEVEL = -1  # zstd fast level: float64 columns compress 2.0x (level 3: 2.15x), 1/4 of the CPU


def block_schema(layout: list[columns.ArraySpec]) -> dict:
    """The JSON schema of the block channel, naming every column, its unit and its array."""
    return {
        "title": BLOCK_SCHEMA,
        "description": (
            "Every recorded column of consecutive control steps. Payload: a little-endian "
            "header (uint64 first step index, uint32 rows, uint32 columns) followed by "
            "rows*columns float64 values, column-major: column c holds rows values."),
        "type": "object",
        "fjmj:encoding": BLOCK_ENCODING,
        "fjmj:arrays": [{"key": s.key, "shape": list(s.shape),
                         "description": columns.DESCRIPTIONS.get(s.key, "controller internal"),
                         "units": list(s.units)} for s in layout],
        "fjmj:columns": [{"name": name, "unit": unit} for s in layout
                         for name, unit in zip(s.column_names(), s.units, strict=True)],
    }


#: The message class of every topic but the block channel (all protobuf).
PROTO_CHANNELS = {"/state": pb.State, "/reference": pb.Reference, "/control": pb.Control,
                  "/disturbance": pb.Disturbance, "/constraints": pb.Constraints,
                  "/joint_states": pb.JointStates, "/tf": pb.FrameTransforms,
                  "/scene": pb.SceneUpdate}


class _Syncer:
    """Data of a file synced to the disk on a thread after each block (`request`), so each
    block is on the disk soon after it is written, and the fsync that finishes the file waits
    only for the last block and the summary, not for the whole run."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._wanted = threading.Event()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="fjmj-mcap-sync", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sync = getattr(os, "fdatasync", os.fsync)
        while True:
            self._wanted.wait()
            self._wanted.clear()
            if self._stopping:
                return
            try:
                sync(self.fd)
            except OSError:  # the file's own fsync at close reports a real failure
                return

    def request(self) -> None:
        self._wanted.set()

    def stop(self) -> None:
        """Wait for a sync in progress; no more after it."""
        self._stopping = True
        self._wanted.set()
        self._thread.join()


class McapRecorder:
    """Writes one run into ``path``.partial; `close` finishes the file and renames it.

    `write_block` is the runner's block callback; it returns once the block is on disk
    (`fjmj.recording.background` runs one of these in a writer process instead).
    """

    def __init__(self, path: str | Path, *, params: RobotParams, layout: list[columns.ArraySpec],
                 control_period: float, display_rate: float, view_rate: float,
                 metadata: dict[str, dict[str, str]]) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.params, self.layout, self.n = params, layout, params.n
        self.width = sum(s.size for s in layout)  # columns of the block channel
        self.dt_ns = round(control_period * 1e9)
        self.display_stride = max(1, round(1.0 / (display_rate * control_period)))
        self.view_stride = max(1, round(1.0 / (view_rate * control_period)))
        self.encoder = blocks.BlockEncoder(
            params, has_d_hat=any(s.key == "diag/d_hat" for s in layout),
            control_period=control_period)
        self._blocks = 0  # block messages written
        self.block_time = 0.0  # s, wall time spent in write_block
        self._file = open(self.partial, "wb")
        self.writer = ChunkedWriter(self._file, chunk_size=CHUNK_SIZE, zstd_level=ZSTD_LEVEL)
        self.writer.start(profile="", library="fjmj")
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)
        sid = self.writer.register_schema(BLOCK_SCHEMA, "jsonschema", json.dumps(
            block_schema(layout), separators=(",", ":")).encode())
        self.block_channel = self.writer.register_channel(BLOCK_TOPIC, BLOCK_ENCODING, sid)
        topics = {topic: self._channel(topic, cls) for topic, cls in PROTO_CHANNELS.items()}
        self.display_channels = np.array([topics[t] for t in blocks.DISPLAY_TOPICS])
        self.tf_channel = topics["/tf"]
        self.writer.add_message(topics["/scene"], log_time=0, publish_time=0,
                                data=foxglove.arm_scene(params).SerializeToString())
        self.writer.flush()
        self._syncer = _Syncer(self._file.fileno())

    def _channel(self, topic: str, cls: type) -> int:
        """A protobuf channel, its schema the FileDescriptorSet of `cls`."""
        sid = self.writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                          pb.schema_data(cls))
        return self.writer.register_channel(topic, "protobuf", sid)

    def write_block(self, arrays: dict[str, np.ndarray], start: int, stop: int) -> None:
        """Write rows start..stop-1 (full rate, display rate, view rate) and flush them."""
        self.write_rows({key: arr[start:stop] for key, arr in arrays.items()}, start)

    def write_rows(self, block: dict[str, np.ndarray], start: int) -> None:
        """Write a block whose arrays hold rows start, start + 1, … (as `write_block`)."""
        began = time.perf_counter()
        rows = len(block["t"])
        payload = bytearray(BLOCK_HEADER.size + 8 * self.width * rows)
        BLOCK_HEADER.pack_into(payload, 0, start, rows, self.width)
        columns.flatten(block, self.layout, 0, rows, out=np.frombuffer(
            payload, dtype="<f8", offset=BLOCK_HEADER.size).reshape(self.width, rows))
        display = self._rows(start, start + rows, self.display_stride)
        view = self._rows(start, start + rows, self.view_stride)
        display_ns, view_ns = display * self.dt_ns, view * self.dt_ns
        messages = [payload, *self.encoder.display(block, start, display, display_ns),
                    *self.encoder.view(block, start, view, view_ns)]
        per_row = len(self.display_channels)
        channels = np.concatenate([[self.block_channel], np.tile(self.display_channels,
                                                                 display.size),
                                   np.full(view.size, self.tf_channel)])
        times = np.concatenate([[start * self.dt_ns], np.repeat(display_ns, per_row), view_ns])
        sequences = np.zeros(len(messages), dtype=np.uint32)
        sequences[0] = self._blocks
        self.writer.add_messages(channels, times, messages, sequences)
        self._blocks += 1
        self.writer.flush()
        self._syncer.request()
        self.block_time += time.perf_counter() - began

    @staticmethod
    def _rows(start: int, stop: int, stride: int) -> np.ndarray:
        """The steps in start..stop-1 that are multiples of `stride` (int64)."""
        return np.arange(-(-start // stride) * stride, stop, stride, dtype=np.int64)

    def close(self, meta: dict[str, str], status: str = "", message: str = "") -> Path:
        """Write the run's outcome (the ``fjmj.result`` record `meta`, which holds the status
        and message), finish the indexed file and rename it to `path`."""
        self.writer.add_metadata("fjmj.result", meta)
        self.writer.finish()
        self._file.flush()
        self._syncer.stop()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.partial, self.path)
        return self.path

    def abort(self) -> None:
        """Close the file without finishing it (it stays ``.partial``, recoverable)."""
        self.writer.flush()
        self._syncer.stop()
        self._file.close()
