"""Strict scenario loader: the paper scenario, one-line errors naming file and key, overrides."""

from pathlib import Path

import numpy as np
import pytest

from fjmj import cli
from fjmj.scenario import CHECKED_MODELS, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"


def test_paper_scenario_is_section_4():
    s = load_scenario(SCEN)
    assert s.params.n == 2 and s.params.zero_angle == "down"
    np.testing.assert_array_equal(s.gains.k, [[2.5, 2.5], [4.5, 4.5], [0.1, 0.15], [5, 25]])
    np.testing.assert_array_equal(s.gains.r, np.full((4, 2), 0.001))
    np.testing.assert_array_equal(s.gains.l, np.full((4, 2), 0.001))
    np.testing.assert_array_equal(s.gains.omega, [[1e-3] * 2, [1.5e-3] * 2, [1e-4] * 2])
    assert s.gains.lam == 0.8 and s.gains.observer.kind == "paper"
    np.testing.assert_array_equal(s.constraints.evaluate(0).lower, np.full((4, 2), 5.0))
    np.testing.assert_array_equal(s.reference.derivatives(np.pi / 2)[0], [0.5, 0.5])
    np.testing.assert_array_equal(s.disturbance().value(1.0), [1.5, 1.5])
    np.testing.assert_array_equal(s.x0(), np.zeros(8))
    assert load_scenario(ROOT / "scenarios" / "paper_2link_horizontal.toml").params.zero_angle \
        == "horizontal"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("controller.bogus=1", "controller.bogus: expected one of the keys of controller 'paper': "
         "H, k, k_scale, l, l_scale, lambda, observer, omega, omega_scale, r, r_scale (unknown "
         "key)"),
        ("plant.timestep='fast'", "plant.timestep: expected a number, got str 'fast'"),
        ("plant.timestep=-0.001", "plant.timestep: expected a number > 0, got -0.001"),
        ("run.duration=nan", "run.duration: expected a finite number, got nan"),
        ("run.control_period=0.0015", "run.control_period: expected a whole multiple of "
                                      "plant.timestep = 0.001 s, got 0.0015"),
        ("plant.timestep=0.09", "plant.timestep: expected a step below 2/ω_max"),
        ("reference.kind='square'", "reference.kind: expected one of"),
        ("controller.observer.kind='kalman'", "controller.observer.kind: expected one of"),
        ("controller.H=0.5", "controller.H: expected a number > 1, got 0.5"),
        ("reference.wobble=2", "reference.wobble: expected one of the keys of kind 'sine'"),
        ("disturbance.0.scale=[1, 2, 3]", "disturbance[0]: scale: expected a scalar or 2 values"),
        ("robot.zero_angle='up'", "robot.zero_angle: expected one of"),
        ("bogus_section.a=1", "bogus_section: expected no such key here (unknown key)"),
        ("run.duration=inf", "run.duration: expected a finite number, got inf"),
        ("run.seed=-1", "run.seed: expected an integer >= 0, got -1"),
        ("plant.integrator='leapfrog'", "plant.integrator: expected one of"),
        ("controller.kind='pid'", "controller.kind: expected one of 'dsc_model', "
                                  "'feedback_linearization', 'paper', 'pd_gravity', "
                                  "'singular_perturbation', got 'pid'"),
        ("sensors.q_noise=-0.1", "sensors.q_noise: expected numbers >= 0 (rad)"),
        ("sensors.dq_noise=[1, 2, 3]", "sensors.dq_noise: expected a number or a list of 2"),
        ("sensors.q_bias=0.1", "sensors.q_bias: expected no such key here (unknown key)"),
        ("record.outputs=['mcap', 'avi']", "record.outputs: expected names from 'mcap'"),
        ("record.outputs='mcap'", "record.outputs: expected a list of strings"),
        ("record.display_rate=300", "record.display_rate: expected a rate that divides the "
                                    "control rate 1000 Hz"),
        ("record.view_rate=2000", "record.view_rate: expected a rate that divides"),
        ("record.view_rate=0", "record.view_rate: expected a number > 0, got 0"),
        ("disturbance.0.kind='gust'", "disturbance[0].kind: expected one of 'constant', "
                                      "'noise', 'paper', 'sinusoid', 'step', 'tip_force'"),
    ],
)
def test_bad_values_give_one_line_errors_naming_file_and_key(override, message):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(SCEN, overrides=[override])
    text = str(exc.value)
    assert "\n" not in text
    assert text.startswith(f"{SCEN}: ")
    assert message in text


