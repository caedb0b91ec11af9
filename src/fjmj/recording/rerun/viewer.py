"""Open recorded runs: resolve a path to its files, build a missing .rrd, start Rerun's viewer.

The viewer runs in its own process group on ports chosen here (Rerun's defaults, or free ones
when those are taken); when `fjmj view` ends, by the viewer closing, Ctrl-C, SIGTERM or SIGHUP,
the whole group is ended, so no Rerun server is left holding a port. On Linux the server also
gets SIGTERM when fjmj dies by SIGKILL, which fjmj itself cannot handle.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from fjmj import interrupts
from fjmj.errors import UserError, check_output_path, one_line
from fjmj.params import RobotParams
from fjmj.recording.mcap.reader import Recording, RecordingError, load, metadata_number
from fjmj.recording.writer import PARTIAL_SUFFIX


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
    """Write the Rerun recording of an MCAP recording (the same as `fjmj run` writes).

    Raises:
        RecordingError: the fjmj.run metadata lacks readable robot parameters or view rate.
    """
    run = rec.metadata.get("fjmj.run", {})
    if "params" not in run:
        raise RecordingError(f"{rec.path}: no robot parameters in the fjmj.run metadata")
    view_rate = metadata_number(rec.path, run, "view_rate", "50")
    try:
        params = RobotParams.from_dict(json.loads(run["params"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{rec.path}: unreadable robot parameters or view rate in the "
                             f"fjmj.run metadata ({type(exc).__name__})") from None
    if params.n != rec.result["u"].shape[1]:
        raise RecordingError(f"{rec.path}: the fjmj.run metadata describes {params.n} links, "
                             f"the recorded arrays {rec.result['u'].shape[1]}")
    from fjmj.recording.rerun.writer import write_rrd  # rerun-sdk takes a second to import

    return write_rrd(rec.result, params, out, name=rec.name, scenario_text=rec.scenario_text,
                     view_rate=view_rate)


def ensure_rrd(path: str | Path, *, allow_damaged: bool = False) -> tuple[Path, str]:
    """The .rrd for PATH (run folder, .mcap or .rrd), built next to the MCAP if missing, and
    a note on damage skipped while building it ("" if none).

    An .rrd built from a damaged MCAP (with `allow_damaged`) is named ``run.damaged.rrd``, so
    it never passes for the run's own ``run.rrd``.

    Raises:
        RecordingError: no such file, not a recording, or damaged (unless `allow_damaged`).
    """
    path = Path(path)
    if path.suffix == ".rrd":
        if not path.exists():
            raise RecordingError(f"{path}: no such file")
        return _checked_rrd(path), ""
    if path.is_dir() and (path / "run.rrd").exists():
        return _checked_rrd(path / "run.rrd"), ""
    mcap = find_mcap(path)
    rrd = mcap.with_name(mcap.name.removesuffix(PARTIAL_SUFFIX)).with_suffix(".rrd")
    if rrd.exists():
        return rrd, ""
    rec = load(mcap, allow_damaged=allow_damaged)
    if rec.damaged:
        rrd = rrd.with_suffix(".damaged.rrd")
    return rrd_from_recording(rec, rrd), rec.damage_note


#: The first bytes of a Rerun recording (its file header: "RRF" and a format digit).
RRD_MAGIC = b"RRF"


def _checked_rrd(path: Path) -> Path:
    """`path`, if it starts as a Rerun recording does.

    Raises:
        RecordingError: it cannot be read, or does not start with RRD_MAGIC.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None
    if head[:3] != RRD_MAGIC or not head[3:4].isdigit():
        raise RecordingError(f"{path}: not a Rerun recording (no RRF magic bytes at its start)")
    return path


def save_rrd(rrd: Path, target: str | Path) -> Path:
    """Copy `rrd` to the file `target` (its folder made if missing) under a temporary name,
    then rename it into place.

    Raises:
        UserError: `target` is a folder, lies under a file, or cannot be written.
    """
    target = check_output_path(target, "--save", example=rrd.name, make_parents=True)
    if target.exists() and target.resolve() == rrd.resolve():
        return target
    from fjmj.summary import atomic

    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic(target) as tmp:
            shutil.copyfile(rrd, tmp)
    except OSError as exc:
        raise UserError(f"{target}: cannot write: {exc.strerror}") from None
    return target


def rerun_executable() -> str:
    """The ``rerun`` viewer installed with rerun-sdk: its binary (in the rerun_cli package,
    so that no Python wrapper stands between fjmj and the server), else the ``rerun`` next to
    this Python or on PATH."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    local = Path(sys.executable).with_name("rerun")
    if local.exists():
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise RecordingError("the Rerun viewer ('rerun') is not installed; pip install rerun-sdk")
    return found


WEB_PORT = 9090  # Rerun's default web viewer (HTTP) port
GRPC_PORT = 9876  # Rerun's default gRPC port; the web viewer reads the recording from it


def port_in_use(port: int) -> bool:
    """Whether something listens on 127.0.0.1:`port` (a bind there fails)."""
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def choose_port(requested: int | None, default: int, *, flag: str,
                taken: tuple[int, ...] = ()) -> tuple[int, str]:
    """The port to serve on and a note ("" if none): `requested` if given (it must be free),
    else `default`, else (taken) a free one that the system picks.

    Raises:
        UserError: `requested` is out of range, in use, or one of `taken`.
    """
    if requested is not None:
        if not 1 <= requested <= 65535:
            raise UserError(f"{flag}: expected a port in 1..65535, got {requested}")
        if requested in taken:
            raise UserError(f"{flag} {requested}: already the web viewer's port; give another")
        if port_in_use(requested):
            raise UserError(f"{flag} {requested}: 127.0.0.1:{requested} is in use; give a free "
                            f"port or leave {flag} out to pick one")
        return requested, ""
    if default not in taken and not port_in_use(default):
        return default, ""
    while True:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        if port not in taken:
            return port, f"port {default} is in use; serving on {port} ({flag} sets it)"


def web_url(port: int, grpc_port: int) -> str:
    """The web viewer's address, with the local gRPC proxy it reads the recording from."""
    return (f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}"
            "%2Fproxy")


