"""A full disk, a file size limit and a read-only file system: one line naming the file and exit
2 for every verb that writes (issue 22, item 12), no traceback, no summary.json of a run that
could not be written. The full and read-only file systems are small tmpfs mounts made here (the
test skips, saying why, where mounting is not allowed); the file size limit is RLIMIT_FSIZE."""

from __future__ import annotations

import contextlib
import os
import re
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fjmj import cli

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"


@contextlib.contextmanager
def _tmpfs(where: Path, kilobytes: int, *, read_only: bool = False):
    where.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kilobytes}k", "tmpfs",
                           str(where)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'not root'})")
    try:
        (where / "out").mkdir()
        if read_only:
            subprocess.run(["mount", "-o", "remount,ro", str(where)], check=True)
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def _fill(fs: Path, leave_kib: int) -> None:
    """Fill the file system up to `leave_kib` KiB free."""
    free = os.statvfs(fs).f_bavail * os.statvfs(fs).f_frsize
    (fs / "fill").write_bytes(b"\0" * max(0, free - leave_kib * 1024))


FULL = re.compile(r"fjmj (run|sweep|bench): error: cannot write (\S+): No space left on "
                  r"device\n")


@pytest.mark.parametrize(("outputs", "duration", "leave", "failing"), [
    ('["mcap", "rrd"]', 20.0, 256, r".*/run\.(mcap|rrd)\.partial"),
    ('["rrd"]', 20.0, 256, r".*/run\.rrd\.partial"),
    ('["mcap", "figures"]', 0.5, 560, r".*/figures/[a-z0-9_]+\.png"),
])
def test_a_run_on_a_full_disk_is_one_line_and_exit_2(tmp_path, capsys, outputs, duration,
                                                      leave, failing):
    """The MCAP, the .rrd (whose Rerun writer says why only in its log, which is off in the
    writer process) and a figure, each the first to find the disk full."""
    with _tmpfs(tmp_path / "fs", 2048) as fs:
        _fill(fs, leave)
        code = cli.main(["run", str(SCEN), "--out", str(fs / "out"), "--quiet",
                         "--set", f"run.duration={duration}",
                         "--set", f"record.outputs={outputs}"])
        err = capsys.readouterr().err
        m = FULL.fullmatch(err)
        assert code == 2 and m is not None, err
        assert re.fullmatch(failing, m.group(2)), err
        assert not (fs / "out" / "summary.json").exists()
        assert not (fs / "out" / "run.rrd.partial").exists()  # removed, not left half-written


@pytest.mark.parametrize("verb", [
    ["sweep", str(SCEN), "--grid", "controller.H=2,3", "--set", "run.duration=0.2"],
    ["bench", "--episodes", "1", "--controllers", "pd_gravity"]])
