"""`fjmj run`'s output folder: one run at a time (a lock), no stale file after a rerun, and a
one-line exit 2 for an --out that cannot be a folder."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fjmj import cli
from fjmj.recording import load

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
MCAP_ONLY = ["--set", "record.outputs=['mcap']", "--quiet"]
LOCK_MESSAGE = re.compile(r"fjmj run: error: --out (?P<out>\S+): in use by another fjmj run "
                          r"\(pid (?P<pid>\d+), started \d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\); wait "
                          r"for it or choose another --out\n")
RAISES_LATER = '''
import numpy as np

class _Late:
    """Zero torque, then a RuntimeError at its 1500th step (after the first block)."""
    def __init__(self, n):
        self.n, self.calls = n, 0
    def diagnostic_shapes(self):
        return {}
    def diagnostic_units(self):
        return {}
    def reset(self, t, y, ref, bounds):
        self.calls = 0
    def __call__(self, t, y, ref, bounds, dt):
        self.calls += 1
        if self.calls == 1500:
            raise RuntimeError("plug-in bug at step 1500")
        return np.zeros(self.n), {}

def make(params, model, gains):
    return _Late(params.n)
'''


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MUJOCO_GL": "disable"}


def _run_cmd(out: Path, *sets: str) -> list[str]:
    cmd = [sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out", str(out), *MCAP_ONLY]
    for s in sets:
        cmd += ["--set", s]
    return cmd


def test_two_runs_into_one_folder_at_once(tmp_path):
    """Started together, the run that takes the lock first runs; the other exits 2 naming it,
    before touching the folder, which then holds exactly the winner's run."""
    out = tmp_path / "shared"
    runs = {seed: subprocess.Popen(_run_cmd(out, f"run.seed={seed}", f"run.duration={dur}"),
                                   env=_env(), stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
            for seed, dur in ((1, 20.0), (2, 21.0))}  # each holds the lock for seconds
    errs = {seed: proc.communicate(timeout=300)[1] for seed, proc in runs.items()}
    codes = {seed: proc.returncode for seed, proc in runs.items()}
    assert sorted(codes.values()) == [0, 2], (codes, errs)
    winner = next(seed for seed, code in codes.items() if code == 0)
    loser = 3 - winner
    match = LOCK_MESSAGE.fullmatch(errs[loser])
    assert match is not None, errs[loser]
    assert match["out"] == str(out) and int(match["pid"]) == runs[winner].pid
    assert errs[winner] == ""
    assert sorted(os.listdir(out)) == ["run.mcap", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    duration = {1: 20.0, 2: 21.0}[winner]
    assert summary["seed"] == winner and summary["metrics"]["duration"] == duration
    rec = load(out / "run.mcap")
    assert rec.complete and rec.result.n_samples == round(duration * 1000)
    assert rec.metadata["fjmj.run"]["seed"] == str(winner)
    assert not (tmp_path / ".shared.lock").exists()  # removed by its holder


def test_a_rerun_leaves_no_file_of_the_earlier_run(tmp_path, capsys):
    """A full run (MCAP, .rrd, figures), then a rerun with record.outputs = ["mcap"]: the
    folder holds the rerun's two files only (no figures/, no run.rrd)."""
    out = tmp_path / "run"
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet",
                     "--set", "run.duration=0.3"]) == 0
    # The run's own signal handlers are gone again (cli.main can be called in a process).
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers
    assert sorted(os.listdir(out)) == ["figures", "run.mcap", "run.rrd", "summary.json"]
    assert len(os.listdir(out / "figures")) == 7
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY,
                     "--set", "run.duration=0.2"]) == 0
    assert sorted(os.listdir(out)) == ["run.mcap", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outputs"] == {"mcap": "run.mcap", "rrd": None, "figures": []}
    assert load(out / "run.mcap").result.n_samples == 200
    capsys.readouterr()


def test_a_failed_rerun_leaves_no_summary_of_the_earlier_run(tmp_path, monkeypatch, capsys):
    """A rerun whose plug-in controller raises at step 1500 exits 2 (issue 22: a plug-in's
    error is the user's, one line); the folder holds that run's own files, finished as far as
    the step that failed (1500 rows), and its summary.json: nothing of the earlier run."""
    (tmp_path / "lateplug.py").write_text(RAISES_LATER)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY,
                     "--set", "run.duration=0.2"]) == 0
    capsys.readouterr()
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY, "--controller",
                     "lateplug:make", "--set", "run.duration=2"]) == 2
    err = capsys.readouterr().err
    message = ("controller 'lateplug:make': __call__() raised RuntimeError: plug-in bug at "
               "step 1500 (at t = 1.499 s)")
    assert err == f"fjmj run: error: {message}\n"
    assert sorted(os.listdir(out)) == ["run.mcap", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "controller_error" and summary["message"] == message
    assert summary["controller"] == "lateplug:make"
    rec = load(out / "run.mcap")
    assert rec.complete and rec.result.n_samples == 1500
    assert rec.metadata["fjmj.run"]["controller"] == "lateplug:make"  # the rerun's


def test_a_killed_rerun_leaves_no_summary_and_does_not_block_the_next(tmp_path, capsys):
    """SIGKILL during a rerun: the folder holds that run's run.mcap.partial and no summary.json;
    its lock file stays, but the kernel dropped the lock, so the next run goes ahead."""
    out = tmp_path / "run"
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY,
                     "--set", "run.duration=0.2"]) == 0
    proc = subprocess.Popen(_run_cmd(out, "run.duration=60"), env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    partial = out / "run.mcap.partial"
    deadline = time.monotonic() + 120
    try:
        while not (partial.exists() and partial.stat().st_size > 100_000):  # a block is on disk
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.005)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert os.listdir(out) == ["run.mcap.partial"]
    assert load(partial).result.n_samples >= 1000
    lock = tmp_path / ".run.lock"
    assert json.loads(lock.read_text())["pid"] == proc.pid  # stale: its holder is dead
    capsys.readouterr()
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY,
                     "--set", "run.duration=0.3"]) == 0
    assert sorted(os.listdir(out)) == ["run.mcap", "summary.json"]
    assert load(out / "run.mcap").result.n_samples == 300
    assert not lock.exists()


