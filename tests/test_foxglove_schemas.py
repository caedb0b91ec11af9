"""Foxglove's official messages (issue 11): every message on every ``foxglove.*`` topic of a
recording is checked against the definitions shipped in ``foxglove-schemas-protobuf`` (not a
copy in this repository): the schema record is the package's FileDescriptorSet, each message
parses with the package's class with no unknown field and is canonical (re-serializes to the
same bytes), and no number a run could not compute is written as anything but a real NaN.
fjmj's own topics decode with the schemas their file carries. Runs: completed, stopped by a
violated constraint at t = 0, and diverged (the law's barrier terms overflow at t = 0)."""

import importlib
import math
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import unknown_fields
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from fjmj import cli
from fjmj.recording import load
from fjmj.recording.mcap import messages as pb
from fjmj.recording.mcap.recorder import PROTO_CHANNELS

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
X0 = {"completed": "[0.1, -0.2, 0, 0, 0.1, -0.2, 0, 0]",
      "constraint_violated": "[10, 0, 0, 0, 0, 0, 0, 0]",
      "diverged": "[4.99, 0, 0, 0, 0, 0, 0, 0]"}


def official(schema_name: str) -> type:
    """The class of a ``foxglove.X`` message from the package (foxglove_schemas_protobuf.X_pb2)."""
    name = schema_name.removeprefix("foxglove.")
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


@pytest.fixture(scope="module", params=list(X0))
def recording(request, tmp_path_factory):
    status = request.param
    out = tmp_path_factory.mktemp(status)
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet",
                     "--set", "run.duration=0.3", "--set", f"run.x0={X0[status]}",
                     "--set", 'record.outputs=["mcap"]']) == 0
    return status, out / "run.mcap"


def _messages(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        yield from reader.iter_decoded_messages(topics=list(PROTO_CHANNELS))


def test_every_foxglove_message_is_the_official_schema(recording):
    status, path = recording
    seen: dict[str, int] = {}
    for schema, channel, message, decoded in _messages(path):
        if not schema.name.startswith("foxglove."):
            continue
        cls = official(schema.name)
        assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
        assert schema.data == build_file_descriptor_set(cls).SerializeToString()
        parsed = cls.FromString(message.data)
        assert len(unknown_fields.UnknownFieldSet(parsed)) == 0
        assert parsed.SerializeToString() == message.data  # canonical: nothing left out
        assert decoded.SerializeToString() == message.data  # the file's own schema agrees
        seen[channel.topic] = seen.get(channel.topic, 0) + 1
    steps = 300 if status == "completed" else 1
    assert seen == {"/scene": 1, "/joint_states": (steps - 1) // 10 + 1,
                    "/tf": (steps - 1) // 20 + 1}


def test_joint_states_fill_every_official_field(recording):
    """position, velocity and effort are set in every JointState, acceleration in every one
    but the first (no earlier velocity); the values are the recorded ones, as doubles."""
    status, path = recording
    rec = load(path)
    x, u = rec.result["x"], rec.result["u"]
    n = 2
    stiffness = np.asarray(rec.scenario().params.stiffness)
    count = 0
    for _, channel, message, _ in _messages(path):
        if channel.topic != "/joint_states":
            continue
        k = round(message.log_time / 1e6)
        joints = pb.JointStates.FromString(message.data).joints
        assert [j.name for j in joints] == [f"link_joint_{i}" for i in range(n)] + [
            f"rotor_joint_{i}" for i in range(n)]
        for j in joints:
            assert all(j.HasField(f) for f in ("position", "velocity", "effort"))
            assert j.HasField("acceleration") == (k > 0)
        expect = np.concatenate([x[k, :n], x[k, 2 * n:3 * n]])
        assert [j.position for j in joints] == expect.tolist()
        spring = stiffness * (x[k, 2 * n:3 * n] - x[k, :n])
        effort = np.concatenate([spring, u[k]])
        got = np.array([j.effort for j in joints])
        assert np.array_equal(got, effort, equal_nan=True)
        if k > 0:
            dt = rec.scenario().run.control_period
            v = np.concatenate([x[:, n:2 * n], x[:, 3 * n:]], axis=1)
            assert np.array_equal([j.acceleration for j in joints], (v[k] - v[k - 1]) / dt,
                                  equal_nan=True)
        count += 1
    assert count >= 1
    if status != "completed":  # stopped at step 0: u was never computed there
        assert all(math.isnan(j.effort) for j in joints[n:])


def test_fjmj_topics_decode_with_the_schemas_in_the_file(recording):
    _, path = recording
    topics = set()
    for schema, channel, message, decoded in _messages(path):
        if schema.name.startswith("fjmj.") and channel.message_encoding == "protobuf":
            cls = getattr(pb, schema.name.removeprefix("fjmj."))
            assert schema.data == pb.schema_data(cls)
            assert decoded.SerializeToString() == message.data
            assert len(unknown_fields.UnknownFieldSet(cls.FromString(message.data))) == 0
            topics.add(channel.topic)
    assert topics == {"/state", "/reference", "/control", "/disturbance", "/constraints"}
