"""fjmj sweep: seeded rows independent of executor and jobs, resume, killed workers, bad input."""

import argparse
import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from fjmj.errors import UserError
from fjmj.sweep import KILL_ENV, add_arguments, cmd_sweep, make_spec, stats
from fjmj.sweep import spec as sweep_spec
from fjmj.sweep.executors import make_row, run_one

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = str(ROOT / "scenarios" / "paper_2link.toml")
SHORT = ["--set", "run.duration=0.3", "--set", "record.outputs=[]"]
SWEEP = [SCENARIO, *SHORT, "--sample", "reference.amplitude=uniform(0.1,0.5)",
         "--grid", "controller.H=2,3", "--runs", "2", "--quiet"]  # 2 points × 2 repeats
VOLATILE = stats.VOLATILE


def _parse(argv):
    parser = argparse.ArgumentParser(prog="fjmj sweep")
    add_arguments(parser)
    return parser.parse_args(argv)


def sweep(argv, capsys=None, *, on_row=None):
    """(exit code, stderr) as `fjmj sweep ARGV` gives them (UserError -> 2, like cli.main)."""
    try:
        code = cmd_sweep(_parse(argv), on_row=on_row)
        err = ""
    except UserError as exc:
        code, err = 2, str(exc)
    if capsys is not None:
        err = err or capsys.readouterr().err
    return code, err


def _stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def _journal(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


def _rows(out: Path) -> list[dict]:
    """results.parquet as a list of dicts (python values, None for nulls)."""
    return pq.read_table(out / "results.parquet").to_pylist()


def _csv_without_volatile(out: Path) -> str:
    table = list(csv.reader(io.StringIO((out / "results.csv").read_text())))
    keep = [i for i, name in enumerate(table[0]) if name not in VOLATILE]
    return "\n".join(",".join(r[i] for i in keep) for r in table)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep run once in this process (jobs=1): its folder."""
    out = tmp_path_factory.mktemp("ref")
    assert sweep([*SWEEP, "--out", str(out)])[0] == 0
    return out


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray with 2 CPUs for the module (the executor joins it)."""
    import logging

    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             log_to_driver=False)
    yield ray
    ray.shutdown()


def test_rows_do_not_depend_on_executor_jobs_or_a_killed_ray_worker(reference, tmp_path,
                                                                    ray_cluster, monkeypatch):
    ref = _rows(reference)
    assert [r["run"] for r in ref] == [0, 1, 2, 3]
    assert [r["controller.H"] for r in ref] == [2, 2, 3, 3]
    assert all(r["status"] == "completed" and r["steps"] == 300 and r["controller"] == "paper"
               for r in ref)
    amplitudes = [r["reference.amplitude"] for r in ref]
    children = np.random.SeedSequence(0).spawn(4)
    assert amplitudes == [np.random.default_rng(c).uniform(0.1, 0.5) for c in children]
    assert [r["run.seed"] for r in ref] == [int(c.generate_state(1)[0]) for c in children]
    assert _stable(ref) == _stable([{k: v for k, v in r.items() if k != "fingerprint"}
                                    for r in _journal(reference)])
    assert sweep([*SWEEP, "--jobs", "2", "--out", str(tmp_path / "two")])[0] == 0
    monkeypatch.setenv(KILL_ENV, f"2:{tmp_path / 'ray_marker'}")  # Ray reruns the task
    assert sweep([*SWEEP, "--executor", "ray", "--jobs", "2", "--out",
                  str(tmp_path / "ray")])[0] == 0
    assert (tmp_path / "ray_marker").exists()
    assert _stable(_rows(tmp_path / "two")) == _stable(ref)  # floats compared with ==
    assert _stable(_rows(tmp_path / "ray")) == _stable(ref)
    text = (reference / "sweep.md").read_text()
    assert "| completed | 4/4 | 1.000 | [0.510, 1.000] |" in text
    assert "[png](plots/rms_z1_after_settle.png)" in text
    assert (reference / "plots" / "rms_z1_after_settle.png").stat().st_size > 1000


def test_same_seed_same_csv_bytes_other_seed_other_samples(reference, tmp_path):
    assert sweep([*SWEEP, "--out", str(tmp_path / "again")])[0] == 0
    assert _csv_without_volatile(tmp_path / "again") == _csv_without_volatile(reference)
    assert sweep([*SWEEP, "--seed", "1", "--out", str(tmp_path / "other")])[0] == 0
    a = [r["reference.amplitude"] for r in _rows(reference)]
    b = [r["reference.amplitude"] for r in _rows(tmp_path / "other")]
    assert all(x != y for x, y in zip(a, b, strict=True))
    assert all(0.1 <= x <= 0.5 for x in b)


