"""A plug-in controller behind `fjmj.controllers.guard`: whatever it raises, returns or does to
the process ends as one line and exit 2 (issue 22, items 12, 13 and 14), a time budget ends a
slow one, and a second signal ends one that never returns (item 8)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fjmj import cli
from fjmj.controllers import guard
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "suite" / "paper_down.toml"
SHORT = ["--set", "run.duration=0.2", "--quiet"]
FAIL_STEP = 50  # the 50th call (k = 49, t = 0.049 s) misbehaves: 50 rows are kept

PLUGIN = '''
import os, sys, time
from pathlib import Path
import numpy as np

class C:
    def __init__(self, n, where, what):
        self.n, self.where, self.what, self.k = n, where, what, 0
    def _act(self, where):
        if where != self.where:
            return
        w = self.what
        if w == "raise":
            raise RuntimeError("boom\\nsecond line")
        if w == "exit0":
            raise SystemExit(0)
        if w == "osexit":
            os._exit(0)
        if w == "kbint":
            raise KeyboardInterrupt
        if w == "slow":
            time.sleep(0.05)
        if w in ("hang", "stubborn"):
            Path(os.environ["FJMJ_TEST_MARKER"]).write_text("hanging")
            while True:
                try:
                    time.sleep(1e6)
                except BaseException:
                    if w == "hang":
                        raise
    def diagnostic_shapes(self):
        self._act("shapes")
        return {"huge": (1000, 1000)} if self.what == "huge" else \\
            {"bad": "x"} if self.what == "badshape" else {"e": (self.n,)}
    def diagnostic_units(self):
        self._act("units")
        return {"e": ("rad",)}
    def reset(self, t, y, ref, bounds):
        self._act("reset")
    def __call__(self, t, y, ref, bounds, dt):
        self.k += 1
        if self.k == FAIL_STEP:
            self._act("call")
        e = ref[0] - y[:self.n]
        w = self.what
        if w == "u_only":
            return np.zeros(self.n)
        if w == "complex_u":
            return np.zeros(self.n, dtype=complex), {"e": e}
        if w == "strings":
            return np.array(["1", "2"]), {"e": e}
        if w == "no_diag":
            return np.zeros(self.n), {}
        if w == "diag_shape":
            return np.zeros(self.n), {"e": e[:1]}
        return 40.0 * e, {"e": e}

def make(where, what):
    def factory(params, model, gains):
        return C(params.n, where, what)
    return factory

for _where in ("factory", "shapes", "units", "reset", "call"):
    for _what in ("raise", "exit0", "osexit", "kbint", "slow", "hang", "stubborn"):
        globals()[f"{_where}_{_what}"] = make(_where, _what)
for _what in ("huge", "badshape", "u_only", "complex_u", "strings", "no_diag", "diag_shape"):
    globals()[_what] = make(None, _what)

def factory_raise(params, model, gains):
    raise RuntimeError("boom\\nsecond line")

def factory_exit(params, model, gains):
    sys.exit(3)
'''.replace("FAIL_STEP", str(FAIL_STEP))


@pytest.fixture
def plug(tmp_path, monkeypatch):
    (tmp_path / "evilplug.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _run(name: str, out: Path, capsys, *extra: str) -> tuple[int, str]:
    code = cli.main(["run", str(SCEN), "--out", str(out), "--controller", f"evilplug:{name}",
                     *SHORT, *extra])
    return code, capsys.readouterr().err


WHERE = "controller 'evilplug:{}'"


@pytest.mark.parametrize(("name", "message"), [
    ("factory_raise", "the factory raised RuntimeError: boom\\nsecond line"),
    ("factory_exit", "the factory raised SystemExit: 3"),
    ("shapes_raise", "diagnostic_shapes() raised RuntimeError: boom\\nsecond line"),
    ("shapes_exit0", "diagnostic_shapes() raised SystemExit: 0"),
    ("shapes_osexit", "diagnostic_shapes() called os._exit(0)"),
    ("units_raise", "diagnostic_units() raised RuntimeError: boom\\nsecond line"),
    ("units_kbint", "diagnostic_units() raised KeyboardInterrupt"),
    ("reset_raise", "reset() raised RuntimeError: boom\\nsecond line"),
    ("reset_osexit", "reset() called os._exit(0)"),
    ("badshape", "diagnostic_shapes(): 'bad' must be a tuple of whole numbers >= 0, got 'x'"),
    ("huge", "diagnostic_shapes(): more than 10000 numbers per control step"),
])
def test_a_plugin_failing_before_the_loop_exits_2_and_writes_nothing(plug, capsys, name,
                                                                     message):
    out = plug / "out"
    code, err = _run(name, out, capsys)
    assert code == 2, err
    assert err == f"fjmj run: error: {WHERE.format(name)}: {message}\n" or (
        err.startswith(f"fjmj run: error: {WHERE.format(name)}: {message}")
        and err.count("\n") == 1)
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(("name", "message"), [
    ("call_raise", "__call__() raised RuntimeError: boom\\nsecond line"),
    ("call_exit0", "__call__() raised SystemExit: 0"),
    ("call_osexit", "__call__() called os._exit(0)"),
    ("call_kbint", "__call__() raised KeyboardInterrupt"),
])
def test_a_plugin_failing_in_the_loop_is_a_finished_controller_error(plug, capsys, name,
                                                                     message):
    """Files finished as far as the failing step: rows 0..49, the 50th (t = 0.049 s) without
    u; summary.json says controller_error; exit 2 with the message on one line."""
    from fjmj.recording import load

    out = plug / "out"
    code, err = _run(name, out, capsys)
    full = f"{WHERE.format(name)}: {message} (at t = 0.049 s)"
    assert code == 2 and err == f"fjmj run: error: {full}\n", err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "controller_error" and summary["message"] == full
    assert sorted(p.name for p in out.iterdir()) == ["figures", "run.mcap", "run.rrd",
                                                     "summary.json"]
    run = load(out / "run.mcap").result
    assert run.n_samples == FAIL_STEP and run.status == "controller_error"
    assert np.all(np.isfinite(run["u"][:-1])) and np.all(np.isnan(run["u"][-1]))


@pytest.mark.parametrize(("name", "message", "at"), [
    ("u_only", "__call__() must return (u, diagnostics), got ndarray", 0),
    ("complex_u", "controller: u must be 2 numbers (N·m), got complex values", 0),
    ("strings", "controller: u must be 2 numbers (N·m), got str values", 0),
    ("no_diag", "__call__()'s diagnostics lack 'e', which diagnostic_shapes() declares", 0),
    ("diag_shape", "__call__()'s diagnostics: 'e' must be real numbers of shape (2,), got "
                   "float64 of shape (1,)", 0),
])
def test_what_a_plugin_returns_is_checked(plug, capsys, name, message, at):
    out = plug / "out"
    code, err = _run(name, out, capsys)
    where = "" if message.startswith("controller:") else f"{WHERE.format(name)}: "
    assert code == 2 and err == f"fjmj run: error: {where}{message} (at t = {at} s)\n", err
    assert json.loads((out / "summary.json").read_text())["status"] == "controller_error"


def test_a_plugin_that_calls_os_exit_never_ends_the_console_script_with_0(plug):
    """The real console script (which ends with os._exit itself): exit 2, summary.json."""
    out = plug / "out"
    proc = subprocess.run([sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out",
                           str(out), "--controller", "evilplug:call_osexit", *SHORT],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": f"{plug}:{ROOT / 'src'}",
                               "MUJOCO_GL": "disable"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "called os._exit(0)" in proc.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "controller_error"


def test_os_exit_outside_a_plugin_is_the_real_one(tmp_path):
    """The wrapper only refuses inside a plug-in's method: elsewhere os._exit ends the process
    with its code (checked in a child process)."""
    code = ("import os, fjmj.controllers.guard as g; g._install(); "
            "assert os._exit is g._exit; os._exit(7)")
    proc = subprocess.run([sys.executable, "-c", code], timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert proc.returncode == 7


def test_a_keyboard_interrupt_outside_fjmj_run_is_a_real_ctrl_c(plug):
    """In library use (no `interrupts.handled`) a KeyboardInterrupt is the user's Ctrl-C: the
    run ends as interrupted, as it does for a built-in law."""
    scen = load_scenario(SCEN, plugin="evilplug:call_kbint", overrides=["run.duration=0.2"])
    res = scen.simulate()
    assert res.status == "interrupted" and res.n_samples == FAIL_STEP


def test_a_plugin_slower_than_its_budget_is_a_controller_timeout(plug, capsys):
    """run.controller_budget = 10 ms; the 50th call sleeps 50 ms: the interval timer ends it
    at 10 ms (the message says it had not returned), the status is controller_timeout and the
    exit 0 (3 with --strict), as for any other ending of a run."""
    out = plug / "out"
    code, err = _run("call_slow", out, capsys, "--set", "run.controller_budget=0.01",
                     "--strict")
    assert code == 3, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "controller_timeout" and summary["engine"] == "numpy"
    assert summary["message"] == ("the controller had not returned after 10 ms at "
                                  "t = 0.049 s, over its budget of 10 ms "
                                  "(run.controller_budget)")


def test_a_budget_outside_the_main_thread_times_calls_that_return(plug):
    """No interval timer in a thread: the 50 ms call returns and is then found too slow."""
    scen = load_scenario(SCEN, plugin="evilplug:call_slow",
                         overrides=["run.duration=0.2", "run.controller_budget=0.01"])
    box = {}
    worker = threading.Thread(target=lambda: box.setdefault("res", scen.simulate()))
    worker.start()
    worker.join(60)
    res = box["res"]
    assert res.status == "controller_timeout" and res.n_samples == FAIL_STEP
    took = float(res.message.split("took ")[1].split(" ms")[0])
    assert 50.0 <= took < 1000.0, res.message  # time.sleep(0.05) sleeps at least 50 ms


def test_a_budget_ends_a_call_that_never_returns(plug):
    scen = load_scenario(SCEN, plugin="evilplug:call_hang",
                         overrides=["run.duration=0.2", "run.controller_budget=0.05"])
    os.environ["FJMJ_TEST_MARKER"] = str(plug / "marker")
    try:
        start = time.monotonic()
        res = scen.simulate()
    finally:
        del os.environ["FJMJ_TEST_MARKER"]
    assert res.status == "controller_timeout" and "had not returned after 50 ms" in res.message
    assert time.monotonic() - start < 30.0
    assert signal.getsignal(signal.SIGALRM) is signal.SIG_DFL  # put back
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_a_generous_budget_changes_nothing(tmp_path):
    """A built-in law under a 1 s budget runs on the numpy path, with the bits of a numpy run
    without one."""
    plain = load_scenario(SCEN, overrides=["run.duration=0.2"]).simulate(engine="numpy")
    timed = load_scenario(SCEN, overrides=["run.duration=0.2", "run.controller_budget=1.0"])
    res = timed.simulate()
    assert res.status == "completed" and res.engine == "numpy"
    for key in ("x", "u", "y"):
        assert np.array_equal(res[key], plain[key])


def test_a_budget_with_the_compiled_engine_is_refused(tmp_path, capsys):
    code = cli.main(["run", str(SCEN), "--out", str(tmp_path / "o"), "--engine", "compiled",
                     "--set", "run.controller_budget=0.01", *SHORT])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "needs the numpy path" in err


def _hanging_run(plug: Path, name: str, signum: int) -> tuple[subprocess.Popen, Path]:
    out = plug / "out"
    marker = plug / "marker"
    env = {**os.environ, "PYTHONPATH": f"{plug}:{ROOT / 'src'}", "MUJOCO_GL": "disable",
           "FJMJ_TEST_MARKER": str(marker)}
    proc = subprocess.Popen([sys.executable, "-m", "fjmj.cli", "run", str(SCEN), "--out",
                             str(out), "--controller", f"evilplug:{name}", *SHORT],
                            env=env, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
        time.sleep(0.05)
    proc.send_signal(signum)  # noted: the loop would stop at its next step boundary
    time.sleep(0.5)
    assert proc.poll() is None  # ... which a hanging controller never reaches
    return proc, out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_second_signal_ends_a_plugin_that_never_returns(plug, signum):
    """The second signal raises inside the hanging call: the run is finished as interrupted
    at that step (summary.json, run.mcap), exit 128 + the first signal, within 5 s."""
    proc, out = _hanging_run(plug, "call_hang", signum)
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 5.0
    assert proc.returncode == 128 + signum, err
    summary = json.loads((out / "summary.json").read_text())
    name = signal.Signals(signum).name
    assert summary["status"] == "interrupted"
    assert summary["message"] == (f"interrupted by {name} at t = 0.049 s: the controller had "
                                  "not returned, and a second signal ended its call")
    assert (out / "run.mcap").exists() and not (out / "run.mcap.partial").exists()


def test_a_third_signal_ends_a_plugin_that_catches_everything(plug):
    """A plug-in that swallows even the second signal's exception: the third ends the process
    at once (exit 130, no summary.json, the partial MCAP left for recover)."""
    proc, out = _hanging_run(plug, "call_stubborn", signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 5.0
    assert proc.returncode == 130
    assert err.endswith("the controller still did not return: exiting now; run.mcap.partial "
                        "in the output folder keeps the finished blocks (fjmj recover)\n"), err
    assert not (out / "summary.json").exists() and (out / "run.mcap.partial").exists()


def test_diagnostic_limit_matches_the_memory_check():
    """MAX_DIAGNOSTIC_NUMBERS per step over a 1-hour run at 1 kHz would be 288 GB: the runner's
    own memory check refuses what the loader's duration check let through."""
    from fjmj import runner

    with pytest.raises(runner.ControllerError, match="over the 4 GiB"):
        runner._check_memory(3_600_000, 2, {"d": (guard.MAX_DIAGNOSTIC_NUMBERS,)})
    runner._check_memory(20_000, 2, {"d": (guard.MAX_DIAGNOSTIC_NUMBERS,)})  # 1.6 GB: allowed