def test_sweep_and_bench_on_a_full_disk_are_one_line_and_exit_2(tmp_path, capsys, verb):
    """With no room at all the lock file's record fails; with a little, a journal row, the
    tables or a plot (whichever is first): each names its file."""
    with _tmpfs(tmp_path / "fs", 1024) as fs:
        out = fs / "out"
        _fill(fs, 0)
        code = cli.main([*verb, "--out", str(out), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and err == (f"fjmj {verb[0]}: error: --out {out}: cannot write its "
                                     f"lock file {fs / '.out.lock'} (No space left on "
                                     "device)\n"), err
        (fs / "fill").unlink()
        _fill(fs, 12)
        code = cli.main([*verb, "--out", str(out), "--quiet"])
        err = capsys.readouterr().err
        m = FULL.fullmatch(err)
        assert code == 2 and m is not None, err
        assert m.group(2).startswith(str(out)), err


@pytest.mark.parametrize(("kib", "failing"), [
    (64, r"the recorder's shared memory \(\d+ bytes\)"),  # a memfd is limited too
    (3500, r".*/run\.(mcap|rrd)\.partial"),  # 20 s: 12.9 MB of MCAP, 14.8 MB of .rrd
])
def test_a_file_size_limit_is_one_line_and_exit_2(tmp_path, kib, failing):
    """RLIMIT_FSIZE (SIGXFSZ ignored, so a write past it fails with EFBIG) in the console
    script and the processes it forks."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, kib * 1024))

    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=300,
                          preexec_fn=limit,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src"),
                               "MUJOCO_GL": "disable"})
    assert proc.returncode == 2, proc.stderr
    assert re.fullmatch(rf"fjmj run: error: cannot write {failing}: File too large\n",
                        proc.stderr), proc.stderr
    assert not (out / "summary.json").exists()


def test_a_read_only_file_system_is_one_line_and_exit_2(tmp_path, capsys):
    with _tmpfs(tmp_path / "fs", 256, read_only=True) as fs:
        out = fs / "out"
        cases = [
            (["run", str(SCEN), "--quiet"], f"--out {out}: cannot write in {out} (a read-only "
                                            "file system)"),
            (["sweep", str(SCEN), "--grid", "controller.H=2,3", "--quiet"],
             f"--out {out}: cannot write in {out} (a read-only file system)"),
            (["bench", "--episodes", "1", "--quiet"],
             f"--out {out}: cannot write in {out} (a read-only file system)"),
        ]
        for args, message in cases:
            code = cli.main([*args, "--out", str(out)])
            err = capsys.readouterr().err
            assert code == 2 and err == f"fjmj {args[0]}: error: {message}\n", err
        code = cli.main(["export-model", "-o", str(out / "m.xml")])
        err = capsys.readouterr().err
        assert code == 2 and err == (f"fjmj export-model: error: -o {out / 'm.xml'}: cannot "
                                     "write: Read-only file system\n"), err
        run = tmp_path / "run"  # a recorded run elsewhere, its .rrd saved into the read-only fs
        assert cli.main(["run", str(SCEN), "--out", str(run), "--quiet", "--set",
                         "run.duration=0.1", "--set", "record.outputs=['rrd']"]) == 0
        capsys.readouterr()
        code = cli.main(["view", str(run), "--save", str(out / "copy.rrd")])
        err = capsys.readouterr().err
        assert code == 2 and err == (f"fjmj view: error: {out / 'copy.rrd'}: cannot write: "
                                     "Read-only file system\n"), err
        file = tmp_path / "a-file"
        file.write_text("x")
        code = cli.main(["bench", "--episodes", "1", "--quiet", "--out", str(file)])
        err = capsys.readouterr().err
        assert code == 2 and err == (f"fjmj bench: error: --out {file}: is a file; expected a "
                                     "folder for the run's outputs\n"), err


def _console(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fjmj.cli", *args], stderr=subprocess.PIPE,
                          text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src"),
                               "MUJOCO_GL": "disable"}, **kw)


def test_a_full_standard_output_is_one_line_and_exit_2(tmp_path):
    """> /dev/full: the run finishes its files, its report cannot be printed (issue 22, item
    12: exit 1 with a traceback)."""
    out = tmp_path / "out"
    with open("/dev/full", "w") as full:
        proc = _console(["run", str(SCEN), "--out", str(out), "--quiet",
                         "--set", "run.duration=0.2"], stdout=full)
    assert proc.returncode == 2 and proc.stderr == (
        "fjmj run: error: cannot write standard output: No space left on device\n")
    assert (out / "summary.json").exists()


def test_a_closed_standard_output_is_refused_before_anything_runs(tmp_path):
    """>&-: refused in one line (a file opened later would have taken descriptor 1); a closed
    standard input or error is given /dev/null and the command runs."""
    out = tmp_path / "out"
    proc = _console(["run", str(SCEN), "--out", str(out), "--quiet"],
                    preexec_fn=lambda: os.close(1))
    assert proc.returncode == 2 and proc.stderr == (
        "fjmj: error: standard output is closed (>&-): fjmj reports what it wrote there; give "
        "it a file, or /dev/null\n")
    assert not out.exists()
    for fd in (0, 2):
        proc = _console(["validate", str(SCEN)], stdout=subprocess.PIPE,
                        preexec_fn=lambda fd=fd: os.close(fd))
        assert proc.returncode == 0 and proc.stdout.endswith(": ok (2 links, mujoco plant, "
                                                             "controller paper, 20 s)\n")


def test_record_episode_on_a_full_disk_is_one_line_and_leaves_no_episode(tmp_path):
    """RecordEpisode raised a raw OSError and left a half-written episode folder, which
    blocked any later recording into the folder (issue 22, item 14)."""
    import numpy as np

    import fjmj.envs as fe
    from fjmj.envs.recording import RecordEpisode

    # 2 MiB: once the fill is gone there is room for a short episode, and more than the
    # MIN_FREE_BYTES (1 MiB) the .rrd asks for before Rerun opens it.
    with _tmpfs(tmp_path / "fs", 2048) as fs:
        _fill(fs, 16)
        env = RecordEpisode(fe.FjmjEnv(SCEN, overrides=["run.duration=1.0"]), fs / "out")
        env.reset(seed=0)
        with pytest.raises(fe.EnvError) as err:
            for _ in range(1000):
                env.step(np.zeros(2))
        assert re.fullmatch(r"RecordEpisode: episode 0: cannot write \S+/episode-000000/"
                            r"run\.(mcap|rrd)(\.partial)?: No space left on device",
                            str(err.value)), str(err.value)
        assert not list((fs / "out").glob("episode-*")) and env.written == []
        (fs / "fill").unlink()
        again = RecordEpisode(fe.FjmjEnv(SCEN, overrides=["run.duration=0.05"]), fs / "out")
        again.reset(seed=0)
        for _ in range(50):
            again.step(np.zeros(2))
        assert [p.name for p in again.written] == ["episode-000000"]


def test_an_rrd_on_a_nearly_full_disk_is_refused_before_rerun_opens_it(tmp_path):
    """Rerun's `save` blocked for ever when its file writer hit ENOSPC while `save` flushed
    (the test above hung so with 4 KiB left for the .rrd): below MIN_FREE_BYTES free the
    writer raises ENOSPC before Rerun opens the file, and nothing is left behind."""
    import errno

    from fjmj.recording.rerun import writer as rrd
    from fjmj.scenario import load_scenario

    scen = load_scenario(SCEN, overrides=["run.duration=0.01"])
    shapes = {key: a.shape[1:] for key, a in scen.simulate().arrays.items()}
    with _tmpfs(tmp_path / "fs", 2048) as fs:
        # more than the 2-link arm's header and blueprint (about 90 KiB), less than the floor
        _fill(fs, rrd.MIN_FREE_BYTES // 1024 - 64)
        with pytest.raises(OSError) as err:
            rrd.RrdWriter(fs / "out" / "run.rrd", scen.params, shapes=shapes,
                          dt=scen.run.control_period, name=scen.name,
                          scenario_text=scen.text, view_rate=scen.record.view_rate)
        assert err.value.errno == errno.ENOSPC
        assert err.value.filename == str(fs / "out" / "run.rrd.partial")
        assert list((fs / "out").iterdir()) == []
