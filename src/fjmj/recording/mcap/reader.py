"""Read fjmj MCAP files back into arrays, check their integrity, and recover a killed run's file.

The reader walks the file record by record, so it reads a finished file and a ``.partial``
one alike, and checks what MCAP lets it check: every chunk's CRC (and that it decompresses to
its stated size), the summary's CRC and the data section's CRC where the file has them. It
tells two kinds of trouble apart:

* a **cut tail**: the last record runs past the end of the file and no valid record follows
  (a killed run's ``.partial``, or a copy cut short). Everything before the cut is kept; the
  recording is not `Recording.complete`.
* **damage**: a whole record that fails its CRC or does not decode, anywhere in a finished
  file or with valid records after it in a partial one. `load` raises a `RecordingError`
  naming the byte range, unless called with ``allow_damaged=True``: then the damaged records
  are skipped and listed (`Recording.damaged`), with the control steps lost with them
  (`Recording.lost_steps`, NaN in the arrays).

`recover` writes only files that `load` reads: it refuses damage and files with no complete
block, writes to a temporary name and renames it once it has read the copy back.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import tempfile
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from fjmj.errors import UserError, check_output_path, one_line, umask
from fjmj.recording import columns
from fjmj.recording.mcap.recorder import (
    BLOCK_ENCODING,
    BLOCK_HEADER,
    BLOCK_SCHEMA,
    BLOCK_TOPIC,
    CHUNK_SIZE,
)
from fjmj.runner import RunResult, Status, Violation, allocate


class RecordingError(UserError, ValueError):
    """A file that is not an fjmj recording (or not MCAP at all), or a damaged one: one line."""


@dataclass(frozen=True)
class Damage:
    """Bytes of a file that failed their check and were not read.

    Attributes:
        start: offset of the first damaged byte.
        stop: offset just past the last damaged byte.
        what: what was there: "chunk", "message index", "record", "summary" or "data
            section".
        reason: what failed, e.g. "CRC mismatch".
    """

    start: int
    stop: int
    what: str
    reason: str

    def __str__(self) -> str:
        return f"damaged {self.what} at bytes {self.start}-{self.stop - 1} ({self.reason})"


_RECORD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size and crc, compression length
_FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary start, offsets start, crc
_OPCODES = frozenset(int(op) for op in Opcode)
#: Where a resynchronising scan may find the next record after damage: (marker, offset of the
#: record's start from the marker). A chunk's compression name sits 37 bytes into the record,
#: an fjmj metadata record's name 13 bytes.
_MARKERS = ((b"\x04\x00\x00\x00zstd", 37), (b"\x03\x00\x00\x00lz4", 37), (b"fjmj.", 13),
            (_RECORD.pack(Opcode.DATA_END, 4), 0))


class _Cut(Exception):
    """The record runs past the end of the file."""


class _Bad(Exception):
    """The record fails its check; the text says how. `framed`: its opcode is known and its
    length ends inside the file (so the next record may start where it ends)."""

    def __init__(self, reason: str, *, framed: bool = True) -> None:
        super().__init__(reason)
        self.framed = framed


class _Body(ReadDataStream):
    """A record's bytes; reading past their end is an error, not a short read."""

    def __init__(self, data) -> None:
        super().__init__(BytesIO(data))
        self.size = len(data)

    def read(self, length: int) -> bytes:
        if self.count + length > self.size:
            raise _Bad("a field runs past the end of its record")
        return super().read(length)


@dataclass
class _Index:
    """(log time, offset in the chunk) of messages by channel: what a chunk holds, or what a
    message index record after it says it holds."""

    pairs: dict[int, list[tuple[int, int]]]
    chunk: bool  # the chunk's own (else a message index record's)