@pytest.mark.parametrize(("controller", "message"), [
    ("os:getcwd", "controller 'os:getcwd': the factory raised TypeError: "),
    ("evilplug:badshape", "controller 'evilplug:badshape': diagnostic_shapes(): 'bad' must be "
                          "a tuple of whole numbers >= 0, got 'x'"),
    ("evilplug:units_raise", "controller 'evilplug:units_raise': diagnostic_units() raised "
                             "RuntimeError: boom\\nsecond line"),
])
def test_validate_builds_the_controller(plug, capsys, controller, message):
    """validate said "ok" for os:getcwd, never calling the factory (issue 22, item 14)."""
    code = cli.main(["validate", str(SCEN), "--controller", controller])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"fjmj validate: error: {message}") \
        and err.count("\n") == 1, err
    assert cli.main(["validate", str(SCEN), "--controller", "evilplug:call_raise"]) == 0


@pytest.mark.parametrize(("value", "message"), [
    ("0", "expected a number > 0, got 0"),
    ("1e10", "expected a number <= 3600, got 1e+10"),  # the interval timer takes no more
    ("'x'", "expected a number, got str 'x'"),
])
def test_a_bad_controller_budget_is_one_line(capsys, value, message):
    code = cli.main(["validate", str(SCEN), "--set", f"run.controller_budget={value}"])
    err = capsys.readouterr().err
    assert code == 2 and err == (f"fjmj validate: error: {SCEN}: run.controller_budget: "
                                 f"{message}\n"), err
