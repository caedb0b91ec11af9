"""A fresh install works: the lock, the supported ranges, the version guard, versions recorded,
shipped scenarios by name, numba's cache on a second run, and a wheel used outside the
repository."""

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from fjmj import bench, cli, data, deps
from fjmj.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements-lock.txt"
INSTALLED = deps.installed  # the truth, before any test patches it


def _lock() -> dict[str, str]:
    return deps.read_lock(LOCK)


def _with(name: str, version: str | None):
    """A version lookup that reports `version` for `name` and the truth for the rest."""
    def version_of(dist: str) -> str | None:
        return version if dist == name else INSTALLED(dist)
    return version_of


# --- the lock --------------------------------------------------------------------------------

def test_lock_pins_every_package_with_hashes_and_no_index_lines():
    text = LOCK.read_text()
    blocks = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[2])
    pins = [b for b in blocks if re.match(r"^[A-Za-z0-9._-]+==", b)]
    assert len(pins) == len(_lock()) >= 60
    for block in pins:  # each pin carries at least one sha256 hash
        assert re.search(r"--hash=sha256:[0-9a-f]{64}", block), block.split()[0]
    assert not re.search(r"^\s*(-i|--index-url|--extra-index-url|--find-links|-f)\b", text,
                         re.M)
    assert "file://" not in text and "/opt/" not in text


def test_lock_pins_todays_releases_at_least():
    pins = _lock()
    for name, floor in (("mujoco", "4.2.0"), ("rerun-sdk", "0.47.0"), ("dm-control", "1.0.54")):
        assert Version(pins[name]) >= Version(floor), name


def test_the_lock_is_inside_every_supported_range():
    """pyproject.toml's ranges and the lock agree: a lock pin outside its range is a problem."""
    pins = _lock()
    assert deps.problems(extras=("ray",), version_of=pins.get) == []
    for req in deps.requirements():  # every requirement of fjmj (and its extras) is locked
        assert req.name.lower() in pins, req.name


def test_the_installed_versions_are_the_lock():
    """The venv `make` built is exactly the lock (the packages fjmj names)."""
    pins = _lock()
    for req in deps.requirements():
        assert deps.installed(req.name) == pins[req.name.lower()], req.name


def test_capped_packages_have_upper_bounds():
    caps = {r.name: r for r in deps.requirements()}
    for name in ("mujoco", "rerun-sdk", "dm-control", "numba"):
        assert any(s.operator == "<" for s in caps[name].specifier), name
    assert not Requirement("rerun-sdk").specifier  # (the parser itself)


# --- the version guard -----------------------------------------------------------------------