def _chunk_records(body: memoryview) -> list:
    """The schemas, channels and messages of a chunk record's body, after checking it, and
    their `_Index`."""
    try:
        _, _, size, crc, name_length = _CHUNK.unpack_from(body, 0)
        compression = bytes(body[_CHUNK.size : _CHUNK.size + name_length]).decode()
        at = _CHUNK.size + name_length
        (length,) = struct.unpack_from("<Q", body, at)
    except (struct.error, UnicodeDecodeError):
        raise _Bad("unreadable chunk header") from None
    payload = body[at + 8 :]
    if len(payload) != length:
        raise _Bad(f"chunk data of {length} bytes in a record that holds {len(payload)}")
    if compression == "zstd":
        try:  # a stream decompressor: a damaged size field allocates nothing
            data = zstandard.ZstdDecompressor().decompressobj().decompress(payload)
        except zstandard.ZstdError:
            raise _Bad("undecodable zstd data") from None
    elif compression == "":
        data = bytes(payload)
    elif compression == "lz4":
        try:
            import lz4.frame

            data = lz4.frame.decompress(bytes(payload))
        except ImportError:
            raise RecordingError("lz4-compressed chunks need the lz4 package") from None
        except RuntimeError:
            raise _Bad("undecodable lz4 data") from None
    else:
        raise _Bad(f"unknown chunk compression {compression[:20]!r}")
    if len(data) != size:
        raise _Bad(f"decompresses to {len(data)} bytes, not {size}")
    if crc and zlib.crc32(data) != crc:
        raise _Bad("CRC mismatch")
    view, out, pos, index = memoryview(data), [], 0, _Index({}, chunk=True)
    while pos < len(data):
        if pos + _RECORD.size > len(data):
            raise _Bad("a record runs past the end of its chunk")
        opcode, length = _RECORD.unpack_from(data, pos)
        offset, start, pos = pos, pos + _RECORD.size, pos + _RECORD.size + length
        if pos > len(data):
            raise _Bad("a record runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE.size:
                raise _Bad("a message shorter than its header")
            channel, sequence, log, publish = _MESSAGE.unpack_from(data, start)
            out.append(Message(channel_id=channel, sequence=sequence, log_time=log,
                               publish_time=publish, data=bytes(view[start + _MESSAGE.size:pos])))
            index.pairs.setdefault(channel, []).append((log, offset))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(_Body(view[start:pos])))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(_Body(view[start:pos])))
    out.append(index)
    return out


_READERS = {Opcode.METADATA: Metadata.read, Opcode.SCHEMA: Schema.read,
            Opcode.CHANNEL: Channel.read, Opcode.FOOTER: Footer.read,
            Opcode.DATA_END: DataEnd.read, Opcode.HEADER: Header.read,
            Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.METADATA_INDEX: MetadataIndex.read,
            Opcode.STATISTICS: Statistics.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read}


def _record(data: bytes, pos: int) -> tuple[int, list]:
    """(end offset, the records it holds) of the record at `pos`.

    Raises:
        _Cut: the record runs past the end of the file.
        _Bad: the record is whole but fails its check.
    """
    if pos + _RECORD.size > len(data):
        raise _Cut
    opcode, length = _RECORD.unpack_from(data, pos)
    if opcode not in _OPCODES and opcode < 0x80:  # 0x80-0xff: user records, skipped
        raise _Bad(f"unknown record opcode 0x{opcode:02x}", framed=False)
    end = pos + _RECORD.size + length
    if end > len(data):
        raise _Cut
    body = memoryview(data)[pos + _RECORD.size : end]
    try:
        if opcode == Opcode.CHUNK:
            return end, _chunk_records(body)
        if opcode == Opcode.MESSAGE:  # outside a chunk (an unchunked file)
            if length < _MESSAGE.size:
                raise _Bad("a message shorter than its header")
            return end, [Message.read(_Body(body), length)]
        if opcode == Opcode.MESSAGE_INDEX:  # checked against its chunk by `_scan`
            if length < 6 or struct.unpack_from("<I", body, 2)[0] != length - 6 \
                    or (length - 6) % 16:
                raise _Bad("inconsistent message index")
            (channel,) = struct.unpack_from("<H", body, 0)
            pairs = list(struct.iter_unpack("<QQ", body[6:]))
            return end, [_Index({channel: pairs}, chunk=False)]
        if opcode in _READERS:
            return end, [_READERS[opcode](_Body(body))]
    except (UnicodeDecodeError, struct.error):
        raise _Bad(f"undecodable {Opcode(opcode).name.lower()} record") from None
    return end, []


