"""Rerun recording: the .rrd read back with Rerun's own reader equals the MCAP; the headless
viewer shows the default blueprint with no visualizer error and a non-blank screenshot."""

import glob
import io
import os
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from fjmj import cli
from fjmj import kinematics as kin
from fjmj.recording import load
from fjmj.recording.rerun.viewer import rerun_executable

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
FLOAT32_EPS = float(np.finfo(np.float32).eps)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """`fjmj run` on a 2 s paper scenario: the four outputs."""
    out = tmp_path_factory.mktemp("run")
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet",
                     "--set", "run.duration=2.0"]) == 0
    return out


def _columns(path: Path) -> dict[str, dict]:
    """entity path -> {index and component columns} of every temporal chunk, concatenated."""
    out: dict[str, dict] = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch().to_pydict()
        entry = out.setdefault(str(chunk.entity_path), {})
        for key, values in batch.items():
            entry.setdefault(key, []).extend(values)
    return out


def _content(path: Path) -> dict:
    """(entity, static) -> every component column of the .rrd's chunks, in chunk order (row ids
    and the recording's start time, which differ between any two writes, left out)."""
    out: dict = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        entry = out.setdefault((str(chunk.entity_path), chunk.is_static), {})
        for key, values in chunk.to_record_batch().to_pydict().items():
            if key not in ("rerun.controls.RowId", "RecordingInfo:start_time"):
                entry.setdefault(key, []).extend(values)
    return out


def test_streamed_blocks_give_the_same_recording(run_dir, tmp_path):
    """RrdWriter fed in uneven blocks (sent at once or gathered) writes the same data as the
    whole run at once."""
    from fjmj.params import paper_2link
    from fjmj.recording.rerun.writer import RrdWriter, write_rrd

    rec = load(run_dir / "run.mcap")
    result = rec.result
    kw = dict(name=rec.name, scenario_text=rec.scenario_text, view_rate=50.0)
    whole = write_rrd(result, paper_2link(), tmp_path / "whole.rrd", **kw)
    shapes = {k: v.shape[1:] for k, v in result.arrays.items()}
    for batch in (0, 700):
        writer = RrdWriter(tmp_path / f"blocks{batch}.rrd", paper_2link(), shapes=shapes,
                           dt=result.dt, batch_steps=batch, **kw)
        for start, stop in ((0, 333), (333, 1000), (1000, 1013), (1013, result.n_samples)):
            writer.write_rows({k: v[start:stop] for k, v in result.arrays.items()}, start)
        path = writer.close({}, result.status, result.message)
        assert _content(path) == _content(whole), batch


def _same_column(ours, theirs) -> None:
    assert str(ours.component_descriptor()) == str(theirs.component_descriptor())
    a, b = ours.as_arrow_array(), theirs.as_arrow_array()
    assert a.type == b.type and len(a) == len(b)
    assert np.array_equal(a.offsets.to_numpy(), b.offsets.to_numpy())
    va, vb = a.values, b.values
    if hasattr(va, "flatten"):  # fixed-size vectors: compare their floats
        va, vb = va.flatten(), vb.flatten()
    va, vb = va.to_numpy(), vb.to_numpy()
    assert va.dtype == vb.dtype and (va.view(f"u{va.itemsize}") == vb.view(f"u{vb.itemsize}")).all()