def test_interrupt_then_resume_equals_an_uninterrupted_sweep(reference, tmp_path, capsys):
    out = tmp_path / "cut"
    seen = []

    def stop_after_three(row):
        seen.append(row["run"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    code, err = sweep([*SWEEP, "--jobs", "2", "--out", str(out)], capsys,
                      on_row=stop_after_three)
    assert code == 130
    assert err.count("\n") == 1 and "interrupted: 3 of 4 runs done" in err
    assert err.rstrip().endswith(f"--out {out} --resume")
    assert len(_journal(out)) == 3 and len(_rows(out)) == 3
    assert "**Partial**" in (out / "sweep.md").read_text()
    resumed = []
    assert sweep([*SWEEP, "--out", str(out), "--resume"], on_row=resumed.append)[0] == 0
    assert len(resumed) == 1 and resumed[0]["run"] not in seen
    assert _stable(_rows(out)) == _stable(_rows(reference))
    assert "**Partial**" not in (out / "sweep.md").read_text()

    # a journal cut mid-line (a kill while writing): the torn row is run again
    torn = tmp_path / "torn"
    torn.mkdir()
    lines = (reference / "results.jsonl").read_text().splitlines()
    (torn / "results.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    assert sweep([*SWEEP, "--out", str(torn), "--resume"])[0] == 0
    assert _stable(_rows(torn)) == _stable(_rows(reference))
    assert len(_journal(torn)) == 4

    # another sweep's journal is refused, and left alone
    before = (out / "results.jsonl").read_text()
    code, err = sweep([*SWEEP, "--seed", "1", "--out", str(out), "--resume"])
    assert code == 2 and "\n" not in err
    assert f"--resume: {out / 'results.jsonl'} belongs to another sweep" in err
    assert (out / "results.jsonl").read_text() == before


def test_a_killed_worker_is_retried_and_a_run_that_always_kills_it_fails(reference, tmp_path,
                                                                         monkeypatch):
    marker = tmp_path / "marker"
    monkeypatch.setenv(KILL_ENV, f"1:{marker},2:")  # run 1 dies once, run 2 on every attempt
    out = tmp_path / "killed"
    assert sweep([*SWEEP, "--jobs", "2", "--out", str(out)])[0] == 0
    assert marker.exists()
    rows, ref = _stable(_rows(out)), _stable(_rows(reference))
    assert [rows[i] for i in (0, 1, 3)] == [ref[i] for i in (0, 1, 3)]
    assert rows[2]["status"] == "failed"
    assert rows[2]["message"].startswith("the worker running it died 3 times (BrokenProcessPool")
    assert rows[2]["reference.amplitude"] == ref[2]["reference.amplitude"]
    assert rows[2]["rms_z1_all"] is None
    text = (out / "sweep.md").read_text()
    assert "| failed | 1/4 | 0.250 |" in text and "| not completed | 1/4 | 0.250 |" in text


@pytest.mark.parametrize(("extra", "message"), [
    (["--sample", "reference.amplitud=uniform(0.1,0.5)"],
     "reference.amplitud: expected one of the keys of kind 'sine'"),
    (["--sample", "reference.amplitude=uniform(1)"],
     "--sample 'reference.amplitude=uniform(1)': uniform takes two numbers (uniform(lo,hi), "
     "normal(mu,sigma) or scale(lo,hi)), got 'uniform(1)'"),
    (["--sample", "reference.amplitude=gauss(0,1)"],
     "--sample 'reference.amplitude=gauss(0,1)': expected uniform(lo,hi), normal(mu,sigma) or "
     "scale(lo,hi), got 'gauss(0,1)'"),
    (["--sample", "reference.amplitude=normal(0,-1)"],
     "--sample 'reference.amplitude=normal(0,-1)': normal(mu,sigma) needs sigma >= 0, got "
     "'normal(0,-1)'"),
    (["--sample", "reference.amplitude=uniform(-1e308,1e308)"],
     "--sample 'reference.amplitude=uniform(-1e308,1e308)': uniform(lo,hi) needs hi - lo to "
     "be a finite number (at most 1.79769e+308), got 'uniform(-1e308,1e308)'"),
    # the centre checked before any run is 1.35e308 (it was a + b = inf: "expected finite")
    (["--sample", "robot.stiffness=uniform(1e308,1.7e308)"],
     "robot.stiffness, robot.rotor_inertia: expected a spring mode ω² ≈ K/J within float64's "
     "range, got K/J up to 1.35e+308 1/s²"),
    (["--sample", "controller.nosuch=scale(0.9,1.1)"],
     "--sample 'controller.nosuch=scale(0.9,1.1)': controller.nosuch has no value in "),
    (["--grid", "controller.H=2,0.5"], "controller.H: expected a number > 1, got 0.5"),
    (["--grid", "controller.H=2", "--runs", "-1"], "--runs: expected a whole number >= 1, got -1"),
    (["--grid", "controller.H=2", "--runs", "0"], "--runs: expected a whole number >= 1, got 0"),
    (["--grid", "controller.H=2,3", "--runs", "99999999999999999999"],
     "--runs: a sweep runs at most 1000000 runs; this one would run 199999999999999999998 "
     "(grid points × runs × controllers)"),
    (["--grid", "controller.H=2", "--jobs", "0"], "--jobs: expected a whole number >= 1, got 0"),
    ([], "nothing to sweep: give --grid KEY=v1,v2,... or --sample KEY=DIST"),
    (["--grid", "controller.H=2", "--grid", "controller.H=3"],
     "controller.H: swept twice (one --grid or --sample per key)"),
    (["--grid", "run.duration=0.2,0.4", "--grid", "run={duration=0.3}"],
     "run.duration: swept inside run, which is swept too (the one set last would hide the "
     "other); sweep one of them"),
    (["--sample", "robot.stiffness=scale(0.9,1.1)", "--grid", "robot={preset='paper_2link'}"],
     "robot.stiffness: swept inside robot, which is swept too"),
    (["--grid", "controller.H=2", "--controllers", "nosuch"],
     "--controllers: unknown controller 'nosuch'"),
    (["--grid", "controller.H=2", "--executor", "dask"],
     "--executor: expected one of local, ray, got 'dask'"),
    (["--grid", "controller.H=2", "--address", "127.0.0.1:1"],
     "--address: only with --executor ray"),
    (["--grid", "controller.H=2", "--executor", "ray", "--address", "127.0.0.1:1"],
     "--address 127.0.0.1:1: nothing answers at 127.0.0.1:1 (Connection refused); start a "
     "cluster with `ray start --head`, or leave out --address for a local one"),
])
def test_bad_input_is_one_line_exit_2_before_anything_runs(extra, message, tmp_path):
    out = tmp_path / "out"
    start = time.perf_counter()
    code, err = sweep([SCENARIO, *SHORT, *extra, "--quiet", "--out", str(out)])
    assert time.perf_counter() - start < 5
    assert code == 2 and "\n" not in err and message in err
    assert not out.exists()


def test_wilson_interval_by_hand():
    # 3 of 10, z = 1.96: p = 0.3, z² = 3.8416, 1 + z²/n = 1.38416,
    # centre = (0.3 + 0.19208) / 1.38416 = 0.355508, half = (1.96 / 1.38416) ·
    # sqrt(0.3 · 0.7 / 10 + 3.8416 / 400) = 1.416021 · 0.174940 = 0.247719
    lo, hi = stats.wilson(3, 10, z=1.96)
    assert lo == pytest.approx(0.355508 - 0.247719, abs=2e-6)
    assert hi == pytest.approx(0.355508 + 0.247719, abs=2e-6)
    assert (round(lo, 4), round(hi, 4)) == (0.1078, 0.6032)  # the textbook value
    lo, hi = stats.wilson(0, 10, z=1.96)  # k = 0: [0, z² / (n + z²)]
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(3.8416 / 13.8416)
    assert stats.wilson(0, 0) is None
    assert stats.wilson(5, 5)[1] == 1.0


def test_per_joint_scale_draws_each_element_and_the_run_seed_rule():
    custom = ['robot.preset="custom"', "robot.mass=[1.0,1.0]", "robot.length=[1.0,1.0]",
              "robot.stiffness=[100.0,200.0]", "robot.rotor_inertia=[1.0,1.0]",
              "robot.rotor_damping=[0.1,0.1]", "run.duration=0.3", "record.outputs=[]"]
    spec = make_spec(SCENARIO, sample=["robot.stiffness=scale(0.8,1.2)"], runs=3, seed=7,
                     sets=custom)
    text = Path(SCENARIO).read_text()
    jobs = sweep_spec.plan(spec, text, None)
    rng = np.random.default_rng(np.random.SeedSequence(7).spawn(3)[1])
    expected = (np.array([100.0, 200.0]) * rng.uniform(0.8, 1.2, size=2)).tolist()
    assert jobs[1].values["robot.stiffness"] == expected
    assert f"robot.stiffness={sweep_spec.toml_text(expected)}" in jobs[1].overrides
    row = make_row(jobs[1], status="completed", message="")
    assert row["robot.stiffness[0]"] == expected[0] and row["robot.stiffness[1]"] == expected[1]
    assert jobs[1].run_seed is not None and jobs[1].overrides[-1].startswith("run.seed=")
    done = run_one(jobs[1], hooks=False)
    assert done["status"] == "completed" and done["run.seed"] == jobs[1].run_seed
    # run.seed set by the user: the sweep leaves it alone
    fixed = make_spec(SCENARIO, grid=["controller.H=2,3"], sets=[*custom, "run.seed=5"])
    assert [(j.run_seed, j.overrides) for j in sweep_spec.plan(fixed, text, None)] == [
        (None, (*custom, "run.seed=5", f"controller.H={h}")) for h in (2, 3)]
    # a drawn variant the loader rejects is an "invalid" row, not a crash
    bad = sweep_spec.RunJob(index=0, variant=0, controller="paper", table=None, plugin=None,
                            file=SCENARIO, text=text, overrides=("plant.timestep=0.5",))
    row = run_one(bad, hooks=False)
    assert row["status"] == "invalid" and "plant.timestep" in row["message"]
    assert math.isnan(stats.summarize([None, row["rms_z1_all"]]).mean or math.nan)


def test_grid_values_split_at_top_level_commas():
    g = sweep_spec.parse_grid("robot.stiffness=[100, 100],[200.5, 1e3], 'a,b'")
    assert g.texts == ("[100, 100]", "[200.5, 1e3]", "'a,b'")
    assert g.values == ([100, 100], [200.5, 1000.0], "a,b")
    for value in (0.1, 1e-7, -0.0, 1e300, [0.25, [1.5, 2]], 3, True, "x"):
        assert sweep_spec.parse_toml_value(sweep_spec.toml_text(value)) == value


def test_histograms_of_constant_and_nearly_constant_metrics(tmp_path):
    near = 4.757009771062854
    rows = [{"controller": c, "steps": 300, "min_margin_x2": near + k * 8.9e-16,
             "rms_z1_all": None} for k in range(4) for c in ("a", "b")]
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "stale.png").write_bytes(b"")
    written = stats.histograms(rows, tmp_path / "plots")
    assert sorted(written) == ["min_margin_x2", "steps"]  # no values: no figure
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["min_margin_x2.png",
                                                                     "steps.png"]


def test_scale_on_a_preset_parameter_starts_from_the_preset_value():
    """robot.stiffness is not in paper_2link.toml (the preset supplies it): scale() multiplies
    the preset's K = (100, 100) N·m/rad."""
    import tomllib

    from fjmj.sweep.spec import base_value

    path = Path(__file__).resolve().parent.parent / "scenarios" / "paper_2link.toml"
    data = tomllib.loads(path.read_text())
    spec = make_spec(str(path), grid=[], sample=["robot.stiffness=scale(0.8,1.2)"], runs=2,
                     seed=0, sets=[], controllers=None)
    assert base_value(spec, data, "robot.stiffness") == [100.0, 100.0]
    assert base_value(spec, data, "reference.amplitude") == 0.5


@pytest.fixture
def not_ray():
    """Two listeners that are not Ray: one that never says a word, one HTTP/1 server."""
    import socket
    import subprocess
    import sys

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen()
    http = subprocess.Popen([sys.executable, "-m", "http.server", "0", "--bind", "127.0.0.1"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = http.stdout.readline()  # "Serving HTTP on 127.0.0.1 port N (...)"
    try:
        yield {"silent": silent.getsockname()[1], "http": int(line.split(" port ")[1].split()[0])}
    finally:
        http.kill()
        http.wait()
        silent.close()


@pytest.mark.parametrize("verb", ["sweep", "bench"])
@pytest.mark.parametrize("listener", ["silent", "http"])
def test_a_ray_address_where_something_else_listens_is_refused_before_out(
        not_ray, tmp_path, capsys, verb, listener):
    """ray.init waited more than 120 s on such a port (issue 22, item 9); now one line and
    exit 2 within the probe's 2 s timeout (plus start-up), before --out is touched."""
    from fjmj import cli

    port = not_ray[listener]
    out = tmp_path / "out"
    args = ["sweep", SCENARIO, "--grid", "controller.H=2,3", *SHORT] if verb == "sweep" \
        else ["bench", "--episodes", "1"]
    start = time.perf_counter()
    code = cli.main([*args, "--executor", "ray", "--address", f"127.0.0.1:{port}", "--out",
                     str(out), "--quiet"])
    err = capsys.readouterr().err
    assert time.perf_counter() - start < 10.0
    assert code == 2 and err == (f"fjmj {verb}: error: --address 127.0.0.1:{port}: "
                                 f"127.0.0.1:{port} answers, but not as a Ray cluster (no gRPC "
                                 "there); give the head node's GCS port (ray start prints it, "
                                 "6379 by default) or its ray:// client port\n"), err
    assert not out.exists()


def test_a_ray_client_address_without_the_client_is_refused(tmp_path, capsys):
    from ray._private.utils import get_ray_client_dependency_error

    if get_ray_client_dependency_error() is None:
        pytest.skip("ray[client] is installed here")
    out = tmp_path / "out"
    code, err = sweep([SCENARIO, *SHORT, "--grid", "controller.H=2,3", "--executor", "ray",
                       "--address", "ray://127.0.0.1:1", "--quiet", "--out", str(out)])
    assert code == 2 and err == ("--address ray://127.0.0.1:1: a ray:// address needs the Ray "
                                 "client (`pip install 'ray[client]'`); or give the cluster's "
                                 "GCS address HOST:PORT"), err
    assert not out.exists()


def _edited(row: dict, change) -> dict:
    row = dict(row)
    change(row)
    return row


@pytest.mark.parametrize(("edit", "why"), [
    (lambda r: r.pop("status"), "'status' must be a string"),
    (lambda r: r.update(steps="many"), "'steps' must be a whole number >= 0"),
    (lambda r: r.update(steps=True), "'steps' must be a whole number >= 0"),
    (lambda r: r.pop("rms_z1_after_settle"), "no 'rms_z1_after_settle'"),
    (lambda r: r.update(rms_z1_after_settle="0.1"),
     "'rms_z1_after_settle' must be a number or null"),
    (lambda r: r.update(run=999), "run 999 is not one of the plan's runs"),
])
def test_a_hand_edited_journal_is_refused_on_resume(reference, tmp_path, edit, why):
    """A row edited by hand (issue 22, item 12: a traceback, or run 999 counted as done)."""
    out = tmp_path / "edited"
    out.mkdir()
    rows = _journal(reference)
    rows[1] = _edited(rows[1], edit)
    journal = out / "results.jsonl"
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows[:3]))
    before = journal.read_bytes()
    code, err = sweep([*SWEEP, "--out", str(out), "--resume"])
    assert code == 2 and err == (f"--resume: {journal}: line 2 is not a whole sweep row "
                                 f"({why}); leave out --resume to start over"), err
    assert journal.read_bytes() == before


@pytest.mark.parametrize(("run", "kind"), [(-5, "negative"), (1e23, "float"), (True, "bool")])
def test_a_journal_row_with_a_bad_run_index_is_refused(reference, tmp_path, run, kind):
    out = tmp_path / kind
    out.mkdir()
    rows = _journal(reference)
    rows[0] = dict(rows[0], run=run)
    journal = out / "results.jsonl"
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows))
    code, err = sweep([*SWEEP, "--out", str(out), "--resume"])
    assert code == 2 and err == f"--resume: {journal}: line 1 is not a sweep row", err