def _parses(data: bytes, pos: int) -> bool:
    """Whether a valid record starts at `pos` (or the file ends there)."""
    if pos == len(data):
        return True
    try:
        _record(data, pos)
    except (_Cut, _Bad):
        return False
    return True


def _resync(data: bytes, start: int, known: tuple[int, ...]) -> int | None:
    """The first offset from `start` on where a valid record starts: a chunk, an fjmj
    metadata record, the data end, or one of the `known` offsets (summary, footer)."""
    best = None
    for marker, back in _MARKERS:
        at = data.find(marker, start + back)
        while at != -1 and (best is None or at - back < best):
            if _parses(data, at - back):
                best = at - back
                break
            at = data.find(marker, at + 1)
    for pos in known:
        if start <= pos and (best is None or pos < best) and _parses(data, pos):
            best = pos
    return best


def _trailing_footer(data: bytes) -> tuple[int, Footer] | None:
    """(offset, record) of the footer a finished file ends with, else None."""
    pos = len(data) - len(MCAP0_MAGIC) - _FOOTER
    if pos < len(MCAP0_MAGIC) or data[-len(MCAP0_MAGIC):] != MCAP0_MAGIC:
        return None
    if _RECORD.unpack_from(data, pos) != (Opcode.FOOTER, _FOOTER - _RECORD.size):
        return None
    footer = Footer.read(_Body(data[pos + _RECORD.size : pos + _FOOTER]))
    if footer.summary_start > pos:
        return None
    return pos, footer


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete: bool = False  # the footer was reached
    stopped: str = ""  # where and why the scan stopped early, if it did
    damaged: list[Damage] = field(default_factory=list)
    read_before: list[int] = field(default_factory=list)  # messages read before each damage
    chunk: _Index | None = None  # what the last chunk held (None after damage)


