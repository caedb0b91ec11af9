"""SIGINT and SIGTERM at seeded random moments of `fjmj bench` and `fjmj sweep` (issue 22,
acceptance): 10 moments per verb and signal, from the interpreter's start-up to the writing of
the tables. Every time the exit code is 128 + the signal (or 0 when the command had finished
first), no table counts an interrupted run, and no worker outlives the command by 5 s."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import default_sigint, session_processes

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "scenarios" / "suite"
MOMENTS = 10  # per verb and signal
#: s after the start at which a signal may come (from when the console script's handlers are in
#: place, some 0.1 s, to after the end): the start-up (imports, the scenarios, the
#: pool's workers) takes about 1.5 s here and the runs about 2 s more.
WINDOW = (0.15, 4.0)
FINISHED = {"completed", "constraint_violated", "diverged"}
SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM}


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """One suite scenario cut to 0.5 s, as a suite folder of its own."""
    folder = tmp_path_factory.mktemp("suite")
    text = (SUITE / "paper_down.toml").read_text()
    text = text.replace("duration = 20.0", "duration = 0.5").replace("settle = 5.0",
                                                                      "settle = 0.1")
    (folder / "paper_down.toml").write_text(text)
    return folder


def _command(verb: str, suite: Path, out: Path) -> list[str]:
    if verb == "bench":
        args = ["bench", "--suite", str(suite), "--controllers", "paper,pd_gravity",
                "--episodes", "6"]
    else:
        args = ["sweep", str(suite / "paper_down.toml"), "--sample",
                "robot.stiffness=scale(0.9,1.1)", "--runs", "6", "--controllers",
                "paper,pd_gravity"]
    return [sys.executable, "-m", "fjmj.cli", *args, "--jobs", "2", "--quiet", "--out",
            str(out)]


def _check(verb: str, out: Path, code: int, signum: int, err: str) -> None:
    """What the folder holds after the command ended with `code`."""
    journal = out / "results.jsonl"
    rows = [json.loads(line) for line in journal.read_text().splitlines()] \
        if journal.exists() else []
    assert {r["status"] for r in rows} <= FINISHED, rows  # never a cut-short run
    assert len({r["run"] for r in rows}) == len(rows)
    planned = 12
    if code == 0:
        assert len(rows) == planned
        table = out / ("leaderboard.md" if verb == "bench" else "sweep.md")
        assert table.exists() and "**Partial**" not in table.read_text()
        return
    assert code == 128 + signum, (code, err)
    assert err.count("\n") <= 1, err  # one line (or none, for a signal in the start-up)
    if err.startswith(f"fjmj {verb}"):  # past the start-up: it says how to go on
        assert "--resume" in err, err
    if verb == "bench":  # nothing is ranked from an interrupted bench
        assert not (out / "leaderboard.md").exists() or len(rows) == planned
    elif (out / "sweep.md").exists() and len(rows) < planned:
        assert "**Partial**" in (out / "sweep.md").read_text()


@pytest.mark.parametrize("name", list(SIGNALS))
@pytest.mark.parametrize("verb", ["bench", "sweep"])
def test_a_signal_at_any_moment(suite, tmp_path, verb, name):
    signum = SIGNALS[name]
    rng = np.random.default_rng([22, ["bench", "sweep"].index(verb), signum])
    delays = sorted(rng.uniform(*WINDOW, size=MOMENTS).tolist())
    outcomes = []
    for i, delay in enumerate(delays):
        out = tmp_path / f"try{i}"
        start = time.monotonic()
        proc = subprocess.Popen(_command(verb, suite, out), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, start_new_session=True,
                                preexec_fn=default_sigint,
                                env={**os.environ, "MUJOCO_GL": "disable",
                                     "PYTHONPATH": str(ROOT / "src")})
        time.sleep(max(0.0, start + delay - time.monotonic()))
        sent = proc.poll() is None
        if sent:
            proc.send_signal(signum)
        signalled = time.monotonic()
        _, err = proc.communicate(timeout=60)
        if sent:
            assert time.monotonic() - signalled < 5.0, f"try {i} at {delay:.2f} s"
        _check(verb, out, proc.returncode, signum, err)
        deadline = time.monotonic() + 5
        while session_processes(proc.pid):
            assert time.monotonic() < deadline, \
                f"try {i}: left running {session_processes(proc.pid)}"
            time.sleep(0.1)
        outcomes.append(proc.returncode)
    # The window reaches both the interrupted and (its end) the finished commands' moments.
    assert outcomes.count(128 + signum) >= MOMENTS // 2, outcomes


#: Runs fjmj's console script with a signal sent to itself right after each spawn worker has
#: started and before this process has written the worker its preparation data: the moment
#: a seeded try of `test_a_signal_at_any_moment` once hit in CI (the worker read nothing,
#: printed a traceback and outlived the command).
_AFTER_SPAWN = """
import os, signal, sys
import multiprocessing.util as util
spawn = util.spawnv_passfds
def started(path, args, fds):
    pid = spawn(path, args, fds)
    if any(b"spawn_main" in os.fsencode(a) for a in args):
        os.kill(os.getpid(), signal.SIGINT)
    return pid