def test_an_unreadable_journal_is_refused_on_resume(tmp_path):
    out = tmp_path / "bytes"
    out.mkdir()
    (out / "results.jsonl").write_bytes(b'{"run": 0, "fingerprint": "\xff\xfe"}\n')
    code, err = sweep([*SWEEP, "--out", str(out), "--resume"])
    assert code == 2 and err == (f"--resume: {out / 'results.jsonl'}: not UTF-8 text (byte "
                                 "27); leave out --resume to start over"), err
    folder = tmp_path / "folder"
    (folder / "results.jsonl").mkdir(parents=True)
    code, err = sweep([*SWEEP, "--out", str(folder), "--resume"])
    assert code == 2 and err.startswith(f"--out {folder}: holds 'results.jsonl', which fjmj "
                                        "sweep does not write"), err  # the folder's check


def _holding(pattern: str) -> list[int]:
    """Processes with a file open under a folder matching the glob `pattern`."""
    import glob
    import os

    folders = [f.rstrip("/") + "/" for f in glob.glob(pattern)]
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            links = [os.readlink(f"/proc/{entry}/fd/{fd}")
                     for fd in os.listdir(f"/proc/{entry}/fd")]
        except OSError:
            continue
        if any(link.startswith(f) for link in links for f in folders):
            out.append(int(entry))
    return out