def test_sensors_record_and_tip_forces(tmp_path):
    text = SCEN.read_text() + """
[[disturbance]]
kind = "tip_force"
link = 2
force = [0.0, 0.0, -1.5]
start = 1.0

[sensors]
q_noise = 1e-4
theta_resolution = [0.001, 0.002]

[record]
outputs = ["mcap"]
display_rate = 50.0
view_rate = 25
"""
    path = tmp_path / "extended.toml"
    path.write_text(text)
    s = load_scenario(path)
    assert len(s.disturbances) == 1 and len(s.tip_forces) == 1
    assert s.tip_forces[0].link == 2 and np.array_equal(s.tip_forces[0].force, [0, 0, -1.5])
    assert s.sensors.noise[0].tolist() == [1e-4, 1e-4] and not s.sensors.noise[1:].any()
    assert s.sensors.resolution[2].tolist() == [0.001, 0.002] and s.sensors.seed == 0
    assert s.record.outputs == ("mcap",) and s.record.display_rate == 50.0
    assert s.record.view_rate == 25.0
    defaults = load_scenario(SCEN)
    assert defaults.sensors.ideal and defaults.record.outputs == ("mcap", "rrd", "figures")
    with pytest.raises(ScenarioError, match=r"disturbance\[1\]: link: expected 1..2, got 3"):
        load_scenario(path, overrides=["disturbance.1.link=3"])


def test_seeded_noise_is_reproducible_and_seed_dependent():
    def measured(seed: int) -> np.ndarray:
        s = load_scenario(SCEN, overrides=["run.duration=0.05", f"run.seed={seed}",
                                           "sensors.q_noise=0.01", "sensors.dq_resolution=0.1"])
        return s.simulate(plant="analytic")["y"]

    a, b, c = measured(3), measured(3), measured(4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # Quantised velocities are whole multiples of the 0.1 rad/s step (to rounding of k·0.1).
    dq = a[:, 2:4]
    np.testing.assert_allclose(dq, 0.1 * np.round(dq / 0.1), rtol=0, atol=1e-15)


def test_not_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = = not toml")
    with pytest.raises(ScenarioError, match=r"bad.toml: not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")


def test_override_changes_value():
    s = load_scenario(SCEN, overrides=["controller.H=5", "run.duration=3"])
    assert s.gains.H == 5.0 and s.run.duration == 3.0


def test_cli_validate_and_run(tmp_path, capsys):
    assert cli.main(["validate", str(SCEN)]) == 0
    assert "ok" in capsys.readouterr().out
    assert cli.main(["validate", str(SCEN), "--set", "controller.bogus=1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "controller.bogus" in err
    out = tmp_path / "run"
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet",
                     "--set", "run.duration=0.5"]) == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert {"fjmj", "mujoco", "numpy", "python"} <= set(summary["versions"])
    assert (out / "figures" / "fig2_states_x1_x2.png").stat().st_size > 10000
    # --strict turns a physical failure into exit 3 (tight bounds force a violation).
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet", "--strict",
                     "--set", "run.duration=2", "--set", "constraints.lower=0.5",
                     "--set", "constraints.upper=0.5"]) == 3
    violated = json.loads((out / "summary.json").read_text())
    assert violated["status"] == "constraint_violated"
    first = violated["violation"]  # the first violation: which state, joint, when, how much
    assert first["amount"] > 0 and 0 < first["time"] < 2 and first["joint"] in (1, 2)