def _scan(path: Path) -> _Scan:
    """Every intact record of the file, the damage found and where a cut tail begins.

    Raises:
        RecordingError: the file cannot be read or is not MCAP.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None
    if data[: len(MCAP0_MAGIC)] != MCAP0_MAGIC:
        raise RecordingError(f"{path}: not a readable MCAP file (no MCAP magic bytes at "
                             "its start)")
    out = _Scan()
    tail = _trailing_footer(data)
    known: tuple[int, ...] = ()
    skip_summary = None  # (start, footer offset) of a summary that fails its CRC
    if tail is not None:
        footer_pos, footer = tail
        known = (footer_pos,) if not footer.summary_start else (footer.summary_start,
                                                                footer_pos)
        if footer.summary_start and footer.summary_crc and footer.summary_crc != zlib.crc32(
                memoryview(data)[footer.summary_start : footer_pos + _FOOTER - 4]):
            skip_summary = (footer.summary_start, footer_pos)
    pos = len(MCAP0_MAGIC)
    if len(data) == pos:
        out.stopped = f"cut right after its MCAP magic (byte {pos})"
    while pos < len(data) and not out.complete:
        if skip_summary is not None and pos == skip_summary[0]:
            out.damaged.append(Damage(*skip_summary, "summary", "CRC mismatch"))
            out.read_before.append(len(out.messages))
            pos = skip_summary[1]
            continue
        try:
            end, records = _record(data, pos)
        except (_Cut, _Bad) as exc:
            bad = isinstance(exc, _Bad)
            end = pos + _RECORD.size + _RECORD.unpack_from(data, pos)[1] if bad else 0
            if bad and exc.framed and _parses(data, end):
                resume = end
            else:
                resume = _resync(data, pos + 1, known)
            if resume is None:  # nothing valid follows: a cut tail
                out.stopped = (f"cut at byte {pos} of {len(data)}"
                               + (f" ({exc})" if bad else ": its last record is incomplete"))
                break
            what = "chunk" if data[pos] == Opcode.CHUNK else "record"
            out.damaged.append(Damage(pos, resume, what, str(exc) if bad else
                                      "record length runs into the next record"))
            out.read_before.append(len(out.messages))
            out.chunk = None
            pos = resume
            continue
        trouble = _take(out, records, data, pos, end)
        if trouble is not None:
            out.damaged.append(trouble)
            out.read_before.append(len(out.messages) if trouble.start else 0)
        pos = end
    return out


def _take(out: _Scan, records: list, data: bytes, pos: int, end: int) -> Damage | None:
    """Add the contents of the record at `pos` to `out`; the damage they show, if any."""
    for record in records:
        if isinstance(record, Message):
            out.messages.append(record)
        elif isinstance(record, _Index):
            if record.chunk:
                out.chunk = record
                continue
            ((channel, pairs),) = record.pairs.items()
            if out.chunk is not None and sorted(pairs) != sorted(out.chunk.pairs.get(channel,
                                                                                     [])):
                return Damage(pos, end, "message index",
                              f"channel {channel}'s does not match its chunk")
        elif isinstance(record, Schema | Channel):
            table = out.schemas if isinstance(record, Schema) else out.channels
            if table.setdefault(record.id, record) != record:
                return Damage(pos, end, "record", f"{type(record).__name__.lower()} "
                              f"{record.id} differs from the one read before")
        elif isinstance(record, Metadata):
            out.metadata.append(record)
        elif isinstance(record, Footer):
            out.complete = True
        elif isinstance(record, DataEnd) and record.data_section_crc and not out.damaged \
                and record.data_section_crc != zlib.crc32(memoryview(data)[:pos]):
            return Damage(0, pos, "data section", "CRC mismatch")
    return None


def _describe(damaged: list[Damage]) -> str:
    """The first damaged range (and how many more)."""
    more = len(damaged) - 1
    return str(damaged[0]) + (f" and {more} more damaged range{'s' * (more > 1)}"
                              if more else "")


def _steps(ranges: tuple[tuple[int, int], ...]) -> str:
    shown = ", ".join(f"{a}-{b - 1}" for a, b in ranges[:3])
    return shown + (f" and {len(ranges) - 3} more ranges" if len(ranges) > 3 else "")


@dataclass(frozen=True, eq=False)
class Recording:
    """A run read back from an MCAP file.

    Attributes:
        path: the file read.
        result: arrays bit-identical to the run's (NaN for `lost_steps`); status from the file.
        metadata: MCAP metadata records by name.
        complete: False for a partial file (a killed run, or a copy cut short).
        layout: column layout of the block channel.
        damaged: the damaged byte ranges skipped (only with ``allow_damaged=True``).
        lost_steps: control steps [start, stop) lost with them.
        lost_after: with damage after the last readable block in a file that does not say
            how many steps the run had (a partial one): steps from this one on may have been
            lost too; else None.
    """

    path: Path
    result: RunResult
    metadata: dict[str, dict[str, str]]
    complete: bool
    layout: list[columns.ArraySpec]
    damaged: tuple[Damage, ...] = ()
    lost_steps: tuple[tuple[int, int], ...] = ()
    lost_after: int | None = None

    @property
    def scenario_text(self) -> str:
        """The scenario TOML the run was made from."""
        return self.metadata.get("fjmj.scenario", {}).get("text", "")

    @property
    def overrides(self) -> list[str]:
        """The run's ``--set`` assignments, in order (applied on top of `scenario_text`)."""
        return json.loads(self.metadata.get("fjmj.scenario", {}).get("overrides", "[]"))

    @property
    def controller_table(self) -> dict | None:
        """The controller table that replaced the file's (a ``fjmj bench`` entry), or None."""
        return json.loads(self.metadata.get("fjmj.scenario", {}).get("controller_table",
                                                                     "null"))

    def scenario(self):
        """The scenario that was run: `scenario_text` with the run's overrides and controller
        table (a plug-in controller is imported again by its ``module:factory``).

        Raises:
            ScenarioError: the recorded text no longer loads (e.g. a later fjmj refuses it).
        """
        from fjmj.scenario import loads

        kind = self.metadata.get("fjmj.run", {}).get("controller", "")
        plugin = kind if ":" in kind else None
        return loads(self.scenario_text, file=f"{self.path} (recorded scenario)",
                     overrides=self.overrides, controller=self.controller_table, plugin=plugin)

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.metadata.get("fjmj.scenario", {}).get("name", self.path.stem)

    @property
    def damage_note(self) -> str:
        """One line on what was skipped ("" for an undamaged file)."""
        if not self.damaged:
            return ""
        lost = [f"lost steps {_steps(self.lost_steps)} of {self.result.n_samples} (NaN)"]
        if not self.lost_steps:
            lost = [] if self.lost_after is not None else ["no control step lost"]
        if self.lost_after is not None:
            lost.append(f"lost any steps from {self.lost_after} on")
        return f"{self.path}: skipped {_describe(list(self.damaged))}; {'; '.join(lost)}"