def test_a_killed_ray_sweep_leaves_no_ray_process(tmp_path):
    """SIGKILL of a sweep on a local Ray cluster: Ray's agents lived on for minutes (issue 22,
    item 11); the reaper the sweep forked kills what holds the cluster's session folder open
    within 5 s."""
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "fjmj.cli", "sweep", SCENARIO, "--sample",
                             "robot.stiffness=scale(0.9,1.1)", "--runs", "40", "--executor",
                             "ray", "--jobs", "2", "--quiet", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "MUJOCO_GL": "disable",
                                 "PYTHONPATH": str(ROOT / "src")})
    journal = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while not (journal.exists() and journal.read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    pattern = f"/tmp/ray/session_*_{proc.pid}"
    assert len(_holding(pattern)) >= 3  # the driver, the raylet, the GCS, the agents, ...
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 5
    while _holding(pattern):
        assert time.monotonic() < deadline, f"left running: {_holding(pattern)}"
        time.sleep(0.2)


@pytest.mark.parametrize("how", ["refused", "silent"])
def test_a_ray_cluster_that_will_not_join_is_refused_before_out(tmp_path, monkeypatch, how):
    """Past the gRPC probe, ray.init itself: an authentication failure or a version mismatch
    raised out of it and exited 1 after --out was cleared (issue 22, item 9); one that never
    returns held the sweep for minutes. Both are one line, exit 2, before --out (ray.init
    stood in for here: a real cluster that refuses needs a second machine)."""
    import ray

    from fjmj.sweep import executors

    def init(**kwargs):
        if how == "refused":
            raise ConnectionError("Authentication failed: bad token\nmore detail")
        time.sleep(30)

    monkeypatch.setattr(executors, "check_address", lambda address: None)
    monkeypatch.setattr(executors, "RAY_JOIN_TIMEOUT", 0.5)
    monkeypatch.setattr(ray, "init", init)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    out = tmp_path / "out"
    code, err = sweep([SCENARIO, *SHORT, "--grid", "controller.H=2,3", "--executor", "ray",
                       "--address", "10.0.0.1:6379", "--quiet", "--out", str(out)])
    expected = ("--address 10.0.0.1:6379: Ray could not join it (ConnectionError: "
                "Authentication failed: bad token)") if how == "refused" else \
        "--address 10.0.0.1:6379: no Ray cluster answered within 0.5 s"
    assert code == 2 and err == expected, err
    assert not out.exists()


def test_a_signal_while_the_tables_are_written_says_how_to_write_them(tmp_path, capsys,
                                                                       monkeypatch):
    """SIGTERM after the last run, while sweep.md and the plots are written (issue 22, item
    3): exit 143, one line saying that --resume writes them; the journal holds every run."""
    import signal

    from fjmj import cli, interrupts
    from fjmj.sweep import stats as sweep_stats

    def cut(*args, **kwargs):
        raise interrupts.Signalled(signal.SIGTERM)

    monkeypatch.setattr(sweep_stats, "write_outputs", cut)
    out = tmp_path / "out"
    code = cli.main(["sweep", SCENARIO, *SHORT, "--grid", "controller.H=2,3", "--quiet",
                     "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 143 and err == ("fjmj sweep: interrupted by SIGTERM; the same command with "
                                   "--resume goes on from its journal and writes its "
                                   "tables\n"), err
    assert len(_journal(out)) == 2
    monkeypatch.undo()
    assert cli.main(["sweep", SCENARIO, *SHORT, "--grid", "controller.H=2,3", "--quiet",
                     "--out", str(out), "--resume"]) == 0
    assert (out / "sweep.md").exists()
