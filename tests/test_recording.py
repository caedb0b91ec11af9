"""MCAP recording: bit-exact round trip, u recomputed from the file alone, Foxglove topics,
flush every simulated second, and recovery of a run killed with SIGKILL."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fjmj import cli, deps
from fjmj import dynamics as dyn
from fjmj.constraints import Bounds
from fjmj.controllers.paper import LAW, PaperState
from fjmj.recording import load, recover
from fjmj.recording.mcap import messages as pb
from fjmj.recording.mcap.reader import RecordingError
from fjmj.recording.session import record_scenario
from fjmj.recording.writer import Target
from fjmj.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
#: 2.5 s: two full one-second blocks and a half block; noise, quantisation and a tip force make
#: every recorded column non-trivial.
RICH = ["run.duration=2.5", "sensors.q_noise=1e-4", "sensors.dtheta_resolution=1e-3",
        "record.outputs=['mcap']"]
TIP = """
[[disturbance]]
kind = "tip_force"
link = 2
force = [0.5, 0.0, -0.8]
start = 0.7
"""


@pytest.fixture(scope="module")
def rich(tmp_path_factory):
    """A recorded MuJoCo run with sensors and a tip force, and its in-memory result."""
    out = tmp_path_factory.mktemp("rich")
    path = out / "rich.toml"
    path.write_text(SCEN.read_text() + TIP)
    scen = load_scenario(path, overrides=RICH)
    snapshots = []

    def spy(arrays, start, stop):
        recorder.write_block(arrays, start, stop)
        # What is on disk right after each block: a copy must already load up to `stop`.
        copy = out / f"snapshot_{stop}.mcap"
        shutil.copyfile(recorder.partial, copy)
        snapshots.append((stop, copy))

    from fjmj import runner
    from fjmj.recording import columns
    from fjmj.recording.mcap.recorder import McapRecorder
    from fjmj.recording.session import metadata, result_metadata

    ctrl = scen.build_controller()
    layout = columns.specs(runner.allocate(0, 2, ctrl.diagnostic_shapes()), 2,
                           ctrl.diagnostic_units())
    recorder = McapRecorder(out / "run.mcap", params=scen.params, layout=layout,
                            control_period=scen.run.control_period,
                            display_rate=scen.record.display_rate,
                            view_rate=scen.record.view_rate,
                            metadata=metadata(scen, plant="mujoco"))
    result = scen.simulate(on_block=spy)
    recorder.close(result_metadata(result))
    return scen, result, out / "run.mcap", snapshots


def test_round_trip_is_bit_exact(rich):
    _scen, result, path, _ = rich
    rec = load(path)
    assert rec.complete and rec.result.status == result.status == "completed"
    assert rec.result.n_samples == result.n_samples == 2500
    assert rec.result.dt == result.dt and rec.result.message == result.message
    assert set(rec.result.arrays) == set(result.arrays)
    for key, arr in result.arrays.items():
        got = rec.result.arrays[key]
        assert got.shape == arr.shape and got.dtype == np.float64, key
        assert np.array_equal(got.view(np.uint64), arr.view(np.uint64)), key
    # The columns are not trivially zero: noise, quantisation and the push are in there.
    assert np.any(result["y"] != result["x"]) and np.any(result["f_tip"] != 0)


def _recomputed_u(rec, scen, k: int) -> np.ndarray:
    """The paper law's u at step k of a recording, from the scenario `scen` and the recorded
    y, reference, bounds and law state alone."""
    a = rec.result.arrays
    bounds = Bounds(a["lower"][k], a["upper"][k], a["d_lower"][k], a["d_upper"][k],
                    a["dd_lower"][k], a["dd_upper"][k])
    state = PaperState(gamma=a["diag/gamma"][k].copy(), z=a["diag/z_obs"][k].copy())
    u, _, _ = LAW.evaluate(a["t"][k], a["y"][k], a["ref"][k], bounds, state, scen.gains,
                           dyn.ChainModel.from_params(scen.controller_params()), rec.result.dt)
    return u


def test_every_step_u_is_recomputed_from_the_file_alone(rich):
    _, _result, path, _ = rich
    rec = load(path)
    scen = parse_scenario(__import__("tomllib").loads(rec.scenario_text), file="from-file")
    for k in range(0, rec.result.n_samples, 97):
        assert np.array_equal(_recomputed_u(rec, scen, k), rec.result["u"][k]), k


def test_u_is_recomputed_from_a_recording_made_with_overrides(tmp_path):
    """--set changes the law and the reference: the recording keeps the overrides (and
    summary.json lists them), and the scenario rebuilt from the file recomputes every sampled
    u bit for bit, while the recorded text without them does not."""
    sets = ["controller.H=3.5", "reference.amplitude=0.2", "run.duration=1.5",
            "record.outputs=['mcap']"]
    out = tmp_path / "o"
    args = ["run", str(SCEN), "--out", str(out), "--quiet"]
    for assignment in sets:
        args += ["--set", assignment]
    assert cli.main(args) == 0
    rec = load(out / "run.mcap")
    assert rec.overrides == sets
    assert json.loads((out / "summary.json").read_text())["overrides"] == sets
    scen = rec.scenario()
    assert scen.gains.H == 3.5 and scen.run.duration == 1.5
    assert np.max(np.abs(rec.result["ref"][:, 0])) <= 0.2
    for k in range(0, rec.result.n_samples, 97):
        assert np.array_equal(_recomputed_u(rec, scen, k), rec.result["u"][k]), k
    plain = parse_scenario(__import__("tomllib").loads(rec.scenario_text), file="text only")
    assert plain.gains.H == 2.0
    assert any(not np.array_equal(_recomputed_u(rec, plain, k), rec.result["u"][k])
               for k in range(1, rec.result.n_samples, 97))


def test_foxglove_topics_schemas_and_metadata(rich):
    scen, result, path, _ = rich
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics["/joint_states"] == "foxglove.JointStates"
        assert topics["/tf"] == "foxglove.FrameTransforms"
        assert topics["/scene"] == "foxglove.SceneUpdate"
        assert topics["/full_rate"] == "fjmj.ColumnBlock"
        counts = {summary.channels[c].topic: n
                  for c, n in summary.statistics.channel_message_counts.items()}
        # 2.5 s at 100 Hz display, 50 Hz view, one block per simulated second (+ the half).
        assert counts["/state"] == counts["/joint_states"] == 250
        assert counts["/tf"] == 125 and counts["/scene"] == 1 and counts["/full_rate"] == 3
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["fjmj.scenario"]["text"] == scen.text
        assert meta["fjmj.model"]["mjcf"] == scen.mjcf_xml()
        assert meta["fjmj.run"]["seed"] == "0"
        assert meta["fjmj.versions"] == deps.versions()  # fjmj, mujoco, numpy, numba, rerun-sdk…
        n = 2
        for _schema, channel, message in reader.iter_messages(topics=["/state", "/tf"]):
            ns = message.log_time
            k = round(ns / 1e6)
            if channel.topic == "/state":
                data = pb.State.FromString(message.data)
                assert (data.timestamp.seconds, data.timestamp.nanos) == divmod(ns, 10**9)
                assert list(data.q) == result["x"][k, :n].tolist()
                assert list(data.measured.q) == result["y"][k, :n].tolist()
            else:
                tf = pb.FrameTransforms.FromString(message.data).transforms[2]
                # link_1 in link_0's frame, turned by q_2
                assert tf.child_frame_id == "link_1" and tf.parent_frame_id == "link_0"
                half = 0.5 * result["x"][k, 1]
                assert tf.rotation.y == -np.sin(half)
                assert tf.rotation.w == np.cos(half)


def test_scene_frames_are_the_tf_frames(rich):
    """The scene's entities are frame-locked to exactly the /tf children, which chain to
    world; every link and rotor has its primitives."""
    _, _, path, _ = rich
    with open(path, "rb") as f:
        reader = make_reader(f)
        (tf_data,) = [m.data for _, _, m in reader.iter_messages(topics=["/tf"])][:1]
        (scene_data,) = [m.data for _, _, m in reader.iter_messages(topics=["/scene"])]
    parents = {t.child_frame_id: t.parent_frame_id
               for t in pb.FrameTransforms.FromString(tf_data).transforms}
    for frame in parents:
        seen = frame
        while seen != "world":
            seen = parents[seen]
    entities = pb.SceneUpdate.FromString(scene_data).entities
    assert {e.frame_id for e in entities} == set(parents) == {
        "link_0", "link_1", "rotor_0", "rotor_1"}
    assert all(e.frame_locked and len(e.cylinders) == 1 for e in entities)
    assert [len(e.spheres) + len(e.cubes) for e in entities] == [1, 1, 1, 1]


def test_each_block_is_on_disk_when_its_callback_returns(rich):
    _, result, _, snapshots = rich
    assert [s for s, _ in snapshots] == [1000, 2000, 2500]
    for stop, copy in snapshots:
        rec = load(copy)
        assert not rec.complete and rec.result.n_samples == stop
        assert rec.result.status == "interrupted"
        assert np.array_equal(rec.result["x"], result["x"][:stop])


def test_recover_a_finished_file_keeps_everything(rich, tmp_path):
    _, result, path, _ = rich
    report = recover(path, tmp_path / "copy.mcap")
    assert report.complete and report.steps == 2500 and report.blocks == 3
    again = load(tmp_path / "copy.mcap")
    assert again.complete and again.result.status == "completed"
    assert np.array_equal(again.result["u"], result["u"], equal_nan=True)


def test_not_a_recording_is_a_one_line_user_error(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable MCAP"):
        load(junk)
    assert cli.main(["recover", str(junk), "-o", str(tmp_path / "out.mcap")]) == 2
    assert cli.main(["plot", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("fjmj ") for line in err)


def test_sigkill_during_a_run_is_recovered_up_to_the_last_flush(tmp_path):
    """Kill a real `fjmj run` with SIGKILL after its first flushes; recover the partial file;
    its blocks equal the same run in this process bit for bit."""
    out = tmp_path / "killed"
    overrides = ["run.duration=60", "record.outputs=['mcap']"]
    # The numpy path (about 20 s for the 60 s) leaves time to see two blocks; the compiled
    # one can finish in about a second, between two looks.
    cmd = [sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out", str(out), "--quiet",
           "--engine", "numpy"]
    for o in overrides:
        cmd += ["--set", o]
    env = {**os.environ, "MUJOCO_GL": "disable"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    partial = out / "run.mcap.partial"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            time.sleep(0.2)
            assert proc.poll() is None, proc.stderr.read().decode()
            if partial.exists():
                snap = tmp_path / "probe.mcap"
                shutil.copyfile(partial, snap)
                try:
                    if load(snap).result.n_samples >= 2000:
                        break
                except RecordingError:
                    pass
        else:
            pytest.fail("the run wrote no two blocks in 120 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert partial.exists() and not (out / "run.mcap").exists()
    fixed = tmp_path / "recovered.mcap"
    assert cli.main(["recover", str(partial), "-o", str(fixed)]) == 0
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    rec = load(fixed)
    steps = rec.result.n_samples
    assert rec.complete and rec.result.status == "interrupted"
    assert steps >= 2000 and steps % 1000 == 0 and steps < 60000
    scen = load_scenario(SCEN, overrides=[f"run.duration={steps / 1000}"])
    reference = scen.simulate(engine="numpy")
    for key, arr in reference.arrays.items():
        assert np.array_equal(rec.result.arrays[key], arr, equal_nan=True), key
    assert "fjmj.recovered" in rec.metadata


def test_a_rerun_into_the_same_folder_leaves_no_stale_recording(tmp_path):
    scen = load_scenario(SCEN, overrides=["run.duration=0.2"])
    first = record_scenario(scen, tmp_path, outputs=("mcap", "rrd"))
    assert first.mcap.exists() and first.rrd.exists()
    second = record_scenario(scen, tmp_path, outputs=("mcap",))
    assert second.rrd is None and not (tmp_path / "run.rrd").exists()
    assert load(second.mcap).result.n_samples == 200


def _rotate(q: dict, v: np.ndarray) -> np.ndarray:
    """Rotate v by the unit quaternion q = {x, y, z, w}."""
    u, w = np.array([q["x"], q["y"], q["z"]]), q["w"]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_foxglove_frames_compose_to_the_arm_kinematics(rich):
    """Chaining /tf from world reproduces kinematics.joint_positions (and the scene's link
    cylinders end at the next joint), so Foxglove's 3D panel draws the arm where it is."""
    from fjmj import kinematics as kin
    from fjmj import mjcf

    scen, result, path, _ = rich
    u = mjcf.link_direction(scen.params)
    with open(path, "rb") as f:
        messages = [(m.log_time, pb.FrameTransforms.FromString(m.data)) for _, _, m in
                    make_reader(f).iter_messages(topics=["/tf"])]
    for ns, msg in messages[::25]:
        k = round(ns / 1e6)
        frames = {"world": (np.zeros(3), {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})}
        for tf in msg.transforms:  # parents come before children
            p_pos, p_rot = frames[tf.parent_frame_id]
            t = np.array([getattr(tf.translation, a) for a in "xyz"])
            pos = p_pos + _rotate(p_rot, t)
            # compose rotations: world_R_child = world_R_parent * parent_R_child
            a = p_rot
            b = {c: getattr(tf.rotation, c) for c in "xyzw"}
            rot = {"w": a["w"] * b["w"] - a["x"] * b["x"] - a["y"] * b["y"] - a["z"] * b["z"],
                   "x": a["w"] * b["x"] + a["x"] * b["w"] + a["y"] * b["z"] - a["z"] * b["y"],
                   "y": a["w"] * b["y"] - a["x"] * b["z"] + a["y"] * b["w"] + a["z"] * b["x"],
                   "z": a["w"] * b["z"] + a["x"] * b["y"] - a["y"] * b["x"] + a["z"] * b["w"]}
            frames[tf.child_frame_id] = (pos, rot)
        joints = kin.joint_positions(scen.params, result["x"][k, :2])
        for i in range(2):
            pos, rot = frames[f"link_{i}"]
            tip = pos + _rotate(rot, scen.params.length[i] * u)
            # A few roundings of unit-size quantities per chained frame.
            np.testing.assert_allclose(pos, joints[i], rtol=0, atol=1e-14)
            np.testing.assert_allclose(tip, joints[i + 1], rtol=0, atol=1e-14)


