"""SIGINT and SIGTERM end `fjmj run` at a step boundary, with every output finished once."""

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fjmj.recording import background, columns, load
from fjmj.recording.session import result_metadata, target
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
DURATION = 20.0  # s: 20000 control steps in 20 one-second blocks (~1 s of loop)
STEPS = 20000
PNG_START, PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"
#: Where a signal is aimed: the file that shows the phase has begun, and the most seconds to
#: wait after it is seen (delays drawn uniformly below that).
PHASES = {
    "setup": ("lock", 0.5),  # scenario built, kernels loading from numba's cache: no loop yet
    "loop": ("first block", 0.4),  # the loop and the writer's block writes (~0.05 s/block)
    "rrd": ("run.mcap", 0.03),  # the MCAP is finished; the .rrd is being finished
    "figures": ("figures", 1.5),  # the figures (a few seconds), then summary.json
}
#: 20 tries: 10 SIGINT and 10 SIGTERM, spread over the phases.
PLAN = ["setup"] * 3 + ["loop"] * 7 + ["rrd"] * 5 + ["figures"] * 5


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MUJOCO_GL": "disable"}


def _default_signals() -> None:
    """In the child: SIGINT and SIGTERM as a terminal gives them (a test runner started in the
    background ignores SIGINT, and a child would inherit that), in a process group of its own
    (so that signalling the group reaches the writer process too, as Ctrl-C does)."""
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _strict_json(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


class _Try:
    """One `fjmj run` process and the signal aimed at one phase of it."""

    def __init__(self, index: int, phase: str, signum: int, group: bool, delay: float,
                 root: Path) -> None:
        self.index, self.phase, self.signum, self.group, self.delay = (index, phase, signum,
                                                                       group, delay)
        self.out = root / f"try{index}"
        self.outputs = ["mcap", "rrd", "figures"] if phase == "figures" else ["mcap", "rrd"]
        self.err_path = root / f"try{index}.err"
        self.due = None  # monotonic time to send the signal at
        self.sent = False
        self.summary_before_signal = False
        self.started = time.monotonic()
        with open(self.err_path, "wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out", str(self.out),
                 "--quiet", "--set", f"run.duration={DURATION}",
                 "--set", f"record.outputs={json.dumps(self.outputs)}"],
                env=_env(), stdout=subprocess.DEVNULL, stderr=err,
                preexec_fn=_default_signals)

    def _marker_seen(self) -> bool:
        marker = PHASES[self.phase][0]
        if marker == "lock":
            return (self.out.parent / f".{self.out.name}.lock").exists()
        if marker == "first block":
            partial = self.out / "run.mcap.partial"
            try:  # the file's header is ~10 kB; one block of this run is ~600 kB
                return partial.stat().st_size > 100_000
            except FileNotFoundError:
                return False
        return (self.out / marker).exists()

    def poll(self) -> bool:
        """Send the signal when due; True once the process has exited."""
        if not self.sent:
            now = time.monotonic()
            if self.due is None and self._marker_seen():
                self.due = now + self.delay
            if self.due is not None and now >= self.due and self.proc.poll() is None:
                self.summary_before_signal = (self.out / "summary.json").exists()
                if self.group:
                    os.killpg(self.proc.pid, self.signum)
                else:
                    self.proc.send_signal(self.signum)
                self.sent = True
        if time.monotonic() - self.started > 180:
            self.proc.kill()
            pytest.fail(f"try {self.index} ({self.phase}) did not end in 180 s")
        return self.proc.poll() is not None


@pytest.fixture(scope="module")
def reference():
    """The same scenario run once in this process, uninterrupted."""
    result = load_scenario(SCEN, overrides=[f"run.duration={DURATION}"]).simulate()
    assert result.status == "completed" and result.n_samples == STEPS
    return result


def _check_try(t: _Try, reference) -> dict:
    """Every folder a signalled run leaves is complete and equals the reference on its steps;
    a run stopped before its loop leaves nothing. Returns what the try showed."""
    code = t.proc.returncode
    err = t.err_path.read_text()
    name = signal.Signals(t.signum).name
    what = f"try {t.index} ({t.phase}, {name}, sent={t.sent}): rc {code}, stderr {err!r}"
    assert not (t.out.parent / f".{t.out.name}.lock").exists(), what
    if not (t.out / "summary.json").exists():
        # Stopped before the loop: exit 128 + signal, one line, no folder.
        assert t.sent and code == 128 + t.signum, what
        assert err == f"fjmj run: interrupted by {name} before the loop started; nothing was " \
                      "written\n", what
        assert not t.out.exists(), what
        return {"phase": "before the loop"}
    if t.sent and not t.summary_before_signal:
        assert code == 128 + t.signum, what
    else:  # the signal (if any) came as the process exited: ignored
        assert code in (0, 128 + t.signum), what
    assert err == "", what
    expected = {"run.mcap", "run.rrd", "summary.json"} | (
        {"figures"} if "figures" in t.outputs else set())
    assert set(os.listdir(t.out)) == expected, what
    summary = _strict_json((t.out / "summary.json").read_text())
    rec = load(t.out / "run.mcap")
    n = rec.result.n_samples
    assert rec.complete and rec.result.status == summary["status"], what
    if summary["status"] == "interrupted":
        assert t.sent and 0 <= n < STEPS, what
        assert summary["message"] == f"interrupted by {name} at t = {n * 1e-3:.6g} s", what
        assert n % 200 == 0, what  # a chunk boundary: 1 % of the run (200 steps)
    else:
        assert summary["status"] == "completed" and n == STEPS, what
    assert rec.result.message == summary["message"], what
    for key, arr in reference.arrays.items():
        assert np.array_equal(rec.result.arrays[key], arr[:n], equal_nan=True), (what, key)
    assert (t.out / "run.rrd").read_bytes()[:4] == b"RRF2", what
    if "figures" in t.outputs:
        pngs = sorted(p.name for p in (t.out / "figures").iterdir())
        assert [f"figures/{p}" for p in pngs] == sorted(summary["outputs"]["figures"]), what
        assert len(pngs) == 7, what
        for png in pngs:
            data = (t.out / "figures" / png).read_bytes()
            assert data.startswith(PNG_START) and data.endswith(PNG_END), (what, png)
    return {"phase": "loop" if summary["status"] == "interrupted" else "finishing"}