def viewer_command(rrd: Path, *, web: bool = False, port: int = WEB_PORT,
                   grpc_port: int = GRPC_PORT, headless: bool = False) -> list[str]:
    """The command line that shows `rrd` natively (or `headless`, with no window) or (web) on
    Rerun's web viewer on 127.0.0.1, with its web viewer on `port` and its gRPC server, which
    the viewer API reaches, on `grpc_port`."""
    cmd = [rerun_executable()]
    if web:
        cmd += ["--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
    elif headless:
        cmd += ["--headless"]
    return [*cmd, "--port", str(grpc_port), str(rrd)]


def pause_at_start(grpc_port: int, *, timeout: float = 10.0) -> str:
    """Pause the viewer serving on 127.0.0.1:`grpc_port` at sim_time 0, once its recording has
    loaded (a blueprint no longer carries a play state since rerun-sdk 0.45, so it is set
    through the viewer API); a note on what failed ("" if it worked).

    A viewer left playing is still a working viewer, so a failure is a note, not an error.
    """
    import rerun as rr

    try:
        viewer = rr.Viewer(f"rerun+http://127.0.0.1:{grpc_port}/proxy")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = viewer.get_state()
            if state.recordings and not state.loading:
                break
            time.sleep(0.1)
        viewer.set_time("sim_time", duration=0.0, play_state="paused")
    except Exception as exc:  # the viewer API's errors are not one type; the viewer runs on
        return (f"could not pause the viewer at t = 0 ({type(exc).__name__}: "
                f"{one_line(str(exc), 120)})")
    return ""


class ViewerStopped(Exception):
    """fjmj was told to stop (SIGTERM, SIGHUP) while the viewer ran; the viewer is closed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # SIGINT stays KeyboardInterrupt


def _raise_stopped(signum, frame) -> None:
    raise ViewerStopped(signum)


def _group_alive(pgid: int) -> bool:
    """Whether a process of group `pgid` still runs (zombies, which hold no port, do not)."""
    proc = Path("/proc")
    if not proc.is_dir():
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True
    for stat in proc.glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            return True
    return False


def _group_ends(proc: subprocess.Popen, timeout: float) -> bool:
    """Wait up to `timeout` s for `proc` and the rest of its process group to end."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None or _group_alive(proc.pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def stop_group(proc: subprocess.Popen, *, grace: float = 3.0) -> None:
    """End every process of `proc`'s process group (`proc` must lead its own): SIGTERM,
    then SIGKILL to whatever is left after `grace` s; `proc` is reaped."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:  # the whole group is gone
            break
        if _group_ends(proc, grace):
            break
    proc.wait()


def _die_with_fjmj():
    """A preexec function (Linux): the child gets SIGTERM when fjmj dies, even by SIGKILL."""
    parent = os.getpid()
    return functools.partial(interrupts.die_with_parent, parent)


def _listening(port: int) -> bool:
    with socket.socket() as sock:
        sock.settimeout(0.5)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def spawn_viewer(cmd: list[str], *, ready_ports: tuple[int, ...] = (),
                 on_ready=None, ready_timeout: float = 60.0) -> int:
    """Run the viewer command `cmd` in its own process group until it exits; its exit code.

    With `ready_ports`, `on_ready()` is called once something listens on each of them. When
    this returns or raises (Ctrl-C, or `ViewerStopped` on SIGTERM/SIGHUP), every process of
    the group is ended, so no Rerun server is left holding a port.

    Raises:
        ViewerStopped: SIGTERM or SIGHUP arrived (handled so only in the main thread).
        UserError: the viewer did not listen on `ready_ports` within `ready_timeout` s.
    """
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "false")
    main = threading.current_thread() is threading.main_thread()
    handlers = {sig: signal.getsignal(sig) for sig in _STOPS} if main else {}
    for sig in handlers:
        if sig != signal.SIGINT:
            signal.signal(sig, _raise_stopped)
    try:
        try:
            proc = subprocess.Popen(cmd, env=env, start_new_session=True,
                                    preexec_fn=_die_with_fjmj())
        except OSError as exc:
            raise UserError(f"cannot start the Rerun viewer ({shlex.join(cmd)}): "
                            f"{exc.strerror}") from None
        try:
            deadline = time.monotonic() + ready_timeout
            while ready_ports and not all(map(_listening, ready_ports)):
                if proc.poll() is not None:
                    return proc.returncode
                if time.monotonic() > deadline:
                    raise UserError(f"the Rerun viewer did not listen on 127.0.0.1 ports "
                                    f"{', '.join(map(str, ready_ports))} within "
                                    f"{ready_timeout:g} s ({shlex.join(cmd)})")
                time.sleep(0.1)
            if ready_ports and on_ready is not None:
                on_ready()
            return proc.wait()
        finally:
            for sig in handlers:  # a second signal must not cut the clean-up short
                signal.signal(sig, signal.SIG_IGN)
            stop_group(proc)
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