# --- the bulk recorder against the per-message reference, and the writer process -----------


def _layout(scen):
    from fjmj import runner
    from fjmj.recording import columns

    ctrl = scen.build_controller()
    n = scen.params.n
    return columns.specs(runner.allocate(0, n, ctrl.diagnostic_shapes()), n,
                         ctrl.diagnostic_units())


def _both(scen, tmp_path, monkeypatch, arrays, blocks, *, display_rate=100.0, view_rate=50.0):
    """The same blocks through McapRecorder and the reference recorder: both files' bytes
    (McapRecorder compressing at mcap.Writer's zstd level)."""
    from fjmj.recording.mcap import recorder
    from fjmj.recording.mcap.recorder import McapRecorder
    from fjmj.recording.session import metadata

    from .recording_reference import ReferenceRecorder

    monkeypatch.setattr(recorder, "ZSTD_LEVEL", 3)

    kw = dict(params=scen.params, layout=_layout(scen), control_period=scen.run.control_period,
              display_rate=display_rate, view_rate=view_rate,
              metadata=metadata(scen, plant="mujoco"))
    fast = McapRecorder(tmp_path / "fast.mcap", **kw)
    slow = ReferenceRecorder(tmp_path / "slow.mcap", **kw)
    for start, stop in blocks:
        fast.write_block(arrays, start, stop)
        slow.write_block(arrays, start, stop)
    outcome = {"status": "completed", "message": "m", "violation": "null", "wall_time": "1.0",
               "n_samples": str(blocks[-1][1])}
    return fast.close(outcome).read_bytes(), slow.close(outcome).read_bytes()


