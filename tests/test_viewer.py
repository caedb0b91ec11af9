"""`fjmj view`: ports (defaults in --help, a free port when a default is taken), the printed
URL names the ports really served, the advice after a failing viewer is right, and SIGTERM or
SIGINT to `fjmj view --web` leaves no Rerun server behind."""

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from fjmj import cli
from fjmj.errors import UserError
from fjmj.recording.rerun import viewer

SRC = Path(__file__).resolve().parent.parent / "src"


def _listener() -> tuple[socket.socket, int]:
    """A socket listening on a free 127.0.0.1 port (the port is taken while it lives)."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    return sock, sock.getsockname()[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _answers(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_help_shows_the_default_ports(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["view", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--port PORT web viewer (HTTP) port, with --web (default 9090; a free port if that " \
           "one is in use)" in text
    assert "--grpc-port GRPC_PORT port of the viewer's gRPC server (the web viewer reads the " \
           "recording from it; default 9876; a free port if that one is in use)" in text
    assert (viewer.WEB_PORT, viewer.GRPC_PORT) == (9090, 9876)  # Rerun's own defaults


def test_a_taken_default_port_is_replaced_by_a_free_one():
    sock, taken = _listener()
    with sock:
        assert viewer.port_in_use(taken)
        port, note = viewer.choose_port(None, taken, flag="--port")
        assert port != taken and not viewer.port_in_use(port)
        assert note == f"port {taken} is in use; serving on {port} (--port sets it)"
        with pytest.raises(UserError) as err:
            viewer.choose_port(taken, 9090, flag="--port")
        assert str(err.value) == (f"--port {taken}: 127.0.0.1:{taken} is in use; give a free "
                                  "port or leave --port out to pick one")
    free = _free_port()
    assert viewer.choose_port(None, free, flag="--grpc-port") == (free, "")
    assert viewer.choose_port(free, 9876, flag="--grpc-port") == (free, "")
    # The gRPC port is never the web port just chosen.
    port, note = viewer.choose_port(None, free, flag="--grpc-port", taken=(free,))
    assert port != free and note.startswith(f"port {free} is in use; serving on {port}")
    for bad in (0, 70000):
        with pytest.raises(UserError, match=rf"^--port: expected a port in 1\.\.65535, got "
                                            rf"{bad}$"):
            viewer.choose_port(bad, 9090, flag="--port")


def test_the_url_and_the_command_carry_both_ports(tmp_path):
    assert viewer.web_url(4321, 5678) == ("http://127.0.0.1:4321/?url=rerun%2Bhttp%3A%2F%2F"
                                          "127.0.0.1%3A5678%2Fproxy")
    rrd = tmp_path / "x.rrd"
    assert viewer.viewer_command(rrd, web=True, port=4321, grpc_port=5678)[1:] == [
        "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", "4321", "--port", "5678",
        str(rrd)]
    assert viewer.viewer_command(rrd, grpc_port=5678)[1:] == ["--port", "5678", str(rrd)]
    assert viewer.viewer_command(rrd, grpc_port=5678, headless=True)[1:] == [
        "--headless", "--port", "5678", str(rrd)]


@pytest.mark.parametrize("web", [True, False])
def test_a_failing_viewer_gets_the_right_advice(tmp_path, monkeypatch, capsys, web):
    """The message shows the command that really ran; "use --web" only without --web."""
    false = shutil.which("false")
    monkeypatch.setattr(viewer, "rerun_executable", lambda: false)
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"RRF2\0\0\0\0")  # an .rrd's first bytes (view checks them)
    port, grpc = _free_port(), _free_port()
    args = ["view", str(rrd), "--grpc-port", str(grpc)] + (["--web", "--port", str(port)]
                                                           if web else [])
    assert cli.main(args) == 2
    if web:
        cmd = (f"{false} --web-viewer --bind 127.0.0.1 --web-viewer-port {port} --port {grpc} "
               f"{rrd}")
        advice = "its messages are above"
    else:
        cmd = f"{false} --port {grpc} {rrd}"
        advice = "without a display, use --web or --save FILE.rrd"
    out = capsys.readouterr()
    assert out.err == f"fjmj view: error: the Rerun viewer exited with code 1 ({cmd}); {advice}\n"
    assert out.out == ("" if web else f"opening {rrd} in the Rerun viewer\n")


def test_save_onto_a_folder_or_under_a_file_is_a_one_line_error(tmp_path, capsys):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"RRF2 rrd bytes")
    assert cli.main(["view", str(rrd), "--save", str(tmp_path)]) == 2
    assert cli.main(["view", str(rrd), "--save", str(rrd / "y.rrd")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"fjmj view: error: --save {tmp_path}: is a folder; give the file to write, e.g. {rrd}",
        f"fjmj view: error: --save {rrd / 'y.rrd'}: {rrd} is a file, not a folder"]
    assert cli.main(["view", str(rrd), "--save", str(tmp_path / "new" / "y.rrd")]) == 0
    assert (tmp_path / "new" / "y.rrd").read_bytes() == b"RRF2 rrd bytes"
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["y.rrd"]


def _pids_of_group(pgid: int) -> list[int]:
    """Live (not zombie) processes of a process group, from /proc."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_stop_group_ends_grandchildren_that_ignore_sigterm():
    """A shell whose background children ignore SIGTERM: all of the group is gone after
    the grace period (SIGKILL), not only the shell."""
    proc = subprocess.Popen(["sh", "-c", "trap '' TERM; sleep 60 & sleep 60 & wait"],
                            start_new_session=True)
    deadline = time.monotonic() + 10
    while len(_pids_of_group(proc.pid)) < 3:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    began = time.monotonic()
    viewer.stop_group(proc, grace=0.5)
    assert _pids_of_group(proc.pid) == []
    assert proc.returncode == -signal.SIGKILL
    assert 0.5 <= time.monotonic() - began < 5


