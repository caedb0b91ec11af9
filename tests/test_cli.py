"""CLI: exit codes and one-line errors."""

import pytest

from fjmj import cli, mjcf
from fjmj.params import paper_2link


def test_export_model_writes_the_committed_text(tmp_path):
    out = tmp_path / "m.xml"
    assert cli.main(["export-model", "-o", str(out)]) == 0
    assert out.read_text() == mjcf.to_xml_string(paper_2link())


def test_export_model_bad_input_is_a_one_line_error(capsys):
    assert cli.main(["export-model", "--timestep", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("fjmj export-model: error: --timestep: expected a finite value > 0 s and "
                   "<= 0.1 s, got -1.0")
    assert cli.main(["export-model", "--preset", "nope"]) == 2
    assert "unknown preset 'nope'" in capsys.readouterr().err


def test_unknown_choice_exits_2():
    with pytest.raises(SystemExit) as exc:
        cli.main(["export-model", "--placement", "bogus"])
    assert exc.value.code == 2


def test_export_model_from_scenario(tmp_path):
    from pathlib import Path

    scen = Path(__file__).resolve().parent.parent / "scenarios" / "paper_2link.toml"
    out = tmp_path / "s.xml"
    assert cli.main(["export-model", "--scenario", str(scen), "-o", str(out)]) == 0
    assert out.read_text() == mjcf.to_xml_string(paper_2link())
    assert cli.main(["export-model", "--scenario", str(tmp_path / "none.toml")]) == 2


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("robot.bogus=1", "robot.bogus"),  # unknown key
        ("run.duration='long'", "run.duration"),  # wrong type
        ("run.duration=-1", "run.duration"),  # out of range
        ("constraints.upper=inf", "constraints.upper"),  # non-finite
        ("run.control_period=0.0025", "run.control_period"),  # not a multiple of the step
        ("plant.timestep=0.09", "plant.timestep"),  # too large for the stiffest spring
        ("controller.kind='lqr'", "controller.kind"),  # unknown kind
    ],
)
def test_every_scenario_error_is_one_line_and_exit_2(override, key, capsys):
    from pathlib import Path

    scen = Path(__file__).resolve().parent.parent / "scenarios" / "paper_2link.toml"
    for argv in (["validate", str(scen)], ["run", str(scen), "--quiet"]):
        assert cli.main([*argv, "--set", override]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{scen}: {key}: expected" in err


def test_not_toml_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\npreset = 1")
    assert cli.main(["run", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml: not valid TOML" in err


def test_run_progress_summary_fields_and_internal_error(tmp_path, capsys, monkeypatch):
    import json
    from pathlib import Path

    scen = Path(__file__).resolve().parent.parent / "scenarios" / "paper_2link.toml"
    out = tmp_path / "run"
    assert cli.main(["run", str(scen), "--out", str(out), "--set", "run.duration=0.3",
                     "--set", "record.outputs=['mcap']"]) == 0
    err = capsys.readouterr().err
    assert "RTF" in err and "0.30 s" in err  # tqdm bar: simulated time and real-time factor
    summary = json.loads((out / "summary.json").read_text())
    met = summary["metrics"]
    for key in ("rms_z1_after_settle", "max_abs_z1_after_settle", "min_margin",
                "observer_rms_last", "max_abs_u", "integral_u2", "wall_time",
                "real_time_factor"):
        assert key in met, key
    assert len(met["min_margin"]) == 4 and met["integral_u2"] > 0
    assert summary["violation"] is None and summary["outputs"]["rrd"] is None
    assert not (out / "figures").exists()

    def broken(*args, **kwargs):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr("fjmj.recording.session.record_scenario", broken)
    assert cli.main(["run", str(scen), "--out", str(out), "--quiet"]) == 1
    assert "internal error: RuntimeError: simulated bug" in capsys.readouterr().err