def test_bulk_recorder_writes_the_reference_bytes(rich, tmp_path, monkeypatch):
    """Every byte of the file (protobuf messages, records, chunks, indexes, summary) equals the
    per-message recorder's, with non-finite values, -0.0 and uneven blocks."""
    scen, result, _, _ = rich
    arrays = {k: v.copy() for k, v in result.arrays.items()}
    arrays["u"][-1] = np.nan  # as at a step where a run stopped
    arrays["x"][1203, 1] = np.inf
    arrays["x"][1210, 2] = np.nan  # a non-finite angle: /tf writes its nan_to_num
    arrays["d"][40] = -0.0
    arrays["margin"][50, 2, 1] = -np.inf
    blocks = [(0, 1000), (1000, 1003), (1003, 1999), (1999, 2000), (2000, 2500)]
    fast, slow = _both(scen, tmp_path, monkeypatch, arrays, blocks)
    assert fast == slow


def test_bulk_messages_equal_the_protobuf_classes_for_any_float(tmp_path, monkeypatch):
    """A 3-link arm without an observer, random floats of every magnitude and kind (NaN,
    ±inf, ±0.0, subnormals), other display and view rates: the same bytes as
    SerializeToString of the messages built with the classes."""
    from fjmj import runner

    scen = load_scenario(ROOT / "scenarios" / "suite" / "arm3.toml",
                         overrides=['controller.kind="pd_gravity"', "run.duration=0.4"])
    ctrl = scen.build_controller()
    steps = 400
    arrays = runner.allocate(steps, 3, ctrl.diagnostic_shapes())
    assert "diag/d_hat" not in arrays
    rng = np.random.default_rng(7)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, -1e300, 5e-324, 1e16,
                        123456789.0, 0.1, 1 / 3, 2.0**53, -1.5e-7])
    for key, arr in arrays.items():
        if key == "t":
            arr[:] = np.arange(steps) * scen.run.control_period
            continue
        values = rng.standard_normal(arr.shape) * 10.0 ** rng.integers(-20, 20, arr.shape)
        pick = rng.random(arr.shape) < 0.1
        values[pick] = rng.choice(special, size=int(pick.sum()))
        arr[...] = values
    fast, slow = _both(scen, tmp_path, monkeypatch, arrays, [(0, 137), (137, 400)],
                       display_rate=250.0, view_rate=125.0)
    assert fast == slow