util.spawnv_passfds = started
sys.argv[0] = "fjmj"
from fjmj.cli import entry
entry()
"""


@pytest.mark.parametrize("verb", ["bench", "sweep"])
def test_a_signal_as_a_worker_starts(suite, tmp_path, verb):
    out = tmp_path / "out"
    command = _command(verb, suite, out)
    command[1:3] = ["-c", _AFTER_SPAWN]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=default_sigint,
                            env={**os.environ, "MUJOCO_GL": "disable",
                                 "PYTHONPATH": str(ROOT / "src")})
    _, err = proc.communicate(timeout=60)
    _check(verb, out, proc.returncode, signal.SIGINT, err)
    assert proc.returncode == 128 + signal.SIGINT and err.startswith(f"fjmj {verb}:"), err
    deadline = time.monotonic() + 5
    while session_processes(proc.pid):
        assert time.monotonic() < deadline, f"left running {session_processes(proc.pid)}"
        time.sleep(0.1)


#: Runs fjmj's console script with SIGINT sent to itself at one of the moments between the
#: command's own handlers: as `main` sets up the command's arguments (before its handlers),
#: and right after `main` returned (in the exit). CI's seeded tries hit such a moment once:
#: `interrupts.Signalled` escaped as a traceback with exit 1.
_IN_A_GAP = """
import os, signal, sys
from fjmj import cli
where = sys.argv.pop(1)
if where == "set-up":
    list_ = list
    def noisy(*args):
        os.kill(os.getpid(), signal.SIGINT)
        return list_(*args)
    cli.list = noisy  # main's `args.argv = list(...)`, between its two try blocks
else:
    main = cli.main
    def then_signalled(*args):
        code = main(*args)
        os.kill(os.getpid(), signal.SIGINT)  # the command is over
        return code
    cli.main = then_signalled
sys.argv[0] = "fjmj"
cli.entry()
"""


@pytest.mark.parametrize("where", ["set-up", "exit"])
def test_a_signal_between_the_commands_handlers(suite, tmp_path, where):
    out = tmp_path / "out"
    command = _command("sweep", suite, out)
    command[1:3] = ["-c", _IN_A_GAP, where]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=120,
                          preexec_fn=default_sigint,
                          env={**os.environ, "MUJOCO_GL": "disable",
                               "PYTHONPATH": str(ROOT / "src")})
    _check("sweep", out, proc.returncode, signal.SIGINT, proc.stderr)  # one line at most
    if where == "exit":  # the tables were written: 130 (the signal seen) or 0 (ignored)
        assert proc.returncode in (0, 128 + signal.SIGINT), proc.stderr
        assert "**Partial**" not in (out / "sweep.md").read_text()
    else:
        assert proc.returncode == 128 + signal.SIGINT, proc.stderr
