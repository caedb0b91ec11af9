"""Every user error is exit 2 with one line naming the file and key (issue 10, defects 4 and 7).

Each case was an internal error (exit 1), a crash, a silent misreading or a warning flood
before; each test runs `fjmj.cli.main` in process and asserts the exit code and the line.
"""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from fjmj import cli
from fjmj.errors import MAX_MESSAGE
from fjmj.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"


def _error(capsys, argv: list[str]) -> str:
    """The one error line of `fjmj ARGV` (which must exit 2), without its 'fjmj VERB: error: '."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    prefix = f"fjmj {argv[0]}: error: "
    assert lines[0].startswith(prefix)
    message = lines[0][len(prefix):]
    assert len(message) <= MAX_MESSAGE
    return message


def _validate(capsys, *overrides: str, path: Path = SCEN) -> str:
    return _error(capsys, ["validate", str(path), *(f"--set={o}" for o in overrides)])


def _write(tmp_path: Path, data: bytes | str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


# --- the scenario file itself -----------------------------------------------------------


def test_invalid_utf8_names_the_byte_and_its_offset(tmp_path, capsys):
    text = b'[robot]\npreset = "p\xff"\n'  # b"\xff" is byte 19 (0-based), never valid UTF-8
    path = _write(tmp_path, text)
    assert _validate(capsys, path=path) == (
        f"{path}: not UTF-8 text (byte 0xff at offset 19); a scenario is a TOML file")
    binary = _write(tmp_path, bytes(range(128, 256)), "binary.toml")  # 0x80: a lone continuation
    assert _validate(capsys, path=binary) == (
        f"{binary}: not UTF-8 text (byte 0x80 at offset 0); a scenario is a TOML file")


def test_a_file_larger_than_16_mib_is_not_read(tmp_path, capsys):
    path = tmp_path / "huge.toml"
    with open(path, "wb") as f:  # sparse: 16 MiB + 1 zero bytes, one past the limit
        f.truncate(16 * 2**20 + 1)
    assert _validate(capsys, path=path) == f"{path}: not a scenario file: larger than 16 MiB"


@pytest.mark.parametrize("depth", [33, 100_000])
def test_deep_nesting_is_refused_past_32_levels(tmp_path, capsys, depth):
    # 33 is one past MAX_DEPTH and parses; 100 000 overflows Python's stack inside tomllib.
    path = _write(tmp_path, "a = " + "[" * depth + "]" * depth)
    shown = "not valid here" if depth == 33 else "not valid TOML here"
    assert _validate(capsys, path=path) == (
        f"{path}: {shown}: tables or arrays nested deeper than 32 levels")


def test_32_levels_are_parsed_and_then_checked_like_any_key(tmp_path, capsys):
    path = _write(tmp_path, "a = " + "[" * 32 + "]" * 32 + "\n" + SCEN.read_text())
    assert _validate(capsys, path=path) == f"{path}: a: expected no such key here (unknown key)"


def test_a_deep_override_key_path_is_refused(capsys):
    key = ".".join(["robot"] + ["x"] * 40)
    assert _validate(capsys, f"{key}=1") == (
        f"{SCEN}: not valid here: tables or arrays nested deeper than 32 levels")


# --- run size: at least one step, at most what memory holds -----------------------------

#: Numbers the runner preallocates per control step for n = 2 (runner.allocate): t 1, x and
#: y 4n each, ref 5n, u n, d n, f_tip 3n, and the six bounds plus the margin 4n each.
ROW_2_LINKS = 1 + 2 * 8 + 10 + 2 + 2 + 6 + 7 * 8


def test_a_run_longer_than_4_gib_of_samples_is_refused_at_load(tmp_path, capsys):
    per_step = 8 * ROW_2_LINKS
    max_steps = 4 * 2**30 // per_step
    assert (per_step, max_steps) == (744, 5_772_805)
    out = tmp_path / "out"
    assert _error(capsys, ["run", str(SCEN), "--out", str(out), "--quiet",
                           "--set", "run.duration=1e9"]) == (
        f"{SCEN}: run.duration: expected at most 5772.805 s (5772805 control steps: the runner "
        "keeps every step in memory, 744 B each for 2 links, 4 GiB in all), got 1000000000")
    assert not out.exists()  # refused before anything was written (no .partial)
    # the limit is exact: max_steps steps of 1 ms load, one more does not (5772.8055 s is
    # 5772806 steps: the runner rounds half to even)
    assert load_scenario(SCEN, overrides=["run.duration=5772.805"]).run.duration == 5772.805
    for duration in ("5772.806", "5772.8055"):
        with pytest.raises(ScenarioError, match=rf"at most 5772\.805 s .*, got {duration}$"):
            load_scenario(SCEN, overrides=[f"run.duration={duration}"])


def test_a_run_shorter_than_one_control_period_is_refused(capsys):
    assert _validate(capsys, "run.duration=0.0001") == (
        f"{SCEN}: run.duration: expected at least one control period (0.001 s), got 0.0001")
    assert load_scenario(SCEN, overrides=["run.duration=0.001"]).run.duration == 0.001


# --- physical and numerical validity -------------------------------------------------------


def _noise(components: int) -> list[str]:
    return ['disturbance.0.kind="noise"', f"disturbance.0.components={components}"]


def test_noise_components_are_bounded(capsys):
    assert _validate(capsys, *_noise(10**9)) == (
        f"{SCEN}: disturbance[0]: components: expected 1 to 1024 sinusoids per joint, "
        "got 1000000000")
    assert load_scenario(SCEN, overrides=_noise(1024)).disturbances[0].components == 1024


def test_links_too_light_for_float64_are_refused_naming_the_keys(capsys):
    # m l² = 1e-300 · 1e-600 underflows to 0: M(q = 0) is exactly singular.
    assert _validate(capsys, "robot.mass=1e-300", "robot.length=1e-300") == (
        f"{SCEN}: robot.mass, robot.length: expected links whose inertia matrix M(q = 0) is "
        "invertible to working precision (condition number <= 1e+12), got inf; link 1 has "
        "m c² + I = 0 kg·m²")
    # link 2 about its joint: m l² = 1e-20 · (1e-10)² = 1e-40 kg·m² against about 1 for link 1
    message = _validate(capsys, "robot.mass=[1, 1e-20]", "robot.length=[1, 1e-10]")
    assert message.startswith(f"{SCEN}: robot.mass, robot.length: expected links whose")
    assert message.endswith("got 1e+40; link 2 has m c² + I = 1e-40 kg·m²")


@pytest.mark.parametrize(("mu", "refused"), [(1e-11, False), (1e-13, True)])
def test_the_condition_limit_of_m_is_1e12(capsys, mu, refused):
    # Point masses 1 and mu at 1 m, aligned at q = 0: M = [[1 + 4 mu, 2 mu], [2 mu, mu]] (plus
    # 1e-12 m l² each), det = mu, trace = 1 + 5 mu, so cond(M) = (1 + 9 mu)/mu, 1/mu to 1e-10.
    # The analytic plant (MuJoCo refuses a body inertia of 1e-12 mu) and a step below 2/ω_max.
    argv = ['plant.kind="analytic"', f"robot.mass=[1, {mu}]", "plant.timestep=5e-7",
            "run.duration=1"]
    if not refused:
        assert cli.main(["validate", str(SCEN), *(f"--set={a}" for a in argv)]) == 0
        return
    assert _validate(capsys, *argv) == (
        f"{SCEN}: robot.mass, robot.length: expected links whose inertia matrix M(q = 0) is "
        "invertible to working precision (condition number <= 1e+12), got 1e+13; link 2 has "
        "m c² + I = 1e-13 kg·m²")


def test_a_rotor_inertia_whose_mode_overflows_is_refused(capsys):
    # K/J = 100 / 1e-320 overflows float64 (max 1.8e308).
    assert _validate(capsys, "robot.rotor_inertia=1e-320") == (
        f"{SCEN}: robot.stiffness, robot.rotor_inertia: expected a spring mode ω² ≈ K/J within "
        "float64's range, got K/J up to inf 1/s²")


def test_link_inertia_overflow_names_length_and_prints_no_warning(capsys):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert _validate(capsys, "robot.length=1e300") == (
            f"{SCEN}: robot.length: expected links whose inertia (from m l²) is finite, got "
            "[inf, inf] kg·m²")
    assert [str(w.message) for w in caught] == []


def test_a_body_mujoco_refuses_is_a_scenario_error(capsys):
    # A mounted rotor body of 1e-16 kg is below MuJoCo's mjMINVAL = 1e-15.
    assert _validate(capsys, "robot.rotor_placement='mounted'", "robot.rotor_mass=1e-16") == (
        f"{SCEN}: robot.rotor_inertia, robot.rotor_mass: expected an arm that MuJoCo can "
        "build, got mass and inertia of moving bodies must be larger than mjMINVAL at body "
        "rotor_1")


# --- plants ------------------------------------------------------------------------------


def test_the_analytic_plant_refuses_euler_in_the_file_and_from_the_command_line(tmp_path,
                                                                                 capsys):
    euler = 'plant.integrator="Euler"'
    assert _validate(capsys, euler, 'plant.kind="analytic"') == (
        f"{SCEN}: plant.integrator: expected 'RK4' for the analytic plant, got 'Euler' "
        "(it integrates eq. (2) with RK4 only)")
    expected = (f"{SCEN}: plant.integrator: expected 'RK4' for the analytic plant of --plant "
                "analytic, got 'Euler' (it integrates eq. (2) with RK4 only)")
    scen = load_scenario(SCEN, overrides=[euler])
    with pytest.raises(ScenarioError) as info:
        scen.check_plant("analytic")
    assert str(info.value) == expected
    scen.check_plant("mujoco")  # the file's plant: nothing to refuse
    assert _error(capsys, ["run", str(SCEN), "--plant", "analytic", "--quiet", "--out",
                           str(tmp_path / "out"), "--set", euler,
                           "--set", "run.duration=0.01"]) == expected


# --- defect 7: shapes, defaults, long values -------------------------------------------------


def test_the_default_display_rate_that_does_not_divide_says_it_is_the_default(capsys):
    # 0.003 s: 333.333 Hz; the largest rate <= 100 Hz that divides it is 333.333 / 4.
    assert _validate(capsys, "run.control_period=0.003") == (
        f"{SCEN}: record.display_rate: expected a rate that divides the control rate 333.333 "
        "Hz (control rate / k for a whole k >= 1, e.g. 83.3333 for k = 4); its default 100 Hz "
        "does not divide it, so set it")
    assert _validate(capsys, "run.control_period=0.003", "record.display_rate=100") == (
        f"{SCEN}: record.display_rate: expected a rate that divides the control rate 333.333 "
        "Hz (control rate / k for a whole k >= 1, e.g. 83.3333 for k = 4), got 100")
    # with display_rate set, view_rate's default 50 Hz is next: 333.333 / 7 = 47.619
    assert _validate(capsys, "run.control_period=0.003", "record.display_rate=83.33333333333333"
                     ).endswith("e.g. 47.619 for k = 7); its default 50 Hz does not divide it, "
                                "so set it")


def test_a_rate_slower_than_one_sample_per_2_31_steps_is_refused(capsys):
    assert _validate(capsys, "record.display_rate=1e-300") == (
        f"{SCEN}: record.display_rate: expected a rate of at least 4.66e-07 Hz (one sample "
        "per 2^31 control steps), got 1e-300")


def test_a_tip_force_of_the_wrong_length_names_the_key_and_the_shape(capsys):
    assert _validate(capsys, 'disturbance.0.kind="tip_force"', "disturbance.0.force=[1.0, 0.0]"
                     ) == (f"{SCEN}: disturbance[0]: force: expected a number or 3 numbers "
                           "(N; world x, y, z), got 2")


def test_bounds_of_the_wrong_shape_name_the_expected_shapes(capsys):
    assert _validate(capsys, "constraints.lower=[1, 2, 3]") == (
        f"{SCEN}: constraints: lower: expected a number, 2 values, 4 rows of 1 value or 4 rows "
        "of 2 values (rows z1, x2, x3, x4), got 3")


def test_a_nested_list_is_not_taken_for_per_joint_values(capsys):
    assert _validate(capsys, "robot.mass=[[1, 1]]") == (
        f"{SCEN}: robot.mass: expected a list of per-joint values, got a nested list of shape "
        "(1, 2)")


BIG = "[" + ", ".join(str(float(i)) for i in range(200_000)) + "]"  # 1.7 MB of TOML


@pytest.mark.parametrize(("override", "message"), [
    (f"run.x0={BIG}", "run.x0: expected a list of 8 numbers, got [0.0, 1.0, 2.0, 3.0, 4.0, "
                      "5.0, 6.0, 7.0, … 200000 values]"),
    (f"robot.mass={BIG}", "robot.mass: expected 1 to 10 values (one per link), got 200000"),
    (f"robot.stiffness={BIG}", "robot.stiffness: expected 2 values (one per joint), got 200000"),
    ("reference.kind='" + "a" * 200_000 + "'",
     "reference.kind: expected one of 'constant', 'multisine', 'quintic_step', 'sine', got "
     "'aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa…' (200000 characters)"),
    ("robot." + "k" * 1000 + "=1",
     "robot." + "k" * 55 + "… (1006 characters): expected no such key here (unknown key)"),
    ("robot.a\nb=1", "robot.a\\nb: expected no such key here (unknown key)"),
    ("disturbance.².kind=1", "--set disturbance.².kind: disturbance is not a table"),
])
def test_long_or_odd_values_and_keys_give_short_single_lines(capsys, override, message):
    assert _validate(capsys, override) == f"{SCEN}: {message}"


def test_an_x0_on_or_near_the_bounds_ends_cleanly_without_numpy_warnings(tmp_path, capsys):
    # x0 = 4.99 rad, 0.01 inside F = 5: the law's barrier terms overflow at t = 0 (a diverged
    # run); x0 = 5 is on the bound (a violation at t = 0). Neither may print a RuntimeWarning.
    for x, status in ((4.99, "diverged"), (5.0, "constraint_violated")):
        out = tmp_path / f"x{x}"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet", "--engine", "numpy",
                             "--set", "run.duration=0.05", "--set", 'record.outputs=[]',
                             "--set", f"run.x0=[{x}, 0, 0, 0, 0, 0, 0, 0]"]) == 0
        assert [str(w.message) for w in caught] == []
        assert "Warning" not in capsys.readouterr().err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == status
        assert summary["metrics"]["duration"] == pytest.approx(0.001)  # the one step at t = 0
        assert summary["message"].endswith("at t = 0 s") or " at t = 0 s " in summary["message"]


# --- export-model ------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["inf", "nan", "0.5"])
def test_export_model_timestep_must_be_finite_and_at_most_the_scenario_limit(capsys, value):
    assert _error(capsys, ["export-model", "--timestep", value]) == (
        f"--timestep: expected a finite value > 0 s and <= 0.1 s, got {float(value)}")


def test_export_model_output_paths(tmp_path, capsys):
    missing = tmp_path / "nope" / "m.xml"
    assert _error(capsys, ["export-model", "-o", str(missing)]) == (
        f"-o {missing}: the folder {missing.parent} does not exist")
    assert _error(capsys, ["export-model", "-o", str(tmp_path)]) == (
        f"-o {tmp_path}: is a folder; give the file to write")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    under = a_file / "m.xml"
    assert _error(capsys, ["export-model", "-o", str(under)]) == (
        f"-o {under}: {a_file} is a file, not a folder")
    target = tmp_path / "m.xml"
    assert cli.main(["export-model", "-o", str(target)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "m.xml"]  # no temp left
    assert target.read_text().startswith('<mujoco model="fj_2link_reduced">')


def test_export_model_of_a_binary_scenario(tmp_path, capsys):
    path = _write(tmp_path, b"\x00\xc3\x28")  # 0xc3 starts a 2-byte sequence; 0x28 cannot end it
    assert _error(capsys, ["export-model", "--scenario", str(path)]) == (
        f"{path}: not UTF-8 text (byte 0xc3 at offset 1); a scenario is a TOML file")


def test_a_finite_scenario_still_loads_unchanged():
    scen = load_scenario(SCEN)
    assert scen.params.n == 2 and scen.run.duration == 20.0
    np.testing.assert_array_equal(scen.params.mass, [1.0, 1.0])


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 0.2 s run's folder (run.mcap, run.rrd) to recover and view."""
    out = tmp_path_factory.mktemp("run")
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet", "--set", "run.duration=0.2",
                     "--set", "record.outputs=['mcap', 'rrd']"]) == 0
    return out