def _odd_values(rng, shape) -> np.ndarray:
    values = rng.standard_normal(shape) * 10.0 ** rng.integers(-40, 40, shape)
    if values.size:
        flat = values.reshape(-1)
        flat[0], flat[-1], flat[flat.size // 2] = np.nan, -0.0, -np.inf
    return values


@pytest.mark.parametrize("per_row", [1, 2, 4])
@pytest.mark.parametrize("rows", [0, 1, 257])
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_arrow_columns_equal_rerun_builders(per_row, rows):
    """The columns built straight in Arrow (time series, transforms, arrows) have the
    descriptors, types, offsets and value bits of Rerun's own ``.columns(...).partition(...)``
    (NaN, ±inf, -0.0 and float32 rounding of huge and tiny values included)."""
    from fjmj.recording.rerun.writer import arrow_columns, scalar_rows

    rng = np.random.default_rng(rows * 10 + per_row)
    series = [_odd_values(rng, rows) for _ in range(per_row)]
    stacked = np.stack(series, axis=1) if rows else np.zeros((0, per_row))
    _same_column(scalar_rows(series), next(iter(rr.Scalars.columns(
        scalars=stacked.reshape(-1)).partition(np.full(rows, per_row, np.int32)))))
    count = rows * per_row
    vec3, quat = _odd_values(rng, (count, 3)), _odd_values(rng, (count, 4))
    if per_row == 1:
        theirs = rr.Transform3D.columns(translation=vec3, quaternion=quat)
        ours = arrow_columns("transform", 1, translation=vec3, quaternion=quat)
        assert len(ours) == len(list(theirs))
        for a, b in zip(ours, theirs, strict=True):
            _same_column(a, b)
    origins = _odd_values(rng, (count, 3))
    theirs = rr.Arrows3D.columns(origins=origins, vectors=vec3).partition([per_row] * rows)
    ours = arrow_columns("arrows", per_row, origins=origins, vectors=vec3)
    assert len(ours) == len(list(theirs))
    for a, b in zip(ours, theirs, strict=True):
        _same_column(a, b)


def test_run_writes_the_four_outputs(run_dir):
    for name in ("run.mcap", "run.rrd", "summary.json"):
        assert (run_dir / name).stat().st_size > 1000, name
    assert len(list((run_dir / "figures").glob("fig*.png"))) == 6
    assert not list(run_dir.glob("*.partial"))


def test_rrd_holds_the_same_values_as_the_mcap(run_dir):
    rec = load(run_dir / "run.mcap").result
    cols = _columns(run_dir / "run.rrd")
    x1 = cols["/plots/fig2_link_states/x1_1"]
    assert x1["step"] == list(range(rec.n_samples))
    ns = np.array([t.total_seconds() for t in x1["sim_time"]])
    np.testing.assert_array_equal(ns, rec["t"].round(9))
    values = np.array(x1["Scalars:scalars"])  # (T, 4): x, x_d, lower bound, upper bound
    np.testing.assert_array_equal(values[:, 0], rec["x"][:, 0])
    np.testing.assert_array_equal(values[:, 1], rec["ref"][:, 0, 0])
    np.testing.assert_array_equal(values[:, 2], rec["ref"][:, 0, 0] - rec["lower"][:, 0, 0])
    np.testing.assert_array_equal(values[:, 3], rec["ref"][:, 0, 0] + rec["upper"][:, 0, 0])
    u = np.array(cols["/plots/fig7_input/u"]["Scalars:scalars"])
    np.testing.assert_array_equal(u, rec["u"])
    d = np.array(cols["/plots/fig6_disturbance/joint_2"]["Scalars:scalars"])
    np.testing.assert_array_equal(d, np.stack([rec["d"][:, 1], rec["diag/d_hat"][:, 1]], 1))
    gamma = np.array(cols["/plots/fig5_filters/gamma_3"]["Scalars:scalars"])
    np.testing.assert_array_equal(gamma, rec["diag/gamma"][:, 1, :])
    # 3D: link_1's frame sits at joint 2 (50 Hz); Rerun stores translations as float32.
    link = cols["/world/link_1"]
    steps = np.array(link["step"])
    assert steps.tolist() == list(range(0, rec.n_samples, 20))
    from fjmj.params import paper_2link

    expected = kin.joint_positions(paper_2link(), rec["x"][steps, :2])[:, 1]
    got = np.array(link["Transform3D:translation"])[:, 0]
    np.testing.assert_allclose(got, expected, rtol=0, atol=4 * FLOAT32_EPS)


def test_view_builds_the_rrd_from_the_mcap(run_dir, tmp_path, capsys):
    only_mcap = tmp_path / "only_mcap"
    only_mcap.mkdir()
    (only_mcap / "run.mcap").write_bytes((run_dir / "run.mcap").read_bytes())
    saved = tmp_path / "saved.rrd"
    assert cli.main(["view", str(only_mcap), "--save", str(saved)]) == 0
    assert (only_mcap / "run.rrd").exists() and saved.exists()
    built, direct = _columns(saved), _columns(run_dir / "run.rrd")
    assert set(built) == set(direct)
    for entity in ("/plots/fig2_link_states/x2_2", "/world/rotor_1"):
        for key, values in direct[entity].items():
            if key != "rerun.controls.RowId":
                assert built[entity][key] == values, (entity, key)
    assert cli.main(["view", str(tmp_path / "nothing_here")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_plot_writes_the_figure_set(run_dir, tmp_path):
    assert cli.main(["plot", str(run_dir / "run.mcap"), "--out", str(tmp_path / "figs")]) == 0
    names = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert names == sorted(p.name for p in (run_dir / "figures").glob("*.png"))


def _vulkan_available() -> bool:
    return bool(glob.glob("/usr/share/vulkan/icd.d/*.json") or
                glob.glob("/etc/vulkan/icd.d/*.json"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _view_errors(state) -> list[str]:
    return [f"{v.name}: {r.summary}" for v in state.views for r in v.reports
            if r.severity == "error"]


def _open_headless(paths: list[tuple[Path, float | None]]):
    """Spawn a headless viewer, open each path (at sim_time s if given); yield (state, png)."""
    viewer = rr.Viewer.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                executable_path=rerun_executable())
    try:
        for path, time_s in paths:
            viewer.open(str(path))
            deadline = time.monotonic() + 30
            while viewer.get_state().loading and time.monotonic() < deadline:
                time.sleep(0.2)
            if time_s is not None:
                viewer.set_time("sim_time", duration=time_s, play_state="paused")
            time.sleep(3.0)  # let the time series and the 3D view finish their first paint
            png = viewer.take_screenshot()
            yield viewer.get_state(), png
    finally:
        viewer.quit()


needs_viewer = pytest.mark.skipif(
    not _vulkan_available() and not os.environ.get("FJMJ_REQUIRE_VIEWER"),
    reason="no Vulkan driver (CI installs mesa-vulkan-drivers and sets FJMJ_REQUIRE_VIEWER)")


@needs_viewer
def test_headless_viewer_screenshot(run_dir, tmp_path):
    import matplotlib.image as mpimg

    broken = tmp_path / "broken.rrd"  # a 2D image in a 3D view: a known visualizer error
    rec = rr.RecordingStream("fjmj-test", recording_id="broken")
    rec.log("/world/img", rr.Image(np.zeros((8, 8, 3), dtype=np.uint8)), static=True)
    import rerun.blueprint as rrb

    rec.save(broken, default_blueprint=rrb.Blueprint(rrb.Spatial3DView(origin="/world")))
    rec.flush()
    rec.disconnect()
    (state, png), (bad_state, _) = list(_open_headless([(run_dir / "run.rrd", 1.5),
                                                        (broken, None)]))
    assert _view_errors(bad_state), "the check must see a known visualizer error"
    names = {v.name for v in state.views}
    assert {"arm", "scenario", "x1_1", "x4_2", "u", "gamma_2", "alpha_3", "joint_1"} <= names
    assert _view_errors(state) == []
    image = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    (tmp_path / "shot.png").write_bytes(png)
    assert image.shape[0] >= 600 and image.shape[1] >= 800
    # Not blank: many distinct colours and real contrast (a blank or single-colour frame
    # has one colour and zero spread).
    colours = np.unique((image.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert len(colours) > 200 and image.std() > 0.05


@needs_viewer
def test_the_viewer_opens_paused_at_the_start(run_dir):
    """`fjmj view` pauses the viewer at t = 0 through the viewer API (rerun-sdk 0.45 took the
    play state out of blueprints): left alone, the cursor moves; paused, it stays at 0."""
    from fjmj.recording.rerun import viewer as fv

    port = _free_port()
    cmd = fv.viewer_command(run_dir / "run.rrd", grpc_port=port, headless=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "RERUN_ANALYTICS": "false"},
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while not fv.port_in_use(port):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        client = rr.Viewer(f"rerun+http://127.0.0.1:{port}/proxy")

        def cursor() -> int | None:
            recordings = client.get_state().recordings
            return recordings[0].current_time if recordings else None

        while cursor() is None:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        start = cursor()
        time.sleep(1.0)
        assert cursor() != start  # a loaded recording plays by itself
        assert fv.pause_at_start(port) == ""
        time.sleep(0.3)
        paused = cursor()
        time.sleep(1.0)
        assert paused == cursor() == 0
    finally:
        fv.stop_group(proc)
    assert fv.pause_at_start(_free_port(), timeout=1.0).startswith(
        "could not pause the viewer at t = 0 (")


def test_view_web_serves_on_localhost(run_dir):
    import signal
    import subprocess
    import sys
    import urllib.request

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "fjmj.cli", "view", str(run_dir), "--web",
                             "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/?url=" in line
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as resp:
                    assert resp.status == 200 and b"<html" in resp.read(4096).lower()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None
                time.sleep(0.3)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # fjmj and the rerun viewer it started
        proc.wait()