def test_chunked_writer_equals_mcap_writer_call_for_call(tmp_path):
    """The same calls to ChunkedWriter and mcap.Writer give the same bytes, also when chunks
    close by size in the middle of a bulk add."""
    from mcap.writer import CompressionType, Writer

    from fjmj.recording.mcap.chunks import ChunkedWriter

    rng = np.random.default_rng(3)
    datas = [rng.bytes(int(rng.integers(0, 300))) for _ in range(200)]
    channels = rng.integers(1, 4, size=200)
    times = np.sort(rng.integers(0, 10**9, size=200))
    with open(tmp_path / "a.mcap", "wb") as fa, open(tmp_path / "b.mcap", "wb") as fb:
        ours = ChunkedWriter(fa, chunk_size=2000)
        theirs = Writer(fb, chunk_size=2000, compression=CompressionType.ZSTD,
                        enable_data_crcs=True)
        ours.start(profile="p", library="fjmj")
        theirs.start(profile="p", library="fjmj")
        for w in (ours, theirs):
            w.add_metadata("first", {"a": "1", "é": "ü"})
            for c in range(3):
                sid = w.register_schema(f"s{c}", "jsonschema", b"{}")
                w.register_channel(f"/t{c}", "json", sid)
        ours.add_message(2, log_time=5, data=b"x", publish_time=7, sequence=3)
        theirs.add_message(2, log_time=5, data=b"x", publish_time=7, sequence=3)
        for lo, hi in ((0, 10), (10, 150), (150, 200)):
            ours.add_messages(channels[lo:hi], times[lo:hi], datas[lo:hi],
                              np.arange(lo, hi))
            for k in range(lo, hi):
                theirs.add_message(int(channels[k]), log_time=int(times[k]), data=datas[k],
                                   publish_time=int(times[k]), sequence=k)
            ours.flush()
            theirs.flush()
        ours.add_metadata("last", {"b": "2"})
        theirs.add_metadata("last", {"b": "2"})
        ours.finish()
        theirs.finish()
    a, b = (tmp_path / "a.mcap").read_bytes(), (tmp_path / "b.mcap").read_bytes()
    assert a == b
    with open(tmp_path / "a.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.chunk_count > 6


def _records(path: Path) -> list:
    """Every record of an MCAP with its fields, less the run's wall time (and the lengths and
    offsets after it, which its number of digits moves, and the data CRC, which covers it)."""
    from mcap.records import DataEnd, Footer, Metadata, MetadataIndex, SummaryOffset
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Metadata) and record.name == "fjmj.result":
                record = {k: v for k, v in record.metadata.items() if k != "wall_time"}
            elif isinstance(record, MetadataIndex) and record.name == "fjmj.result":
                record = (record.name, record.offset)
            elif isinstance(record, SummaryOffset):
                record = (record.group_opcode, record.group_length)
            elif isinstance(record, Footer):
                continue
            elif isinstance(record, DataEnd):
                record = "data end"
            out.append(record)
    return out