def _nodes(folder: Path) -> dict[str, Path]:
    """A character device (made as /dev/null is, with mknod: tests run as root, as CI does),
    a FIFO and a symbolic link under `folder`, never the real /dev."""
    import os
    import stat

    nodes = {"device": folder / "null", "FIFO": folder / "fifo",
             "symbolic link": folder / "link"}
    if os.geteuid() == 0:
        os.mknod(nodes["device"], stat.S_IFCHR | 0o666, os.makedev(1, 3))
    else:
        del nodes["device"]
    os.mkfifo(nodes["FIFO"])
    (folder / "target").write_text("kept")
    nodes["symbolic link"].symlink_to(folder / "target")
    return nodes


def test_an_output_path_never_replaces_a_device_a_fifo_or_a_link(tmp_path, capsys, short_run):
    import os
    import stat

    nodes = _nodes(tmp_path)
    assert "device" in nodes or os.geteuid() != 0
    for kind, node in nodes.items():
        for flag, argv in (("-o", ["export-model", "-o", str(node)]),
                           ("-o", ["recover", str(short_run / "run.mcap"), "-o", str(node)]),
                           ("--save", ["view", str(short_run), "--save", str(node)])):
            assert _error(capsys, argv) == (f"{flag} {node}: is a {kind}; expected a regular "
                                            "file to write (it would be replaced)")
    if "device" in nodes:
        assert stat.S_ISCHR(os.lstat(nodes["device"]).st_mode)
    assert stat.S_ISFIFO(os.lstat(nodes["FIFO"]).st_mode)
    assert nodes["symbolic link"].is_symlink() and (tmp_path / "target").read_text() == "kept"