def _block_layout(path: Path, scan: _Scan) -> tuple[Channel, list[columns.ArraySpec]]:
    """The block channel and its column layout, checked against what fjmj records.

    Raises:
        RecordingError: no block channel, or one that fjmj did not write.
    """
    ids = sorted(cid for cid, ch in scan.channels.items() if ch.topic == BLOCK_TOPIC)
    if not ids:
        if scan.damaged:
            raise RecordingError(f"{path}: no {BLOCK_TOPIC} channel outside the "
                                 f"{_describe(scan.damaged)}")
        if scan.stopped:
            raise RecordingError(f"{path}: {scan.stopped}, before its {BLOCK_TOPIC} channel: "
                                 "no control step to read")
        raise RecordingError(f"{path}: no {BLOCK_TOPIC} channel: not an fjmj recording")
    channel = scan.channels[ids[0]]
    schema = scan.schemas.get(channel.schema_id)
    if channel.message_encoding != BLOCK_ENCODING or schema is None \
            or schema.name != BLOCK_SCHEMA:
        raise RecordingError(
            f"{path}: its {BLOCK_TOPIC} channel is not fjmj's block log (message encoding "
            f"{channel.message_encoding[:40]!r}, expected {BLOCK_ENCODING!r} with schema "
            f"{BLOCK_SCHEMA!r}): not an fjmj recording")
    try:
        layout = [columns.ArraySpec(str(a["key"]), tuple(int(s) for s in a["shape"]),
                                    tuple(str(u) for u in a["units"]))
                  for a in json.loads(schema.data)["fjmj:arrays"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{path}: unreadable {BLOCK_SCHEMA} schema "
                             f"({type(exc).__name__}): not an fjmj recording") from None
    shapes = {s.key: s.shape for s in layout}
    n = shapes.get("u", (0,))[0] if len(shapes.get("u", ())) == 1 else 0
    for key, arr in allocate(0, max(n, 1), {}).items():
        if shapes.get(key) != arr.shape[1:] or n < 1:
            raise RecordingError(f"{path}: the {BLOCK_SCHEMA} schema has no {key!r} array of "
                                 f"shape {arr.shape[1:]}: not an fjmj recording")
    if any(len(s.units) != s.size for s in layout):
        raise RecordingError(f"{path}: the {BLOCK_SCHEMA} schema gives the wrong number of "
                             "units for an array: not an fjmj recording")
    return channel, layout


def _outcome(path: Path, meta: dict[str, dict[str, str]], steps: int):
    """(status, message, violation, wall time) from the fjmj.result record."""
    res = meta.get("fjmj.result")
    if res is None:
        return (Status.INTERRUPTED,
                f"recording ends after {steps} steps (run killed or still running)", None,
                float("nan"))
    try:
        viol = json.loads(res.get("violation", "null"))
        return (Status(res["status"]), res["message"],
                None if viol is None else Violation(**viol),
                float(res.get("wall_time", "nan")))
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{path}: unreadable fjmj.result metadata "
                             f"({type(exc).__name__})") from None


