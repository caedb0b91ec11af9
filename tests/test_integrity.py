"""Integrity of recordings: damage is found (CRCs, indexes) and named by byte range, never read
as a cut tail; --allow-damaged skips it and says which steps were lost; `recover` writes only
files that `load` reads; foreign MCAP files and bad output paths are one-line errors (exit 2).

The recording is a 3 s paper run: chunk 0 holds the schemas, channels and the /scene message,
chunks 1-3 one one-second block each (steps 0-999, 1000-1999, 2000-2999), every chunk
followed by its message indexes; the byte offsets come from the file's own summary."""

import json
import random
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from fjmj import cli
from fjmj.recording import load, recover
from fjmj.recording.mcap.reader import Damage, RecordingError
from fjmj.recording.mcap.recorder import BLOCK_ENCODING, BLOCK_HEADER, BLOCK_SCHEMA, BLOCK_TOPIC

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"
STEPS = 3000
FOOTER = 1 + 8 + 20 + 8  # footer record and the closing magic
SKIPS = r"; load\(\.\.\., allow_damaged=True\) / --allow-damaged skips it"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(bytes of a finished run.mcap, its Recording, its chunk indexes in file order, the
    summary's offset)."""
    out = tmp_path_factory.mktemp("run")
    assert cli.main(["run", str(SCEN), "--out", str(out), "--quiet", "--set",
                     "run.duration=3", "--set", "record.outputs=['mcap']"]) == 0
    path = out / "run.mcap"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    data = path.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - FOOTER + 9)[0]
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert [c.message_start_time for c in chunks] == [0, 0, 10**9, 2 * 10**9]
    return data, load(path), chunks, summary_start


def _write(tmp_path: Path, data: bytes, name: str = "run.mcap") -> Path:
    folder = tmp_path / name.split(".")[0]
    folder.mkdir(exist_ok=True)
    path = folder / name
    path.write_bytes(data)
    return path


def _zero(data: bytes, at: int, count: int = 64) -> bytes:
    return data[:at] + bytes(count) + data[at + count:]


def _same_outside(rec, ref, lost: list[tuple[int, int]]) -> None:
    """`rec` equals `ref` bit for bit on every step outside `lost`; NaN on the steps in it."""
    mask = np.zeros(rec.result.n_samples, dtype=bool)
    for a, b in lost:
        mask[a:b] = True
    for key, want in ref.result.arrays.items():
        got = rec.result.arrays[key]
        assert got.shape == want.shape, key
        assert np.array_equal(got[~mask].view(np.uint64), want[~mask].view(np.uint64)), key
        assert np.isnan(got[mask]).all(), key