def test_a_recovered_file_gets_the_usual_mode(tmp_path, short_run):
    import os

    from fjmj.errors import umask

    out = tmp_path / "recovered.mcap"
    assert cli.main(["recover", str(short_run / "run.mcap"), "-o", str(out)]) == 0
    assert os.stat(out).st_mode & 0o777 == 0o666 & ~umask()  # not mkstemp's 0600


def test_a_name_too_long_for_the_file_system_is_one_line(tmp_path, capsys, short_run):
    long = tmp_path / ("x" * 300)
    for flag, argv in (("--out", ["run", str(SCEN), "--out", str(long), "--quiet"]),
                       ("--out", ["plot", str(short_run), "--out", str(long)]),
                       ("--save", ["view", str(short_run), "--save", str(long)]),
                       ("-o", ["recover", str(short_run / "run.mcap"), "-o", str(long)]),
                       ("-o", ["export-model", "-o", str(long)]),
                       ("--out", ["bench", "--episodes", "1", "--quiet", "--out", str(long)])):
        err = _error(capsys, argv)
        assert err.startswith(f"{flag} {str(long)[:40]}")
        assert err.endswith(": a name of 300 bytes; the file system takes at most 255")


@pytest.mark.parametrize(("argv", "message"), [
    (["run"], "fjmj run: error: the following arguments are required: scenario "
              "(fjmj run --help)"),
    (["bench", "--jobs", "x"], "fjmj bench: error: argument --jobs: invalid int value: 'x' "
                               "(fjmj bench --help)"),
    (["nosuch"], "fjmj: error: argument verb: invalid choice: 'nosuch' (choose from "),
    (["run", str(SCEN), "--engine", "fast"], "fjmj run: error: argument --engine: invalid "
                                             "choice: 'fast' (choose from "),
])
def test_a_bad_command_line_is_one_line_and_exit_2(capsys, argv, message):
    """argparse printed its usage (4 to 6 lines) before its error."""
    with pytest.raises(SystemExit) as done:
        cli.main(argv)
    err = capsys.readouterr().err
    assert done.value.code == 2 and err.count("\n") == 1 and err.startswith(message), err