def _recording(path: Path, scan: _Scan, *, allow_damaged: bool) -> Recording:
    """The `Recording` of a scanned file (see `load`)."""
    if scan.damaged and not allow_damaged:
        raise RecordingError(f"{path}: {_describe(scan.damaged)}; load(..., allow_damaged=True)"
                             " / --allow-damaged skips it")
    channel, layout = _block_layout(path, scan)
    width = sum(s.size for s in layout)
    blocks, lost, expected, last = [], [], 0, -1
    for index, msg in enumerate(scan.messages):
        if msg.channel_id != channel.id:
            continue
        last = index
        if len(msg.data) < BLOCK_HEADER.size:
            raise RecordingError(f"{path}: a {BLOCK_TOPIC} message of {len(msg.data)} bytes, "
                                 "shorter than its header")
        start, rows, cols = BLOCK_HEADER.unpack_from(msg.data)
        if cols != width or len(msg.data) != BLOCK_HEADER.size + 8 * rows * cols:
            raise RecordingError(f"{path}: the block at step {start} holds {len(msg.data)} "
                                 f"bytes, not {rows} rows of {width} float64 columns")
        if start != expected:
            if not (scan.damaged and start > expected):
                raise RecordingError(f"{path}: block at step {start} does not continue step "
                                     f"{expected} with {width} columns")
            lost.append((expected, start))
        blocks.append((start, msg.data))
        expected = start + rows
    meta = {m.name: dict(m.metadata) for m in scan.metadata}
    total = expected
    said = meta.get("fjmj.result", {}).get("n_samples")
    run = meta.get("fjmj.run", {})
    dt = metadata_number(path, run, "control_period", "nan")
    if said is not None and said != str(expected):
        if not (scan.damaged and said.isdigit() and int(said) > expected):
            raise RecordingError(f"{path}: the blocks cover {expected} steps but fjmj.result "
                                 f"says {said[:20]}")
        total = int(said)
        most = _most_steps(run, dt, width)
        if total > most:  # an edited or damaged count: never allocate for it
            raise RecordingError(f"{path}: fjmj.result says {said[:20]} steps, more than its "
                                 f"run can hold ({most}: its duration, or the memory a run "
                                 "may take)")
        lost.append((expected, total))
    # Damage after the last block, in a file that does not say how many steps it had: the
    # steps from `total` on may have been in it.
    open_end = said is None and any(n > last for n in scan.read_before)
    data = np.full((width, total), np.nan)
    for start, payload in blocks:
        block = np.frombuffer(payload, dtype="<f8", offset=BLOCK_HEADER.size).reshape(width, -1)
        data[:, start : start + block.shape[1]] = block
    status, message, violation, wall = _outcome(path, meta, total)
    result = RunResult(status=status, message=message, plant=run.get("plant", "mujoco"),
                       n_samples=total, dt=dt, wall_time=wall, violation=violation,
                       arrays=columns.unflatten(data, layout))
    return Recording(path=path, result=result, metadata=meta, complete=scan.complete,
                     layout=layout, damaged=tuple(scan.damaged), lost_steps=tuple(lost),
                     lost_after=total if open_end else None)


def metadata_number(path: Path, run: dict, key: str, default: str) -> float:
    """The fjmj.run metadata's `key` as a finite number > 0 (`default` when absent, NaN
    allowed only as that default: an older file without it).

    Raises:
        RecordingError: unreadable, or not finite and > 0.
    """
    text = run.get(key, default)
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = None
    if key not in run and text == default:
        return value
    if value is None or not (math.isfinite(value) and value > 0):
        raise RecordingError(f"{path}: the fjmj.run metadata's {key} must be a finite number "
                             f"> 0, got {one_line(repr(text), 40)}")
    return value


def _most_steps(run: dict, dt: float, width: int) -> int:
    """The most control steps a run of this file's metadata can have had: its duration over
    its control period (when both are known), and at most what `scenario.MAX_RUN_BYTES`
    holds at `width` numbers a step."""
    from fjmj.scenario import MAX_RUN_BYTES

    most = MAX_RUN_BYTES // (8 * max(width, 1))
    try:
        duration = float(run["duration"])
        if math.isfinite(duration) and duration > 0 and math.isfinite(dt) and dt > 0:
            most = min(most, round(duration / dt))
    except (KeyError, TypeError, ValueError):
        pass
    return most


def load(path: str | Path, *, allow_damaged: bool = False) -> Recording:
    """Read an fjmj MCAP (finished or partial) into a `Recording`.

    A cut tail (a killed run) is not an error: everything before it is read. Damage is.

    Args:
        path: the .mcap or .mcap.partial file.
        allow_damaged: skip damaged records instead of raising; `Recording.damaged` and
            `Recording.lost_steps` say what was skipped.

    Raises:
        RecordingError: the file cannot be read, is not an fjmj recording, is inconsistent
            (e.g. a block that does not continue the previous one), or is damaged (unless
            `allow_damaged`); the message names the damaged byte range.
    """
    path = Path(path)
    return _recording(path, _scan(path), allow_damaged=allow_damaged)