def test_zeroed_middle_is_damage_and_plot_and_view_refuse_it(run, tmp_path, capsys):
    """The issue's case: 64 zero bytes in the middle of the second block's chunk. Before,
    `load` read half the run as "interrupted" and `fjmj plot` exited 0."""
    data, _, chunks, _ = run
    chunk = chunks[2]
    start, stop = chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length
    path = _write(tmp_path, _zero(data, (start + stop) // 2))
    shape = (rf"{re.escape(str(path))}: damaged chunk at bytes {start}-{stop - 1} "
             r"\((undecodable zstd data|CRC mismatch)\)")
    with pytest.raises(RecordingError, match=f"^{shape}{SKIPS}$"):
        load(path)
    capsys.readouterr()
    assert cli.main(["plot", str(path.parent), "--out", str(tmp_path / "figs")]) == 2
    assert cli.main(["view", str(path.parent), "--save", str(tmp_path / "v.rrd")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2
    assert re.fullmatch(f"fjmj plot: error: {shape}{SKIPS}", err[0])
    assert re.fullmatch(f"fjmj view: error: {shape}{SKIPS}", err[1])
    assert not (tmp_path / "figs").exists() and not (tmp_path / "v.rrd").exists()


def test_allow_damaged_skips_the_chunk_and_names_the_lost_steps(run, tmp_path, capsys):
    data, ref, chunks, _ = run
    chunk = chunks[2]
    start, stop = chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length
    crc_field = start + 9 + 24  # opcode, length, start and end time, uncompressed size
    crc = struct.unpack_from("<I", data, crc_field)[0]
    path = _write(tmp_path, data[:crc_field] + struct.pack("<I", crc ^ 1) + data[crc_field + 4:])
    rec = load(path, allow_damaged=True)
    assert rec.damaged == (Damage(start, stop, "chunk", "CRC mismatch"),)
    assert rec.lost_steps == ((1000, 2000),) and rec.lost_after is None
    assert rec.complete and rec.result.status == "completed" and rec.result.n_samples == STEPS
    _same_outside(rec, ref, [(1000, 2000)])
    note = (f"{path}: skipped damaged chunk at bytes {start}-{stop - 1} (CRC mismatch); "
            f"lost steps 1000-1999 of {STEPS} (NaN)")
    assert rec.damage_note == note
    capsys.readouterr()
    assert cli.main(["plot", str(path), "--out", str(tmp_path / "figs"), "--allow-damaged"]) == 0
    assert cli.main(["view", str(path), "--save", str(tmp_path / "v.rrd"),
                     "--allow-damaged"]) == 0
    out = capsys.readouterr()
    assert out.err.splitlines() == [f"fjmj plot: warning: {note}", f"fjmj view: warning: {note}"]
    assert len(list((tmp_path / "figs").glob("*.png"))) == 7  # Figs. 2-7 and the margins
    # The .rrd built from the damaged file never passes for the run's own run.rrd.
    assert (path.parent / "run.damaged.rrd").exists() and not (path.parent / "run.rrd").exists()
    assert (tmp_path / "v.rrd").stat().st_size > 1000


def _region(run, kind: str) -> tuple[bytes, Damage, tuple]:
    """A file damaged in one kind of region; the Damage `load` must report and lost steps."""
    data, _, chunks, summary_start = run
    c2, c3 = chunks[2], chunks[3]
    c2_end = c2.chunk_start_offset + c2.chunk_length
    if kind == "chunk header":  # the record's opcode and length: the framing is lost
        return (_zero(data, c2.chunk_start_offset, 9),
                Damage(c2.chunk_start_offset, c3.chunk_start_offset, "record",
                       "unknown record opcode 0x00"), ((1000, 2000),))
    if kind == "chunk size field":
        at = c2.chunk_start_offset + 9 + 16
        size = struct.unpack_from("<Q", data, at)[0]
        return (data[:at] + struct.pack("<Q", size + 1) + data[at + 8:],
                Damage(c2.chunk_start_offset, c2_end, "chunk",
                       f"decompresses to {size} bytes, not {size + 1}"), ((1000, 2000),))
    if kind == "message index":  # one (log time, offset) pair moved by a byte
        channel, at = sorted(c2.message_index_offsets.items())[1]
        length = struct.unpack_from("<Q", data, at + 1)[0]
        pair = at + 9 + 6 + 8  # the first pair's offset
        offset = struct.unpack_from("<Q", data, pair)[0]
        return (data[:pair] + struct.pack("<Q", offset + 1) + data[pair + 8:],
                Damage(at, at + 9 + length, "message index",
                       f"channel {channel}'s does not match its chunk"), ())
    assert kind == "summary"
    footer = len(data) - FOOTER
    return (_zero(data, (summary_start + footer) // 2),
            Damage(summary_start, footer, "summary", "CRC mismatch"), ())


@pytest.mark.parametrize("kind", ["chunk header", "chunk size field", "message index",
                                  "summary"])
def test_each_kind_of_damage_is_named_by_its_byte_range(run, tmp_path, kind):
    data, damage, lost = _region(run, kind)
    path = _write(tmp_path, data)
    with pytest.raises(RecordingError) as err:
        load(path)
    assert str(err.value) == (f"{path}: damaged {damage.what} at bytes {damage.start}-"
                              f"{damage.stop - 1} ({damage.reason}); load(..., "
                              "allow_damaged=True) / --allow-damaged skips it")
    rec = load(path, allow_damaged=True)
    assert rec.damaged == (damage,) and rec.lost_steps == lost
    assert rec.result.n_samples == STEPS and rec.result.status == "completed"
    _same_outside(rec, run[1], list(lost))


def test_zeros_anywhere_after_the_metadata_never_pass_unnoticed(run, tmp_path):
    """64 zero bytes at 40 random places from the first chunk to the footer: `load` always
    names damage, and with allow_damaged the steps it keeps are the run's, bit for bit.
    (The metadata records before the first chunk carry no CRC in MCAP, and a zeroed footer
    reads as a cut file with nothing lost; neither is sampled.)"""
    data, ref, chunks, _ = run
    rng = random.Random(10)
    path = tmp_path / "run.mcap"
    tried = 0
    while tried < 40:
        at = rng.randrange(chunks[0].chunk_start_offset, len(data) - FOOTER - 64)
        damaged = _zero(data, at)
        if damaged == data:  # these bytes were zero already
            continue
        tried += 1
        path.write_bytes(damaged)
        with pytest.raises(RecordingError, match=f"^{re.escape(str(path))}: damaged .*{SKIPS}$"):
            load(path)
        rec = load(path, allow_damaged=True)
        assert rec.damaged and rec.damaged[0].start <= at < rec.damaged[-1].stop, at
        assert rec.result.n_samples == STEPS, at
        _same_outside(rec, ref, list(rec.lost_steps))


def test_a_cut_tail_is_not_damage(run, tmp_path):
    """A copy cut inside the last block's chunk (a killed run) reads as before: the first two
    blocks, not complete, interrupted; with damage before the cut, the steps after the last
    readable block are reported as possibly lost."""
    data, ref, chunks, _ = run
    c2, c3 = chunks[2], chunks[3]
    cut = c3.chunk_start_offset + 1000
    path = _write(tmp_path, data[:cut], "run.mcap.partial")
    rec = load(path)
    assert not rec.complete and rec.result.status == "interrupted"
    assert rec.result.n_samples == 2000 and rec.damaged == () and rec.lost_steps == ()
    for key, want in ref.result.arrays.items():
        assert np.array_equal(rec.result.arrays[key], want[:2000], equal_nan=True), key
    both = _write(tmp_path, _zero(data, c2.chunk_start_offset + 5000)[:cut], "both.mcap")
    with pytest.raises(RecordingError, match=r"damaged chunk at bytes "
                       rf"{c2.chunk_start_offset}-{c2.chunk_start_offset + c2.chunk_length - 1}"):
        load(both)
    rec = load(both, allow_damaged=True)
    assert rec.result.n_samples == 1000 and rec.lost_steps == () and rec.lost_after == 1000
    assert rec.damage_note.endswith("; lost any steps from 1000 on")


def test_recover_refuses_a_file_cut_before_its_first_block(run, tmp_path, capsys):
    """Cut inside chunk 0 (no channel yet) or inside chunk 1 (channels, no complete block):
    exit 2, one line; nothing is written, no temporary file is left."""
    data, _, chunks, _ = run
    for chunk in chunks[:2]:
        cut = chunk.chunk_start_offset + 100
        src = _write(tmp_path, data[:cut], "cut.mcap.partial")
        out = tmp_path / "out" / "recovered.mcap"
        out.parent.mkdir(exist_ok=True)
        capsys.readouterr()
        assert cli.main(["recover", str(src), "-o", str(out)]) == 2
        assert capsys.readouterr().err == (
            f"fjmj recover: error: {src}: cut at byte {chunk.chunk_start_offset} of {cut}: its "
            "last record is incomplete, before its first complete block of control steps: "
            "nothing to recover\n")
        assert list(out.parent.iterdir()) == []


def test_recover_refuses_damage(run, tmp_path, capsys):
    data, _, chunks, _ = run
    c2 = chunks[2]
    src = _write(tmp_path, _zero(data, c2.chunk_start_offset + 5000)[:chunks[3].chunk_start_offset
                                                                     + 10])
    out = tmp_path / "recovered.mcap"
    assert cli.main(["recover", str(src), "-o", str(out)]) == 2
    assert re.fullmatch(
        rf"fjmj recover: error: {re.escape(str(src))}: damaged chunk at bytes "
        rf"{c2.chunk_start_offset}-{c2.chunk_start_offset + c2.chunk_length - 1} \(.+\); "
        r"recover restores a cut tail, not damage \(plot/view --allow-damaged read around it\)\n",
        capsys.readouterr().err)
    assert not out.exists()


def _rewritten(run, tmp_path: Path, name: str, edit) -> Path:
    """The run's messages written again by mcap's Writer, each as the payloads that
    `edit(topic, message)` returns (metadata left out)."""
    source, path = tmp_path / "source.mcap", tmp_path / name
    source.write_bytes(run[0])
    with open(source, "rb") as f, open(path, "wb") as g:
        writer = Writer(g)
        writer.start()
        ids = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data) \
                    if schema else 0
                ids[channel.id] = writer.register_channel(channel.topic,
                                                          channel.message_encoding, sid)
            for payload in edit(channel.topic, message):
                writer.add_message(ids[channel.id], message.log_time, payload,
                                   message.publish_time)
        writer.finish()
    source.unlink()
    return path


def _width(run) -> int:
    return sum(s.size for s in run[1].layout)


def _second_block(topic: str, message) -> bool:
    return topic == BLOCK_TOPIC and message.log_time == 10**9


def test_recover_refuses_a_block_written_twice(run, tmp_path, capsys):
    """Defect 1's file (one block twice): before, recover copied the duplicate."""
    src = _rewritten(run, tmp_path, "twice.mcap", lambda topic, m: [m.data] * (
        1 + _second_block(topic, m)))
    out = tmp_path / "recovered.mcap"
    assert cli.main(["recover", str(src), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (f"fjmj recover: error: {src}: block at step 1000 does not "
                                       f"continue step 2000 with {_width(run)} columns\n")
    assert not out.exists()


def test_a_recovered_file_always_loads(run, tmp_path):
    """Cut at 24 places across the file: recover either refuses (nothing to recover) or
    writes a finished file that loads, with a data section CRC, holding every block
    before the cut, bit for bit."""
    data, ref, chunks, _ = run
    block_ends = [c.chunk_start_offset + c.chunk_length for c in chunks[1:]]
    src, out = tmp_path / "cut.mcap.partial", tmp_path / "recovered.mcap"
    for cut in np.linspace(100, len(data), 24).astype(int).tolist():
        src.write_bytes(data[:cut])
        blocks = sum(end <= cut for end in block_ends)
        if blocks == 0:
            with pytest.raises(RecordingError, match=r"nothing to recover$"):
                recover(src, out)
            continue
        report = recover(src, out)
        rec = load(out)
        assert report.steps == rec.result.n_samples == 1000 * blocks, cut
        assert rec.complete and report.blocks == blocks
        body = out.read_bytes()
        data_end = body.rindex(struct.pack("<BQ", 0x0F, 4), 0, len(body) - FOOTER)
        (crc,) = struct.unpack_from("<I", body, data_end + 9)
        assert crc == zlib.crc32(body[:data_end]) != 0, cut
        for key, want in ref.result.arrays.items():
            n = rec.result.n_samples
            assert np.array_equal(rec.result.arrays[key], want[:n], equal_nan=True), key
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap.partial", "recovered.mcap"]


def test_recover_output_paths_are_one_line_errors(run, tmp_path, capsys):
    data, _, _, _ = run
    src = _write(tmp_path, data)
    for out, message in [
            (tmp_path / "missing" / "x.mcap",
             f"-o {tmp_path / 'missing' / 'x.mcap'}: the folder {tmp_path / 'missing'} does "
             "not exist"),
            (tmp_path, f"-o {tmp_path}: is a folder; give the file to write, e.g. "
                       f"{tmp_path / 'run.mcap'}"),
            (src / "x.mcap", f"-o {src / 'x.mcap'}: {src} is a file, not a folder")]:
        assert cli.main(["recover", str(src), "-o", str(out)]) == 2
        assert capsys.readouterr().err == f"fjmj recover: error: {message}\n"
    assert not (tmp_path / "missing").exists()


def _foreign(path: Path, *, encoding: str, schema: str | None, arrays=None) -> Path:
    """An MCAP written by the mcap package, not by fjmj, with a /full_rate topic."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="someone else")
        sid = 0
        if schema is not None:
            body = {"fjmj:arrays": arrays} if arrays is not None else {"type": "object"}
            sid = writer.register_schema(schema, "jsonschema", json.dumps(body).encode())
        cid = writer.register_channel(BLOCK_TOPIC, encoding, sid)
        writer.add_message(cid, log_time=0, data=b'{"speed": 3}', publish_time=0)
        writer.finish()
    return path


@pytest.mark.parametrize("case", ["json", "no schema", "fjmj encoding, other arrays"])
def test_foreign_mcap_with_a_full_rate_topic_is_refused(tmp_path, capsys, case):
    """Before: KeyError, exit 1."""
    path = tmp_path / "foreign.mcap"
    if case == "json":
        _foreign(path, encoding="json", schema="Speed")
        why = (f"its {BLOCK_TOPIC} channel is not fjmj's block log (message encoding 'json', "
               f"expected {BLOCK_ENCODING!r} with schema {BLOCK_SCHEMA!r})")
    elif case == "no schema":
        _foreign(path, encoding="cbor", schema=None)
        why = (f"its {BLOCK_TOPIC} channel is not fjmj's block log (message encoding 'cbor', "
               f"expected {BLOCK_ENCODING!r} with schema {BLOCK_SCHEMA!r})")
    else:
        _foreign(path, encoding=BLOCK_ENCODING, schema=BLOCK_SCHEMA,
                 arrays=[{"key": "speed", "shape": [], "units": ["m/s"]}])
        why = f"the {BLOCK_SCHEMA} schema has no 't' array of shape ()"
    expected = f"{path}: {why}: not an fjmj recording"
    for verb in (["plot", str(path), "--out", str(tmp_path / "f")],
                 ["view", str(path), "--save", str(tmp_path / "v.rrd")],
                 ["recover", str(path), "-o", str(tmp_path / "r.mcap")]):
        assert cli.main(verb) == 2
        assert capsys.readouterr().err == f"fjmj {verb[0]}: error: {expected}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.mcap"]


def test_a_block_of_the_wrong_size_is_refused(run, tmp_path):
    """A block message whose length disagrees with its header (the chunk's CRC is right,
    the writer was wrong): an error naming the step, not a numpy reshape error."""
    src = _rewritten(run, tmp_path, "short.mcap", lambda topic, m: [
        m.data[:-8] if _second_block(topic, m) else m.data])
    size = BLOCK_HEADER.size + 8 * 1000 * _width(run) - 8
    with pytest.raises(RecordingError) as err:
        load(src)
    assert str(err.value) == (f"{src}: the block at step 1000 holds {size} bytes, not 1000 rows "
                              f"of {_width(run)} float64 columns")


def test_plot_out_onto_a_file_is_a_one_line_error(run, tmp_path, capsys):
    src = _write(tmp_path, run[0])
    for out in (src, src / "figs"):
        assert cli.main(["plot", str(src), "--out", str(out)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"fjmj plot: error: {src}: not a folder (the figures go into a folder)",
        f"fjmj plot: error: {src / 'figs'}: cannot write the figures: Not a directory"]


def test_an_edited_scenario_text_fails_the_data_crc(run, tmp_path):
    """Metadata records carry no CRC of their own; the data-section CRC that fjmj's writer
    fills covers them: one changed digit of the recorded scenario is damage."""
    data = run[0]
    at = data.index(b"amplitude = 0.5") + len("amplitude = 0.")
    bad = data[:at] + b"7" + data[at + 1:]
    with pytest.raises(RecordingError, match=r"damaged data section at bytes 0-\d+ "
                                             r"\(CRC mismatch\)"):
        load(_write(tmp_path, bad))


def test_recover_says_how_its_input_ended(run, tmp_path, capsys):
    """Its report names the reason (issue 22, item 14: it ended in "input ended: " with
    nothing after it for a file cut at a record boundary, as a killed run leaves it), and a
    file cut right after the magic bytes is called cut, not "not an fjmj recording"."""
    data, _, chunks, _ = run
    out = tmp_path / "recovered.mcap"
    boundary = chunks[2].chunk_start_offset + chunks[2].chunk_length  # a message index next
    cases = [
        (data, "the input was complete"),
        (data[: chunks[3].chunk_start_offset], "the input ended after a whole record "
                                               "(nothing of it was cut)"),
        (data[: chunks[3].chunk_start_offset + 50],
         f"the input ended early: cut at byte {chunks[3].chunk_start_offset} of "
         f"{chunks[3].chunk_start_offset + 50}: its last record is incomplete"),
    ]
    assert boundary <= chunks[3].chunk_start_offset
    for body, tail in cases:
        src = _write(tmp_path, body, "cut.mcap.partial")
        capsys.readouterr()
        assert cli.main(["recover", str(src), "-o", str(out)]) == 0
        assert capsys.readouterr().out.endswith(f"; {tail}\n")
    src = _write(tmp_path, data[:8], "magic.mcap.partial")
    assert cli.main(["recover", str(src), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"fjmj recover: error: {src}: cut right after its MCAP magic (byte 8), before its "
        "first complete block of control steps: nothing to recover\n")


def _edit_metadata(data: bytes, key: str, old: str, new: str) -> bytes:
    """`data` with the metadata value `old` of `key` replaced by `new` (of the same length,
    so that every offset stays)."""
    assert len(old) == len(new)
    before = key.encode() + struct.pack("<I", len(old)) + old.encode()
    at = data.index(before)
    assert data.count(before) == 1
    return data[:at] + key.encode() + struct.pack("<I", len(new)) + new.encode() \
        + data[at + len(before):]


def test_foreign_metadata_is_refused_in_one_line(run, tmp_path, capsys):
    """A control_period of "nan" or a view_rate of "0" in a file's fjmj.run metadata (issue
    22, item 12: a traceback, exit 1): one line, exit 2, for load and for view --save."""
    data = run[0]
    cases = [("control_period", "0.001", "  nan", "load"),
             ("control_period", "0.001", "-0.01", "load"),
             ("view_rate", "50.0", "0.00", "view")]
    for key, old, new, where in cases:
        src = _write(tmp_path, _edit_metadata(data, key, old, new), f"{key}.mcap")
        message = (f"{src}: the fjmj.run metadata's {key} must be a finite number > 0, got "
                   f"{new!r}")
        with pytest.raises(RecordingError) as err:
            if where == "load":
                load(src, allow_damaged=True)
            else:
                from fjmj.recording.rerun.viewer import rrd_from_recording

                rrd_from_recording(load(src, allow_damaged=True), tmp_path / "x.rrd")
        assert str(err.value) == message
        capsys.readouterr()
        code = cli.main(["view", str(src), "--save", str(tmp_path / "v.rrd"),
                         "--allow-damaged"])
        err_text = capsys.readouterr().err
        assert code == 2 and err_text.endswith(f"error: {message}\n"), err_text


def test_a_damaged_file_cannot_claim_more_steps_than_its_run_had(run, tmp_path):
    """fjmj.result's n_samples edited upwards in a damaged file (issue 22, item 12: 1e14 of
    them allocated 104 PiB with --allow-damaged): at most the run's duration over its control
    period (3000 here), and never more than a run's memory budget."""
    from fjmj.recording.mcap.reader import _most_steps

    data, _, chunks, _ = run
    edited = _edit_metadata(data, "n_samples", "3000", "9999")
    damaged = _zero(edited, chunks[2].chunk_start_offset + 200)
    src = _write(tmp_path, damaged, "claims.mcap")
    with pytest.raises(RecordingError, match=r": fjmj\.result says 9999 steps, more than its "
                       r"run can hold \(3000: its duration, or the memory a run may take\)$"):
        load(src, allow_damaged=True)
    honest = _write(tmp_path, _zero(data, chunks[2].chunk_start_offset + 200), "honest.mcap")
    assert load(honest, allow_damaged=True).result.n_samples == STEPS
    assert _most_steps({"duration": "1e30", "control_period": "0.001"}, 1e-3, 200) == \
        (4 * 2**30) // (8 * 200)  # 2 684 354 steps of 200 numbers in 4 GiB, not 1e33