def test_writer_process_and_inline_write_the_same_files(tmp_path):
    """record_scenario with the forked writer and in process: the MCAPs hold the same records
    (only the run's wall time differs), the .rrd files the same data; the writer is reused."""
    from fjmj.recording import background

    from .test_rerun import _content

    if not background.available():
        pytest.skip("no fork here")
    path = tmp_path / "s.toml"
    path.write_text(SCEN.read_text() + TIP)
    scen = load_scenario(path, overrides=["run.duration=2.5", "sensors.q_noise=1e-4"])
    runs = {w: record_scenario(scen, tmp_path / w, outputs=("mcap", "rrd"), writer=w)
            for w in ("process", "inline")}
    pids = []
    for _ in range(2):
        again = record_scenario(scen, tmp_path / "again", outputs=("mcap",), writer="process")
        assert again.mcap.exists()
        pids.append([w.process.pid for w in background._IDLE])
    assert pids[0] == pids[1] and len(pids[0]) == 1
    proc, inline = runs["process"], runs["inline"]
    assert _records(proc.mcap) == _records(inline.mcap)
    assert _content(proc.rrd) == _content(inline.rrd)
    assert not list(tmp_path.glob("*/*.partial"))


def test_writer_process_has_each_block_on_disk_after_sync(tmp_path):
    """With the writer process, a block handed over is on disk once the writer has caught up
    (`sync`): the file then loads up to that block."""
    from fjmj.recording import background
    from fjmj.recording.session import metadata, result_metadata

    if not background.available():
        pytest.skip("no fork here")
    scen = load_scenario(SCEN, overrides=["run.duration=2.5"])
    layout = _layout(scen)
    target = Target(folder=tmp_path, params=scen.params, layout=layout, control_period=1e-3,
                    display_rate=100.0, view_rate=50.0, metadata=metadata(scen, plant="mujoco"),
                    name=scen.name, scenario_text=scen.text)
    recorder = background.BackgroundRecorder(layout, block_rows=1000, total_steps=2500,
                                             target=target, names=("mcap",))
    seen = []

    def spy(arrays, start, stop):
        recorder.write_block(arrays, start, stop)
        recorder.sync()
        copy = tmp_path / f"snapshot_{stop}.mcap"
        shutil.copyfile(tmp_path / "run.mcap.partial", copy)
        seen.append(load(copy).result.n_samples)

    result = scen.simulate(on_block=spy)
    recorder.close(result_metadata(result), result.status, result.message)
    assert seen == [1000, 2000, 2500]
    assert load(tmp_path / "run.mcap").result.n_samples == 2500
    # Blocks larger than a slot go through the pipe instead, one message each.
    other = tmp_path / "big"
    other.mkdir()
    big = dataclasses.replace(target, folder=other)
    recorder = background.BackgroundRecorder(layout, block_rows=300, total_steps=2500,
                                             target=big, names=("mcap",))
    for start, stop in ((0, 1000), (1000, 1200), (1200, 2500)):
        recorder.write_block(result.arrays, start, stop)
    recorder.close(result_metadata(result), result.status, result.message)
    again = load(other / "run.mcap").result
    assert np.array_equal(again["x"], result["x"]) and np.array_equal(again["u"], result["u"])
    with open(other / "run.mcap", "rb") as f:
        counts = make_reader(f).get_summary().statistics.channel_message_counts
    assert counts[1] == 3  # /full_rate: one message per block