def _unwritable(tmp_path: Path) -> tuple[str, str]:
    if os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder: permissions do not bite")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return str(ro / "run"), f"cannot write in {ro} (permission denied)"


@pytest.mark.parametrize("case", ["file", "under a file", "unwritable"])
def test_an_out_that_cannot_be_a_folder_exits_2_before_running(case, tmp_path, capsys):
    file = tmp_path / "taken"
    file.write_text("not a folder")
    if case == "file":
        out, message = str(file), "is a file; expected a folder for the run's outputs"
    elif case == "under a file":
        out, message = str(file / "sub" / "run"), f"{file} is a file, not a folder"
    else:
        out, message = _unwritable(tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert cli.main(["run", str(SCEN), "--out", out, *MCAP_ONLY]) == 2
    assert capsys.readouterr().err == f"fjmj run: error: --out {out}: {message}\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing ran
    assert file.read_text() == "not a folder"


def test_a_folder_with_other_files_is_refused_untouched(tmp_path, capsys):
    """A folder that holds anything fjmj run does not write is not emptied: exit 2, and the
    files (even one named like an output) are kept."""
    out = tmp_path / "mine"
    (out / "figures").mkdir(parents=True)
    (out / "summary.json").write_text("{}")
    (out / "figures" / "notes.txt").write_text("keep me")
    assert cli.main(["run", str(SCEN), "--out", str(out), *MCAP_ONLY]) == 2
    assert capsys.readouterr().err == (
        f"fjmj run: error: --out {out}: holds 'figures/notes.txt', which fjmj run does not "
        "write; choose a new or empty folder, or an earlier run's\n")
    assert (out / "summary.json").read_text() == "{}"
    assert (out / "figures" / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(("verb", "layout"), [("bench", "BENCH"), ("sweep", "SWEEP")])
def test_bench_and_sweep_own_their_folders(tmp_path, capsys, verb, layout):
    """Like fjmj run's: a folder in use exits 2 naming the holder, a folder holding a file the
    verb does not write is refused, a run folder is refused, and a fresh start removes the
    earlier outputs (a bench's run folders too) while a bench's --resume keeps them."""
    from fjmj import outdir

    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "short.toml").write_text(
        (ROOT / "scenarios" / "suite" / "paper_down.toml").read_text()
        .replace("duration = 20.0", "duration = 0.05").replace("settle = 5.0", "settle = 0.01"))
    out = tmp_path / "out"
    args = (["bench", "--suite", str(suite), "--controllers", "pd_gravity", "--episodes", "2"]
            if verb == "bench" else
            ["sweep", str(suite / "short.toml"), "--sample", "robot.stiffness=scale(0.9,1.1)",
             "--runs", "2", "--controllers", "pd_gravity"])
    args += ["--quiet", "--out", str(out)]
    with outdir.claim(out, getattr(outdir, layout)):
        proc = subprocess.run([sys.executable, "-m", "fjmj.cli", *args], env=_env(),
                              capture_output=True, text=True)
    assert proc.returncode == 2
    assert re.fullmatch(rf"fjmj {verb}: error: --out {re.escape(str(out))}: in use by another "
                        rf"fjmj {verb} \(pid {os.getpid()}, started [0-9T:-]+\); wait for it "
                        r"or choose another --out\n", proc.stderr), proc.stderr
    assert cli.main(args) == 0
    capsys.readouterr()
    stale = out / "runs" / "gone" / "summary.json" if verb == "bench" else \
        out / "plots" / "gone.png"
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_text("{}")
    if verb == "bench":  # resuming keeps what is there (a sweep redraws every histogram)
        assert cli.main([*args, "--resume"]) == 0
        assert stale.exists()
    assert cli.main(args) == 0  # a fresh start removes it
    assert not stale.exists() and (out / "results.jsonl").exists()
    (out / "notes.txt").write_text("mine")
    assert cli.main(args) == 2
    assert capsys.readouterr().err == (
        f"fjmj {verb}: error: --out {out}: holds 'notes.txt', which fjmj {verb} does not "
        f"write; choose a new or empty folder, or an earlier {verb}'s\n")
    assert (out / "notes.txt").read_text() == "mine"
    run_folder = tmp_path / "run"
    assert cli.main(["run", str(suite / "short.toml"), "--out", str(run_folder), *MCAP_ONLY,
                     "--set", "controller.kind='pd_gravity'"]) == 0
    capsys.readouterr()
    assert cli.main([*args[:-1], str(run_folder)]) == 2
    assert "holds 'run.mcap', which" in capsys.readouterr().err
    assert cli.main(["run", str(suite / "short.toml"), "--out", str(out), *MCAP_ONLY]) == 2
    assert "which fjmj run does not write" in capsys.readouterr().err
