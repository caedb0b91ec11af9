"""Controllers from outside fjmj: --controller module:factory, entry points, bad plug-ins."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjmj import cli
from fjmj.dynamics import gravity_vector
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "external_controller"
SUITE_SCEN = ROOT / "scenarios" / "suite" / "paper_down.toml"
SHORT = ["--set", "run.duration=0.2", "--set", "record.outputs=[]", "--quiet"]

BAD = '''
import numpy as np

class _Shaped:
    def __init__(self, value):
        self.value = value
    def diagnostic_shapes(self):
        return {}
    def diagnostic_units(self):
        return {}
    def reset(self, t, y, ref, bounds):
        pass
    def __call__(self, t, y, ref, bounds, dt):
        return self.value, {}

def returns_none(params, model, gains):
    return None

def wrong_shape(params, model, gains):
    return _Shaped(np.zeros(params.n + 1))

def nan_u(params, model, gains):
    return _Shaped(np.full(params.n, np.nan))

def raises(params, model, gains):
    raise RuntimeError("boom")

not_callable = 3
'''


@pytest.fixture
def bad_plugins(tmp_path, monkeypatch):
    (tmp_path / "badplug.py").write_text(BAD)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_module_factory_path_runs_the_external_controller(tmp_path, monkeypatch):
    """The example's u is G(q_d) + kp (q_d - q) + kd (q̇_d - θ̇): recomputed from the recorded
    arrays it must agree to rounding (a few ulps of |u| ≲ 30 N·m: 1e-12 absolute)."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    out = tmp_path / "run"
    code = cli.main(["run", str(SUITE_SCEN), "--out", str(out), "--controller",
                     "fjmj_example:make", "--set", "controller.kp=40.0", *SHORT])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["controller"] == "fjmj_example:make"
    scen = load_scenario(SUITE_SCEN, plugin="fjmj_example:make",
                         overrides=["run.duration=0.2", "controller.kp=40.0"])
    assert scen.gains.kp == 40.0 and scen.gains.kd == 10.0
    res = scen.simulate()
    n = 2
    q_d, dq_d = res["ref"][:, 0], res["ref"][:, 1]
    expected = (gravity_vector(scen.params, q_d) + 40.0 * (q_d - res["y"][:, :n])
                + 10.0 * (dq_d - res["y"][:, 3 * n:]))
    np.testing.assert_allclose(res["u"], expected, rtol=0, atol=1e-12)