def test_slots_copy_the_diagnostics_table_in_one_piece_or_each_on_its_own():
    """A block handed to the writer's slots holds the same rows whether the diagnostics come
    as views of the runner's one table (copied in one piece) or as separate arrays."""
    import mmap
    import os

    from fjmj import runner
    from fjmj.recording import background

    scen = load_scenario(SCEN)
    layout = _layout(scen)
    shapes = scen.build_controller().diagnostic_shapes()
    arrays = runner.allocate(2500, scen.params.n, shapes)
    rng = np.random.default_rng(3)
    for arr in arrays.values():
        arr[...] = rng.standard_normal(arr.shape)
    separate = {key: np.array(arr) for key, arr in arrays.items()}
    size = background._Slots.nbytes(layout, 1000)
    fd = os.memfd_create("test-slots")
    os.ftruncate(fd, size)
    slots = background._Slots(layout, 1000, mmap.mmap(fd, size))
    os.close(fd)
    assert slots.diag_table(arrays) is not None and slots.diag_table(separate) is None
    for source in (arrays, separate):
        recorder = object.__new__(background.BackgroundRecorder)
        recorder.slots, recorder._free, recorder._sent, recorder.block_time = slots, [1], 0, 0.0
        recorder._conn = type("Pipe", (), {"poll": lambda self: False,
                                           "send": lambda self, message: None})()
        for view in slots.views[1].values():
            view[...] = np.nan
        recorder.write_block(source, 1200, 2100)
        block = slots.block(1, 900)
        for key, arr in arrays.items():
            assert np.array_equal(block[key], arr[1200:2100]), key