def _kill_viewers_of(path: Path) -> None:
    """SIGKILL every process whose command line names `path` (the viewers this test ran)."""
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if str(path).encode() in cmdline.read_bytes().split(b"\0"):
                os.kill(int(cmdline.parent.name), signal.SIGKILL)
        except (OSError, ValueError):
            continue


@pytest.fixture(scope="module")
def tiny_rrd(tmp_path_factory):
    import rerun as rr

    path = tmp_path_factory.mktemp("rrd") / "tiny.rrd"
    rec = rr.RecordingStream("fjmj-test", recording_id="tiny")
    rec.save(path)
    rec.send_columns("/x", indexes=[rr.TimeColumn("step", sequence=np.arange(3))],
                     columns=rr.Scalars.columns(scalars=np.arange(3.0)))
    rec.flush()
    rec.disconnect()
    return path


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, pytest.param(
    signal.SIGKILL, marks=pytest.mark.skipif(not sys.platform.startswith("linux"),
                                             reason="PR_SET_PDEATHSIG is Linux's"))])
def test_a_signal_to_view_web_stops_both_servers(tiny_rrd, sig):
    """Both default ports taken (here: two test ports standing in for 9090 and 9876): fjmj
    says so, serves on free ones, prints the URL of those (it answers), and after SIGTERM,
    SIGINT or even SIGKILL to fjmj alone nothing listens on either port within 5 s."""
    web_sock, web_default = _listener()
    grpc_sock, grpc_default = _listener()
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from fjmj.recording.rerun import viewer; "
            f"viewer.WEB_PORT, viewer.GRPC_PORT = {web_default}, {grpc_default}; "
            "from fjmj.cli import main; sys.exit(main(sys.argv[1:]))")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    with web_sock, grpc_sock:
        proc = subprocess.Popen([sys.executable, "-c", code, "view", str(tiny_rrd), "--web"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)
        try:
            line = proc.stdout.readline()
            m = re.fullmatch(rf"serving {re.escape(str(tiny_rrd))} on Rerun's web viewer: "
                             r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1"
                             r"%3A(\d+)%2Fproxy\n", line)
            assert m, line
            port, grpc = int(m[1]), int(m[2])
            assert len({port, grpc, web_default, grpc_default}) == 4
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as resp:
                assert resp.status == 200 and b"<html" in resp.read(4096).lower()
            assert _answers(grpc)
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            _kill_viewers_of(tiny_rrd)  # only if the test failed: a viewer left running
    assert proc.returncode == (-sig if sig == signal.SIGKILL else 128 + sig)
    deadline = time.monotonic() + 5
    while _answers(port) or _answers(grpc):
        assert time.monotonic() < deadline, "a Rerun server still listens"
        time.sleep(0.1)
    lines = [ln for ln in err.splitlines() if ln.startswith("fjmj view")]
    stop = {signal.SIGTERM: ["fjmj view: stopped by SIGTERM; the Rerun viewer is closed"],
            signal.SIGINT: ["fjmj view: interrupted by SIGINT"], signal.SIGKILL: []}[sig]
    assert lines == [f"fjmj view: warning: port {web_default} is in use; serving on {port} "
                     "(--port sets it)",
                     f"fjmj view: warning: port {grpc_default} is in use; serving on {grpc} "
                     "(--grpc-port sets it)", *stop]


def test_view_refuses_an_rrd_that_is_not_one(tmp_path, capsys):
    """view --save garbage.rrd copied the garbage with exit 0 (issue 22, item 14)."""
    from fjmj import cli

    bad = tmp_path / "garbage.rrd"
    bad.write_bytes(b"not a recording at all\n")
    code = cli.main(["view", str(bad), "--save", str(tmp_path / "copy.rrd")])
    assert code == 2 and capsys.readouterr().err == (
        f"fjmj view: error: {bad}: not a Rerun recording (no RRF magic bytes at its start)\n")
    assert not (tmp_path / "copy.rrd").exists()