@dataclass(frozen=True)
class RecoverReport:
    """What `recover` kept.

    Attributes:
        messages: messages written to the output.
        blocks: full-rate blocks among them.
        steps: control steps covered by those blocks.
        complete: the input was already a finished file.
        stopped: where and why reading the input stopped early ("" if it did not).
    """

    messages: int
    blocks: int
    steps: int
    complete: bool
    stopped: str


def recover(src: str | Path, dst: str | Path) -> RecoverReport:
    """Copy every intact record of `src` (e.g. a killed run's .partial) into a valid, indexed
    MCAP `dst`: schemas, channels, messages in file order, and metadata.

    The copy is written to a temporary name beside `dst`, read back with `load`, and renamed
    to `dst` only then; it carries a data section CRC.

    Raises:
        RecordingError: `src` is unreadable, not an fjmj recording, damaged (recover restores
            a cut tail, not damage), or holds no complete block; or `dst` is the input, a
            folder, in a missing folder or unwritable.
    """
    src, dst = Path(src), check_output_path(dst, "-o", example="run.mcap")
    if src.resolve() == dst.resolve():
        raise RecordingError(f"{dst}: the output must differ from the input")
    scan = _scan(src)
    if scan.damaged:
        raise RecordingError(f"{src}: {_describe(scan.damaged)}; recover restores a cut tail, "
                             "not damage (plot/view --allow-damaged read around it)")
    early = f"{src}: {scan.stopped or 'it ends'}, before its first complete block of " \
            "control steps: nothing to recover"
    if scan.stopped and not any(c.topic == BLOCK_TOPIC for c in scan.channels.values()):
        raise RecordingError(early)
    steps = _recording(src, scan, allow_damaged=False).result.n_samples
    if steps == 0:
        raise RecordingError(early)
    block_channel = {cid for cid, c in scan.channels.items() if c.topic == BLOCK_TOPIC}
    blocks = sum(msg.channel_id in block_channel for msg in scan.messages)
    try:
        fd, name = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp")
    except OSError as exc:
        raise RecordingError(f"{dst}: cannot write in {dst.parent}: {exc.strerror}") from None
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as stream:
            _copy(scan, stream, src=src, steps=steps)
            stream.flush()
            os.fchmod(stream.fileno(), 0o666 & ~umask())  # the usual mode, not mkstemp's 0600
            os.fsync(stream.fileno())
        again = load(tmp)
        if again.result.n_samples != steps:  # pragma: no cover - a bug in _copy
            raise RecordingError(f"{src}: the recovered copy reads back {again.result.n_samples}"
                                 f" steps, not {steps}; nothing written")
        os.replace(tmp, dst)
    except OSError as exc:
        raise RecordingError(f"{dst}: cannot write: {exc.strerror}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return RecoverReport(messages=len(scan.messages), blocks=blocks, steps=steps,
                         complete=scan.complete, stopped=scan.stopped)


def _copy(scan: _Scan, stream, *, src: Path, steps: int) -> None:
    """Write the scanned records as one indexed MCAP (with a data section CRC)."""
    writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                    enable_data_crcs=True)
    writer.start(profile="", library="fjmj recover")
    schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                  for sid, s in scan.schemas.items()}
    channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                schema_ids.get(c.schema_id, 0), c.metadata)
                   for cid, c in scan.channels.items()}
    for msg in scan.messages:
        if msg.channel_id not in channel_ids:  # a message on no channel: nothing reads it
            continue
        writer.add_message(channel_ids[msg.channel_id], log_time=msg.log_time, data=msg.data,
                           publish_time=msg.publish_time, sequence=msg.sequence)
    for meta in scan.metadata:
        writer.add_metadata(meta.name, dict(meta.metadata))
    if not any(m.name == "fjmj.result" for m in scan.metadata):
        writer.add_metadata("fjmj.recovered", {"from": str(src), "steps": str(steps),
                                               "stopped": scan.stopped})
    writer.finish()
