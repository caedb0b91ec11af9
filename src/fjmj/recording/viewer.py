"""Open recorded runs: resolve a path to its files, build a missing .rrd, start Rerun's viewer."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from fjmj.params import RobotParams
from fjmj.recording import rerun_writer
from fjmj.recording.mcap_reader import Recording, RecordingError, load
from fjmj.recording.mcap_writer import PARTIAL_SUFFIX


def find_mcap(path: str | Path) -> Path:
    """The MCAP of a run folder (run.mcap, else run.mcap.partial) or the file itself."""
    path = Path(path)
    if path.is_dir():
        for name in ("run.mcap", "run.mcap" + PARTIAL_SUFFIX):
            if (path / name).exists():
                return path / name
        raise RecordingError(f"{path}: no run.mcap in this folder")
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if path.suffix == ".rrd":
        raise RecordingError(f"{path}: an .rrd; give the run folder or its run.mcap")
    return path


def rrd_from_recording(rec: Recording, out: str | Path) -> Path:
    """Write the Rerun recording of an MCAP recording (the same as `fjmj run` writes)."""
    run = rec.metadata.get("fjmj.run", {})
    if "params" not in run:
        raise RecordingError(f"{rec.path}: no robot parameters in the fjmj.run metadata")
    params = RobotParams.from_dict(json.loads(run["params"]))
    return rerun_writer.write_rrd(rec.result, params, out, name=rec.name,
                                  scenario_text=rec.scenario_text,
                                  view_rate=float(run.get("view_rate", "50")))


def ensure_rrd(path: str | Path) -> Path:
    """The .rrd for PATH (run folder, .mcap or .rrd), built next to the MCAP if missing."""
    path = Path(path)
    if path.suffix == ".rrd":
        if not path.exists():
            raise RecordingError(f"{path}: no such file")
        return path
    if path.is_dir() and (path / "run.rrd").exists():
        return path / "run.rrd"
    mcap = find_mcap(path)
    rrd = mcap.with_name(mcap.name.removesuffix(PARTIAL_SUFFIX)).with_suffix(".rrd")
    if rrd.exists():
        return rrd
    return rrd_from_recording(load(mcap), rrd)


def rerun_executable() -> str:
    """The ``rerun`` viewer installed with rerun-sdk (next to this Python), or on PATH."""
    local = Path(sys.executable).with_name("rerun")
    if local.exists():
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise RecordingError("the Rerun viewer ('rerun') is not installed; pip install rerun-sdk")
    return found


GRPC_PORT = 9876  # Rerun's default; the web viewer connects to it


def web_url(port: int) -> str:
    """The web viewer's address, with the local gRPC proxy it reads the recording from."""
    return (f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{GRPC_PORT}"
            "%2Fproxy")


def viewer_command(rrd: Path, *, web: bool = False, port: int = 9090) -> list[str]:
    """The command line that shows `rrd` natively or (web) on Rerun's web viewer on 127.0.0.1."""
    cmd = [rerun_executable()]
    if web:
        cmd += ["--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(port),
                "--port", str(GRPC_PORT)]
    return [*cmd, str(rrd)]


def spawn_viewer(rrd: Path, *, web: bool = False, port: int = 9090) -> int:
    """Run the viewer until it is closed; its exit code."""
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "false")
    return subprocess.call(viewer_command(rrd, web=web, port=port), env=env)
