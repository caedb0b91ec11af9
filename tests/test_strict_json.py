"""Strict JSON everywhere (issue 10): every .json and .jsonl file that `fjmj run`, `fjmj bench`
and `fjmj sweep` write, and every JSON schema and metadata value of a run's MCAP (its messages
are protobuf, or the binary block channel), parses with a parser that refuses NaN and
Infinity, also for runs that diverge or leave their bounds at once (whose metrics after the
settle time do not exist and must be null)."""

import json
from pathlib import Path

from mcap.reader import make_reader

from fjmj import cli

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
#: x0 = 0 completes; 10 rad is outside F = 5 at t = 0 (constraint_violated); 4.99 rad, 0.01
#: inside, makes the law's barrier terms overflow at t = 0 (diverged).
X0 = {"completed": "[0, 0, 0, 0, 0, 0, 0, 0]", "constraint_violated": "[10, 0, 0, 0, 0, 0, 0, 0]",
      "diverged": "[4.99, 0, 0, 0, 0, 0, 0, 0]"}


def _refuse(constant: str):
    raise ValueError(f"not strict JSON: {constant}")


def strict_loads(text: str | bytes):
    """json.loads that refuses NaN, Infinity and -Infinity (Python's json accepts them)."""
    return json.loads(text, parse_constant=_refuse)


def test_the_strict_parser_refuses_what_python_writes_for_nan():
    for text in ('{"a": NaN}', '[Infinity]', '[-Infinity]'):
        try:
            strict_loads(text)
        except ValueError as exc:
            assert str(exc).startswith("not strict JSON: ")
        else:
            raise AssertionError(f"{text} was accepted")


def _json_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix in (".json", ".jsonl"))


def _parse_all(folder: Path) -> dict[Path, list]:
    """Every JSON document under `folder`, by file (a .jsonl file: one per line)."""
    docs = {}
    for path in _json_files(folder):
        text = path.read_text()
        lines = text.splitlines() if path.suffix == ".jsonl" else [text]
        docs[path] = [strict_loads(line) for line in lines if line.strip()]
    return docs


def _mcap_json(path: Path) -> tuple[int, int]:
    """Parse strictly every JSON schema and JSON-encoded message of an MCAP, and every metadata
    value that is a JSON object or array; how many JSON schemas and messages, and how many
    values, there were."""
    messages = values = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema in summary.schemas.values():
            if schema.encoding == "jsonschema":
                strict_loads(schema.data)
                messages += 1
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                strict_loads(message.data)
                messages += 1
        for record in reader.iter_metadata():
            for value in record.metadata.values():
                if value[:1] in ("{", "["):
                    strict_loads(value)
                    values += 1
    return messages, values


def test_run_summaries_and_mcap_messages_are_strict_json(tmp_path, capsys):
    for status, x0 in X0.items():
        out = tmp_path / status
        assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet",
                         "--set", "run.duration=0.05", "--set", f"run.x0={x0}",
                         "--set", 'record.outputs=["mcap"]']) == 0
        docs = _parse_all(out)
        assert list(docs) == [out / "summary.json"]
        summary = docs[out / "summary.json"][0]
        assert summary["status"] == status
        if status != "completed":  # stopped at t = 0, before the settle time of 0.0125 s
            assert summary["metrics"]["rms_z1_after_settle"] is None
            assert summary["metrics"]["max_abs_u"] is None
        messages, values = _mcap_json(out / "run.mcap")
        assert messages >= 1  # at least the block channel's schema
        assert values >= 2  # at least the robot's params and the overrides
    capsys.readouterr()


def test_bench_and_sweep_outputs_are_strict_json(tmp_path, capsys):
    suite = tmp_path / "suite"
    suite.mkdir()
    text = SCEN.read_text().replace("duration = 20.0", "duration = 0.05")
    (suite / "violated.toml").write_text(text + f"x0 = {X0['constraint_violated']}\n")
    bench_out = tmp_path / "bench"
    assert cli.main(["bench", "--suite", str(suite), "--controllers", "paper", "--out",
                     str(bench_out), "--quiet", "--episodes", "1"]) == 0
    docs = _parse_all(bench_out)
    assert sorted(docs) == [bench_out / "results.json", bench_out / "results.jsonl",
                            bench_out / "runs" / "violated" / "paper" / "episode-000" /
                            "summary.json"]
    (row,) = docs[bench_out / "results.json"][0]
    assert row["status"] == "constraint_violated" and row["rms_z1_after_settle"] is None
    assert docs[bench_out / "results.jsonl"][0]["status"] == "constraint_violated"

    sweep_out = tmp_path / "sweep"
    assert cli.main(["sweep", str(SCEN), "--set", "run.duration=0.05", "--set",
                     "record.outputs=[]", "--grid", f"run.x0={','.join(X0.values())}",
                     "--runs", "1", "--quiet", "--out", str(sweep_out)]) == 0
    docs = _parse_all(sweep_out)
    rows = docs[sweep_out / "results.jsonl"]
    assert sorted(r["status"] for r in rows) == sorted(X0)
    assert any(r.get("rms_z1_after_settle", 0) is None for r in rows)
    capsys.readouterr()