def test_writer_keeps_to_one_core_during_a_run_on_two(tmp_path):
    """On two cores, every thread of the writer (Rerun's included) keeps to the second while
    the run goes on and may use both once its last block is in; a stale recording in the
    folder is gone once the writer has the first block."""
    import os

    from fjmj.recording import background
    from fjmj.recording.session import metadata, result_metadata

    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if not background.available() or len(cpus) != 2:
        pytest.skip("needs fork and exactly two cores")
    scen = load_scenario(SCEN, overrides=["run.duration=2.5"])
    layout = _layout(scen)
    stale = tmp_path / "run.mcap"
    stale.write_bytes(b"an earlier run")
    target = Target(folder=tmp_path, params=scen.params, layout=layout, control_period=1e-3,
                    display_rate=100.0, view_rate=50.0, metadata=metadata(scen, plant="mujoco"),
                    name=scen.name, scenario_text=scen.text)
    recorder = background.BackgroundRecorder(layout, block_rows=1000, total_steps=2500,
                                             target=target, names=("mcap", "rrd"),
                                             stale=(stale,))
    pid = recorder._writer.process.pid

    def masks() -> list[set[int]]:
        return [os.sched_getaffinity(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")]

    during = []

    def spy(arrays, start, stop):
        recorder.write_block(arrays, start, stop)
        recorder.sync()
        assert not stale.exists()
        if stop < 2500:
            during.append(masks())

    result = scen.simulate(on_block=spy)
    recorder.close(result_metadata(result), result.status, result.message)
    assert during and all(mask == {max(cpus)} for seen in during for mask in seen)
    assert len(during[-1]) > 1  # the writer's threads: its own and Rerun's
    assert all(mask == cpus for mask in masks())
    assert load(stale).result.n_samples == 2500


def test_a_failing_run_leaves_a_recoverable_mcap_and_no_rrd(tmp_path, monkeypatch):
    """A run that raises: the writer leaves run.mcap.partial (loadable up to the last block)
    and no .rrd, and serves the next run."""
    from fjmj.recording import background
    from fjmj.scenario import Scenario

    scen = load_scenario(SCEN, overrides=["run.duration=3"])
    real = Scenario.simulate

    def failing(self, **kw):
        block = kw["on_block"]

        def on_block(arrays, start, stop):
            block(arrays, start, stop)
            if stop >= 2000:
                raise RuntimeError("boom")

        return real(self, **{**kw, "on_block": on_block})

    writers = ["process"] if background.available() else []
    with monkeypatch.context() as patch:
        patch.setattr(Scenario, "simulate", failing)
        for writer in [*writers, "inline"]:
            out = tmp_path / writer
            with pytest.raises(RuntimeError, match="boom"):
                record_scenario(scen, out, outputs=("mcap", "rrd"), writer=writer)
            assert sorted(p.name for p in out.iterdir()) == ["run.mcap.partial"], writer
            assert load(out / "run.mcap.partial").result.n_samples == 2000
    ok = record_scenario(scen, tmp_path / "after", outputs=("mcap", "rrd"))
    assert ok.mcap.exists() and ok.rrd.exists()


def test_writer_process_grows_its_memory_for_a_wider_layout(tmp_path):
    """One writer records a 2-link run, then a 3-link one (more columns than its shared
    memory held): both load back bit for bit."""
    from fjmj.recording import background

    if not background.available():
        pytest.skip("no fork here")
    small = load_scenario(SCEN, overrides=["run.duration=1.5"])
    wide = load_scenario(ROOT / "scenarios" / "suite" / "arm3.toml",
                         overrides=["run.duration=1.5"])
    for name, scen in (("small", small), ("wide", wide), ("small_again", small)):
        run = record_scenario(scen, tmp_path / name, outputs=("mcap",), writer="process")
        got = load(run.mcap).result
        assert got.n_samples == run.result.n_samples > 0
        for key, arr in run.result.arrays.items():
            assert np.array_equal(got.arrays[key].view(np.uint64), arr.view(np.uint64)), key
    assert len(background._IDLE) == 1