def test_a_package_outside_its_range_stops_every_verb_with_one_line(tmp_path, capsys,
                                                                    monkeypatch):
    monkeypatch.setattr(deps, "installed", _with("rerun-sdk", "0.30.0"))
    out = tmp_path / "run"
    assert cli.main(["run", "scenarios/paper_2link.toml", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) <= 300 + len("fjmj run: error: ") + 1
    assert err.startswith("fjmj run: error: rerun-sdk 0.30.0 is installed, fjmj supports "
                          ">=0.47.0,<0.48: `pip install 'rerun-sdk>=0.47.0,<0.48'`, or the "
                          "tested versions with `pip install --require-hashes -r "
                          "requirements-lock.txt` in fjmj's checkout")
    assert not out.exists()  # stopped before anything was touched
    for verb in (["check"], ["scenarios"], ["bench", "--out", str(tmp_path / "b")]):
        assert cli.main(verb) == 2
        assert "rerun-sdk 0.30.0 is installed" in capsys.readouterr().err


def test_a_missing_package_and_an_extra_are_named(capsys, monkeypatch):
    monkeypatch.setattr(deps, "installed", _with("numba", None))
    assert cli.main(["scenarios"]) == 2
    assert capsys.readouterr().err.startswith(
        "fjmj scenarios: error: numba is not installed (fjmj needs >=0.68.0,<0.69): "
        "`pip install 'numba>=0.68.0,<0.69'`")
    monkeypatch.setattr(deps, "installed", _with("ray", "1.0.0"))
    assert deps.problems() == []  # ray is an extra: checked only when asked for
    assert deps.problems(extras=("ray",)) == [
        ("ray 1.0.0 is installed, fjmj supports >=2.9,<3", "ray>=2.9,<3")]


def test_versions_are_read_without_importing_and_match_the_modules():
    import mujoco
    import numba
    import numpy as np
    import rerun

    got = deps.versions()
    assert list(got) == ["fjmj", "mujoco", "numpy", "numba", "rerun-sdk", "python"]
    assert (got["mujoco"], got["numpy"], got["numba"]) == \
        (mujoco.__version__, np.__version__, numba.__version__)
    assert got["rerun-sdk"] == rerun.__version__
    assert deps.describe(got).startswith(f"fjmj {got['fjmj']}, MuJoCo {got['mujoco']}, ")


# --- versions recorded, and the warning for another MuJoCo ------------------------------------

def test_run_records_versions_and_warns_about_an_earlier_run_of_another_mujoco(tmp_path,
                                                                               capsys):
    from fjmj.recording import load

    out = tmp_path / "run"
    out.mkdir()
    earlier = {"versions": {"fjmj": "0.1.0", "mujoco": "4.0.1"}}
    (out / "summary.json").write_text(json.dumps(earlier))
    assert cli.main(["run", "paper_2link", "--out", str(out), "--quiet",
                     "--set", "run.duration=0.2", "--set", "record.outputs=['mcap']"]) == 0
    err = capsys.readouterr().err
    assert (f"fjmj run: warning: the earlier run in {out} was made with MuJoCo 4.0.1, this is "
            f"MuJoCo {deps.installed('mujoco')}: MuJoCo's numerics change between releases"
            in err)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["versions"] == deps.versions()
    assert load(out / "run.mcap").metadata["fjmj.versions"] == deps.versions()
    capsys.readouterr()
    assert cli.main(["run", "paper_2link", "--out", str(out), "--quiet",
                     "--set", "run.duration=0.2", "--set", "record.outputs=['mcap']"]) == 0
    assert "warning" not in capsys.readouterr().err  # the same MuJoCo made the earlier run


def test_bench_and_sweep_rows_carry_the_versions():
    """bench and sweep rows are made by the same `make_row` (bench's have a scenario)."""
    from fjmj.sweep.executors import make_row
    from fjmj.sweep.spec import RunJob

    job = RunJob(index=0, variant=0, controller="c", values={}, run_seed=0, text="",
                 file="f", overrides=(), table=None, plugin=None)
    benched = make_row(dataclasses.replace(job, scenario="s"), status="completed", message="")
    swept = make_row(job, status="completed", message="")
    assert (benched["scenario"], benched["episode"]) == ("s", 0) and "scenario" not in swept
    for got in (benched, swept):
        assert {k: v for k, v in got.items() if k.endswith("_version")} == {
            "fjmj_version": deps.versions()["fjmj"], "mujoco_version": deps.installed("mujoco"),
            "numpy_version": deps.installed("numpy"), "numba_version": deps.installed("numba"),
            "rerun_sdk_version": deps.installed("rerun-sdk"),
            "python_version": deps.versions()["python"]}


def test_compare_with_counts_differing_rows_and_names_another_mujoco(tmp_path):
    ours = deps.installed("mujoco")
    rows = [{"scenario": "a", "controller": "p", "rms": 1.0, "wall_time": 3.0,
             "mujoco_version": ours},
            {"scenario": "b", "controller": "p", "rms": 2.0, "wall_time": 3.0,
             "mujoco_version": ours}]
    old = [dict(rows[0], wall_time=9.0, mujoco_version="4.0.1"),
           dict(rows[1], rms=2.0 * (1 + 1e-9), mujoco_version="4.0.1")]
    path = tmp_path / "results.json"
    path.write_text(json.dumps(old))
    notes = bench.compare_with(path, rows)
    assert notes[0].startswith(f"{path} was made with MuJoCo 4.0.1, this is MuJoCo ")
    assert notes[1] == f"1 of 2 rows differ from {path}, by up to 1e-09 relative (rms of b × p)"
    path.write_text(json.dumps(rows))
    assert bench.compare_with(path, rows) == []  # wall time and versions never count


# --- shipped scenarios -----------------------------------------------------------------------

def test_the_checkouts_scenarios_are_the_package_data():
    assert (ROOT / "scenarios").resolve() == data.SCENARIOS.resolve()
    assert (ROOT / "models").resolve() == data.MODELS.resolve()
    assert sorted(p.name for p in data.SUITE.glob("*.toml")) == \
        sorted(p.name for p in (ROOT / "scenarios" / "suite").glob("*.toml"))
    assert len(list(data.SUITE.glob("*.toml"))) == 20


def test_shipped_scenarios_by_name(capsys):
    assert load_scenario("paper_2link").text == \
        load_scenario(ROOT / "scenarios" / "paper_2link.toml").text
    assert data.find("suite/arm3") == data.find("arm3") == data.find("arm3.toml") == \
        data.SUITE / "arm3.toml"
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper_2lnk")
    assert str(err.value) == ("paper_2lnk: no such file, and no shipped scenario of that name "
                              "(`fjmj scenarios` lists them)")
    assert cli.main(["scenarios"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in listed] == list(data.shipped())
    assert listed[0].split(None, 1)[1].startswith("The paper's Section 4 simulation")
    assert cli.main(["validate", "suite/saturation"]) == 0


def test_bench_without_suite_uses_the_shipped_one():
    assert bench.suite_files(None) == sorted(data.SUITE.glob("*.toml"))
    assert bench.suite_label(None) == bench.suite_label(data.SUITE) == "scenarios/suite"


# --- numba's cache ---------------------------------------------------------------------------

def _run_timings(tmp_path: Path, name: str) -> dict:
    out = tmp_path / name
    subprocess.run([sys.executable, "-m", "fjmj.cli", "run", "paper_2link", "--out", str(out),
                    "--quiet", "--set", "run.duration=0.1", "--set", "record.outputs=[]"],
                   check=True, capture_output=True, cwd=tmp_path,
                   env={**os.environ, "MUJOCO_GL": "disable"})
    return json.loads((out / "summary.json").read_text())["timings"]


def test_a_second_run_loads_the_compiled_loop_from_the_cache(tmp_path):
    first = _run_timings(tmp_path, "first")
    second = _run_timings(tmp_path, "second")
    assert first["compile_source"] in ("compiled", "cache")
    assert second["compile_source"] == "cache"


def test_the_numpy_path_says_no_compiled_loop(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "paper_2link", "--out", str(out), "--quiet", "--engine", "numpy",
                     "--set", "run.duration=0.05", "--set", "record.outputs=[]"]) == 0
    assert json.loads((out / "summary.json").read_text())["timings"]["compile_source"] is None


# --- the wheel, outside the repository -------------------------------------------------------

def _uv() -> str:
    from uv import find_uv_bin

    return find_uv_bin()


def test_the_wheel_works_outside_the_repository(tmp_path):
    """Build the wheel, install it (not editable) with the lock into a new venv, and use it
    from a folder outside the checkout: a run by name, the default suite, a Gymnasium id."""
    wheels, venv, away = tmp_path / "wheels", tmp_path / "venv", tmp_path / "away"
    away.mkdir()
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "--wheel-dir", str(wheels), str(ROOT)],
                   check=True, capture_output=True, cwd=tmp_path)
    wheel = next(wheels.glob("fjmj-*.whl"))
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    for args in (["--require-hashes", "-r", str(LOCK)], ["--no-deps", str(wheel)]):
        subprocess.run([_uv(), "pip", "install", "--quiet", "--python", str(python), *args],
                       check=True, capture_output=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = "disable"

    def run(*cmd: str) -> str:
        proc = subprocess.run(cmd, cwd=away, env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stdout

    where = run(str(python), "-c", "import fjmj.data; print(fjmj.data.ROOT)")
    assert where.strip().startswith(str(venv)) and "site-packages" in where
    fjmj = str(venv / "bin" / "fjmj")
    # The numpy engine: no numba compile for the paper law in this new venv (the bench below
    # compiles pd_gravity's loop there, so the compiled path is exercised too).
    run(fjmj, "run", "paper_2link", "--out", "r", "--quiet", "--set", "run.duration=2",
        "--engine", "numpy")
    assert sorted(p.name for p in (away / "r").iterdir()) == \
        ["figures", "run.mcap", "run.rrd", "summary.json"]
    run(fjmj, "bench", "--controllers", "pd_gravity", "--out", "b", "--quiet", "--episodes", "1")
    rows = json.loads((away / "b" / "results.json").read_text())
    assert sorted(r["scenario"] for r in rows) == sorted(p.stem for p in data.SUITE.glob("*.toml"))
    assert "Suite: `scenarios/suite`" in (away / "b" / "leaderboard.md").read_text()
    got = run(str(python), "-c", "import gymnasium, fjmj.envs; "
              "env = gymnasium.make('fjmj/Paper2Link-v0'); obs, _ = env.reset(seed=0); "
              "print(sorted(obs))")
    assert got.strip() == "['margin', 'ref', 'time', 'y']"