def test_reproduction_writes_table_and_figures(tmp_path):
    short = tmp_path / "paper_2link.toml"
    short.write_text(SCEN.read_text().replace("duration = 20.0", "duration = 0.3"))
    assert cli.main(["reproduce", "--out", str(tmp_path / "docs"), "--scenario",
                     str(short)]) == 0
    text = (tmp_path / "docs" / "reproduction.md").read_text()
    assert "| 1. every state stays inside its constraints" in text
    assert "omega*_2 > 0" in text
    assert len(list((tmp_path / "docs" / "figures").glob("fig*.png"))) == 6


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").rglob("*.toml")),
                         ids=lambda p: str(p.relative_to(ROOT / "scenarios")))
def test_every_committed_scenario_validates(path):
    scen = load_scenario(path)
    assert scen.run.duration > 0


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "suite").glob("*.toml")),
                         ids=lambda p: p.name)
def test_suite_files_say_what_they_stress_and_hold_no_controller(path):
    """A suite family is one file with a header comment; fjmj bench supplies the controller,
    and every file runs 20 s unless its header says why not."""
    text = path.read_text()
    header = text.split("\n\n")[0]
    assert header.startswith("# ") and len(header) > 80
    assert "[controller" not in text
    scen = load_scenario(path)
    assert scen.run.duration == 20.0 or "20 s" in header


def test_a_preset_takes_per_joint_overrides():
    """A sweep over K or J of the paper arm needs the preset's parameters to be settable."""
    s = load_scenario(SCEN, overrides=["robot.stiffness=[90.0, 110.0]",
                                       "robot.rotor_inertia=0.8"])
    np.testing.assert_array_equal(s.params.stiffness, [90.0, 110.0])
    np.testing.assert_array_equal(s.params.rotor_inertia, [0.8, 0.8])
    np.testing.assert_array_equal(s.params.mass, [1.0, 1.0])
    with pytest.raises(ScenarioError, match=r"robot.stiffness: expected 2 values"):
        load_scenario(SCEN, overrides=["robot.stiffness=[90.0, 1.0, 2.0]"])


def _model_bytes(model) -> bytes:
    """The compiled model as MuJoCo's binary MJB (every field of the MjModel)."""
    import mujoco

    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


@pytest.mark.parametrize("name", ["paper_2link.toml", "suite/arm7.toml",
                                  "suite/rotor_friction.toml", "suite/saturation.toml"])
def test_the_first_plant_takes_the_model_the_loader_checked(name):
    """Loading compiles the MJCF once to check it; the first MuJoCo plant takes that model
    (no second compile), later plants compile their own, and every one equals a fresh
    compile of `mjcf_xml()` field for field (MJB bytes)."""
    import mujoco

    scen = load_scenario(SCEN.parent / name)
    xml = scen.mjcf_xml()
    checked = CHECKED_MODELS.peek(xml)
    first, second = scen.build_plant(), scen.build_plant()
    assert checked is not None and first.model is checked and second.model is not checked
    assert CHECKED_MODELS.peek(xml) is None
    fresh = _model_bytes(mujoco.MjModel.from_xml_string(xml))
    assert _model_bytes(first.model) == fresh == _model_bytes(second.model)
    # An analytic plant leaves it alone; a bench-style [controller] table keeps it.
    analytic = load_scenario(SCEN.parent / name)
    if not np.any(analytic.params.rotor_frictionloss):  # the analytic plant refuses friction
        analytic.build_plant(kind="analytic")
    assert CHECKED_MODELS.peek(xml) is not None
    tabled = load_scenario(SCEN.parent / name, controller={"kind": "pd_gravity"})
    assert tabled.controller_table == {"kind": "pd_gravity"}
    kept = CHECKED_MODELS.peek(xml)
    plant = tabled.build_plant()
    assert kept is not None and plant.model is kept and _model_bytes(plant.model) == fresh