def test_entry_point_of_an_installed_package_is_a_controller_kind(tmp_path):
    """pip installs the example into a folder; a scenario then names it by controller.kind."""
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--target", str(target), str(EXAMPLE)],
                   check=True, capture_output=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target), "MUJOCO_GL": "disable"}
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "fjmj.cli", "run", str(SUITE_SCEN), "--out",
                           str(out), "--set", "controller.kind='example_pd'", *SHORT],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "example_pd" and summary["status"] == "completed"
    # Without the package on the path the kind is unknown: one line, exit 2.
    proc = subprocess.run([sys.executable, "-m", "fjmj.cli", "validate", str(SUITE_SCEN),
                           "--set", "controller.kind='example_pd'"], capture_output=True,
                          text=True, env={**os.environ, "MUJOCO_GL": "disable"}, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "controller.kind: expected one of" in proc.stderr


@pytest.mark.parametrize(("args", "message"), [
    (["--set", "controller.kind='lqr'"], "controller.kind: expected one of 'dsc_model'"),
    (["--controller", "no_such_module_xyz:make"],
     "--controller 'no_such_module_xyz:make': cannot import 'no_such_module_xyz'"),
    (["--controller", "badplug"], "expected package.module:factory"),
    (["--controller", "badplug:missing"], "'badplug' has no 'missing'"),
    (["--controller", "badplug:not_callable"], "expected a controller factory (a callable)"),
    (["--controller", "badplug:returns_none"],
     "the factory returned NoneType, which lacks the Controller protocol's reset"),
    (["--controller", "badplug:raises"], "the factory raised RuntimeError: boom"),
    (["--controller", "badplug:wrong_shape"], "controller: u must have shape (2,), got (3,)"),
])
def test_bad_controllers_exit_2_with_one_line(bad_plugins, tmp_path, capsys, args, message):
    code = cli.main(["run", str(SUITE_SCEN), "--out", str(tmp_path / "o"), *args, *SHORT])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and message in err


def test_non_finite_u_from_a_plugin_is_a_run_status(bad_plugins, tmp_path):
    out = tmp_path / "o"
    assert cli.main(["run", str(SUITE_SCEN), "--out", str(out), "--controller",
                     "badplug:nan_u", *SHORT]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and "non-finite control" in summary["message"]


def test_an_entry_point_installed_in_this_process_is_found_after_a_cached_lookup(
        tmp_path, monkeypatch):
    """`plugins.installed` keeps its result while no distribution changes; a package that
    appears on sys.path, an entry_points.txt edited in place and a package removed are each
    seen by the next lookup, exactly as `importlib.metadata.entry_points` sees them."""
    from importlib.metadata import entry_points

    from fjmj.controllers import plugins
    from fjmj.scenario import ScenarioError

    def fresh() -> dict:
        return {ep.name: ep.value
                for ep in entry_points(group=plugins.ENTRY_POINT_GROUP)}

    over = ["run.duration=0.01", "controller.kind='example_pd'"]
    with pytest.raises(ScenarioError, match=r"controller\.kind: expected one of"):
        load_scenario(SUITE_SCEN, overrides=over)  # not installed (and now cached)
    assert "example_pd" not in plugins.installed()

    monkeypatch.syspath_prepend(str(EXAMPLE))  # the module; the metadata comes next
    site = tmp_path / "site"
    info = site / "fjmj_example_controller-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fjmj-example-controller\n"
                                   "Version: 0.1.0\n")
    eps = info / "entry_points.txt"
    eps.write_text("[fjmj.controllers]\nexample_pd = fjmj_example:make\n")
    monkeypatch.syspath_prepend(str(site))
    assert {k: v.value for k, v in plugins.installed().items()} == fresh()
    assert plugins.installed()["example_pd"].value == "fjmj_example:make"
    assert load_scenario(SUITE_SCEN, overrides=over).controller_kind == "example_pd"

    # Edited in place (same folder, same file): the new name replaces the old one.
    eps.write_text("[fjmj.controllers]\nexample_pd_renamed = fjmj_example:make\n")
    found = plugins.installed()
    assert "example_pd_renamed" in found and "example_pd" not in found
    assert {k: v.value for k, v in found.items()} == fresh()

    # Removed: unknown again, with the loader's one-line error.
    import shutil

    shutil.rmtree(info)
    assert "example_pd_renamed" not in plugins.installed()
    with pytest.raises(ScenarioError, match=r"controller\.kind: expected one of"):
        load_scenario(SUITE_SCEN, overrides=["controller.kind='example_pd_renamed'"])


def test_installed_is_cached_while_nothing_changes(monkeypatch):
    """Two lookups with no distribution changed between them parse entry points once."""
    from fjmj.controllers import plugins

    calls = []
    real = plugins.entry_points
    monkeypatch.setattr(plugins, "entry_points", lambda **kw: calls.append(kw) or real(**kw))
    monkeypatch.setattr(plugins, "_installed_cache", None)
    first = plugins.installed()
    assert plugins.installed() == first and len(calls) == 1


WRITER = '''
import numpy as np


class _Writes:
    """Zero torque; at its 10th step it writes into the array named WHAT that it was given."""
    def __init__(self, n, what):
        self.n, self.what, self.calls = n, what, 0
    def diagnostic_shapes(self):
        return {}
    def diagnostic_units(self):
        return {}
    def reset(self, t, y, ref, bounds):
        pass
    def __call__(self, t, y, ref, bounds, dt):
        self.calls += 1
        if self.calls == 10:
            target = {"y": y, "ref": ref, "bounds": bounds.upper}[self.what]
            target[...] = 1e9
        return np.zeros(self.n), {}

def y(params, model, gains):
    return _Writes(params.n, "y")

def ref(params, model, gains):
    return _Writes(params.n, "ref")

def bounds(params, model, gains):
    return _Writes(params.n, "bounds")
'''


@pytest.mark.parametrize("what", ["y", "ref", "bounds"])
@pytest.mark.parametrize("delay", [0, 2])
def test_a_plugin_cannot_write_into_what_it_is_given(tmp_path, monkeypatch, what, delay):
    """The measured state, the reference and the bounds reach a controller as read-only views:
    writing into them raises instead of changing the recorded rows and metrics (issue 22); the
    run ends there as controller_error, at its 10th step (t = 9 ms, 10 rows), and every row
    it kept is below the 1e9 the plug-in tried to write."""
    (tmp_path / "writerplug.py").write_text(WRITER)
    monkeypatch.syspath_prepend(str(tmp_path))
    scen = load_scenario(SUITE_SCEN, plugin=f"writerplug:{what}",
                         overrides=["run.duration=0.05", f"run.measurement_delay={delay}"])
    res = scen.simulate()
    assert res.status == "controller_error" and res.n_samples == 10
    assert "read-only" in res.message and "(at t = 0.009 s)" in res.message
    for key in ("y", "ref", "upper"):
        assert np.nanmax(np.abs(res[key])) < 1e3
