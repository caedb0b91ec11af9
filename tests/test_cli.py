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
    assert err == "fjmj export-model: error: --timestep: expected a value > 0 s, got -1.0"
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