def test_sigint_and_sigterm_at_random_moments_leave_complete_runs(reference, tmp_path):
    """20 real `fjmj run` processes (3 at a time), each sent SIGINT or SIGTERM (to it or to its
    process group) at a seeded random moment of one phase: before the loop, during the loop
    and its block writes, while the .rrd is finished, during the figures. Each ends with exit
    128 + signal and either nothing (stopped before the loop) or a complete folder: finished
    MCAP, .rrd and figures, strict summary.json, no .partial, the arrays equal to the
    uninterrupted run on the steps it holds, bit for bit."""
    rng = random.Random(20261213)
    plan = list(PLAN)
    rng.shuffle(plan)
    waiting = [(i, phase, (signal.SIGINT, signal.SIGTERM)[i % 2], rng.random() < 0.5,
                rng.uniform(0.0, PHASES[phase][1])) for i, phase in enumerate(plan)]
    running, done = [], []
    while waiting or running:
        while waiting and len(running) < 3:
            running.append(_Try(*waiting.pop(0), tmp_path))
        for t in list(running):
            if t.poll():
                running.remove(t)
                done.append(t)
        time.sleep(0.002)
    seen = [(_check_try(t, reference)["phase"], t.sent, t.summary_before_signal) for t in done]
    # Coverage: signals stopped loops, and came while the outputs were being finished.
    assert sum(sent for _, sent, _ in seen) >= 18, seen  # the markers were met
    assert sum(phase == "loop" for phase, _, _ in seen) >= 3, seen
    assert sum(phase == "finishing" and not late for phase, _, late in seen) >= 3, seen


class _InterruptedAfterSend:
    """The writer's pipe, with a KeyboardInterrupt raised once right after the block that
    starts at `at` was sent: as a signal handled between the send and `write_block` noting it
    (the race behind "block at step 9000 does not continue step 10000")."""

    def __init__(self, conn, at: int) -> None:
        self.conn, self.at, self.raised = conn, at, False

    def send(self, message) -> None:
        self.conn.send(message)
        if message[0] == "block" and message[2] == self.at and not self.raised:
            self.raised = True
            raise KeyboardInterrupt

    def __getattr__(self, name):
        return getattr(self.conn, name)


def test_a_block_handed_over_twice_is_written_once(tmp_path):
    """The runner hands the block again after an interrupt that came just after it was sent;
    the writer process writes it once: the MCAP loads, and equals the run bit for bit."""
    if not background.available():
        pytest.skip("no fork here")
    from fjmj import runner

    scen = load_scenario(SCEN, overrides=["run.duration=3", "record.outputs=['mcap']"])
    controller = scen.build_controller()
    layout = columns.specs(runner.allocate(0, 2, controller.diagnostic_shapes()), 2,
                           controller.diagnostic_units())
    recorder = background.BackgroundRecorder(
        layout, block_rows=1000, total_steps=3000,
        target=target(scen, tmp_path, layout, plant="mujoco"), names=("mcap",))
    recorder._conn = racy = _InterruptedAfterSend(recorder._conn, 1000)
    result = scen.simulate(on_block=recorder.write_block)
    assert racy.raised
    # The interrupt reached the runner inside the block callback: the run stops there, and
    # its last flush hands rows 1000..1999 over again.
    assert result.status == "interrupted" and result.n_samples == 2000
    recorder.close(result_metadata(result), result.status, result.message)
    got = load(tmp_path / "run.mcap").result
    assert got.n_samples == 2000 and got.status == "interrupted"
    for key, arr in result.arrays.items():
        assert np.array_equal(got.arrays[key], arr, equal_nan=True), key


def test_an_ignored_sigint_stays_ignored(tmp_path):
    """A run started with SIGINT ignored (a background job of a non-interactive shell) keeps
    ignoring it, as Python itself does: the run completes with exit 0; SIGTERM still stops
    the next one with exit 143."""
    out = tmp_path / "bg"

    def ignoring() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    cmd = [sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out", str(out), "--quiet",
           "--set", "run.duration=20", "--set", "record.outputs=['mcap']"]
    for signum, code, status in ((signal.SIGINT, 0, "completed"),
                                 (signal.SIGTERM, 143, "interrupted")):
        proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, preexec_fn=ignoring)
        partial = out / "run.mcap.partial"
        deadline = time.monotonic() + 120
        while not (partial.exists() and partial.stat().st_size > 100_000):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.005)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == code and err == b""
        summary = _strict_json((out / "summary.json").read_text())
        assert summary["status"] == status
        assert re.fullmatch(r"ran 20 s|interrupted by SIGTERM at t = \d+(\.\d+)? s",
                            summary["message"])
