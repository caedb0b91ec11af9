"""A chunked, indexed MCAP writer with a bulk message path; its bytes equal ``mcap.Writer``'s.

``mcap.Writer`` spends about 15 µs of Python per message; a recorder block holds hundreds.
`ChunkedWriter` writes the same records in the same order (header, metadata, chunks with their
message indexes, data end, summary with statistics and chunk/metadata indexes, summary offsets,
footer), with zstd chunks and CRCs, for the calls fjmj makes, and adds `add_messages`, which
takes a block's messages at once. `tests/test_recording.py` checks that both writers give the
same bytes for the same calls.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from fjmj.errors import with_filename

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_MESSAGE_FIXED = 2 + 4 + 8 + 8  # record length of a message without its data
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, records length
#: opcode, record length, start, end, uncompressed size and crc, "zstd" (length-prefixed),
#: compressed size
_CHUNK_HEAD = struct.Struct("<BQQQQII4sQ")


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _named(exc: OSError, stream) -> OSError:
    """`exc` naming the stream's file, if it has a name."""
    name = getattr(stream, "name", None)
    return with_filename(exc, name if isinstance(name, str) else None)


class ChunkedWriter:
    """Writes one MCAP file to `stream`, zstd-chunked, with every index and the statistics.

    Messages go into the open chunk; `flush` closes it (compressed, followed by its message
    indexes) and flushes the stream, so everything written so far is readable. A chunk also
    closes by itself once it exceeds `chunk_size` bytes, as with ``mcap.Writer``.
    `zstd_level` is the chunks' compression level (3, the default, is what ``mcap.Writer``
    uses: the same calls then give the same bytes).
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int, zstd_level: int = 3) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compressor = zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)  # messages per channel
        self._messages = 0
        self._start_time = self._end_time = 0
        self._chunks = 0
        self._metadata = 0
        self._position = 0  # bytes written to the stream
        self._data_crc = 0  # CRC-32 of every byte written before the data end (mcap's data CRC)
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []  # the open chunk's records, uncompressed
        self._chunk_count = 0  # their length in bytes
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._index: dict[int, list[np.ndarray]] = {}  # channel -> [(log time, offset) pairs]

    def _write(self, data: bytes) -> None:
        try:
            self._stream.write(data)
        except OSError as exc:
            raise _named(exc, self._stream) from None
        self._position += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    def start(self, *, profile: str, library: str) -> None:
        """The magic bytes and the header record."""
        self._write(MCAP0_MAGIC)
        self._write(_record_bytes(Header(profile, library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (outside any chunk), indexed in the summary."""
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._position, length=len(record),
                                                    name=name))
        self._metadata += 1
        self._write(record)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema (written into the open chunk and repeated in the summary); its id."""
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._schemas[schema_id] = schema
        self._append(_record_bytes(schema))
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A channel (written into the open chunk and repeated in the summary); its id."""
        channel_id = len(self._channels) + 1
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=metadata or {})
        self._channels[channel_id] = channel
        self._append(_record_bytes(channel))
        return channel_id

    def _append(self, record: bytes) -> None:
        self._parts.append(record)
        self._chunk_count += len(record)
        if self._chunk_count > self._chunk_size:
            self._finish_chunk()

    def add_message(self, channel_id: int, *, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """One message (log and publish time may differ here)."""
        self._add(np.array([channel_id]), np.array([log_time], dtype=np.uint64),
                  np.array([publish_time], dtype=np.uint64), [data],
                  np.array([sequence], dtype=np.uint32))

    def add_messages(self, channels: np.ndarray, log_times: np.ndarray, datas: list[bytes],
                     sequences: np.ndarray | None = None) -> None:
        """Messages in this order, each published at its log time (ns); `channels`,
        `log_times` and `sequences` (default 0) are integer arrays, one entry per message."""
        channels = np.asarray(channels, dtype=np.int64)
        log_times = np.asarray(log_times, dtype=np.uint64)
        if sequences is None:
            sequences = np.zeros(len(datas), dtype=np.uint32)
        self._add(channels, log_times, log_times, datas, np.asarray(sequences, dtype=np.uint32))

    def _add(self, channels: np.ndarray, log_times: np.ndarray, publish_times: np.ndarray,
             datas: list[bytes], sequences: np.ndarray) -> None:
        count = len(datas)
        if count == 0:
            return
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=count) + 9 + _MESSAGE_FIXED
        ends = np.cumsum(sizes)
        done = 0
        while done < count:
            # mcap.Writer closes the chunk right after the message that takes it past
            # chunk_size; find that message (if any) in what is left.
            base = self._chunk_count - (ends[done - 1] if done else 0)
            over = np.flatnonzero(base + ends[done:] > self._chunk_size)
            last = done + int(over[0]) if over.size else count - 1
            part = slice(done, last + 1)
            self._add_to_chunk(channels[part], log_times[part], publish_times[part],
                               datas[part], sequences[part], sizes[part])
            if over.size:
                self._finish_chunk()
            done = last + 1

    def _add_to_chunk(self, channels, log_times, publish_times, datas, sequences, sizes) -> None:
        offsets = self._chunk_count + np.cumsum(sizes) - sizes
        lo, hi = int(log_times.min()), int(log_times.max())
        if self._chunk_messages == 0:
            self._chunk_start, self._chunk_end = lo, hi
        else:
            self._chunk_start = min(self._chunk_start, lo)
            self._chunk_end = max(self._chunk_end, hi)
        if self._messages == 0:
            self._start_time, self._end_time = lo, hi
        else:
            self._start_time = min(self._start_time, lo)
            self._end_time = max(self._end_time, hi)
        # Channels in the order of their first message, as the per-message writer sees them.
        ids, first, counts = np.unique(channels, return_index=True, return_counts=True)
        for j in np.argsort(first, kind="stable").tolist():
            cid = int(ids[j])
            mask = channels == cid
            pairs = np.empty((int(counts[j]), 2), dtype="<u8")
            pairs[:, 0] = log_times[mask]
            pairs[:, 1] = offsets[mask]
            self._index.setdefault(cid, []).append(pairs)
            self._counts[cid] += int(counts[j])
        heads = map(_MESSAGE.pack, [int(Opcode.MESSAGE)] * len(datas),
                    (sizes - 9).tolist(), channels.tolist(), sequences.tolist(),
                    log_times.tolist(), publish_times.tolist())
        parts = self._parts
        for head, data in zip(heads, datas, strict=True):
            parts.append(head)
            parts.append(data)
        self._chunk_count += int(sizes.sum())
        self._chunk_messages += len(datas)
        self._messages += len(datas)

    def _finish_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        self._chunks += 1
        data = b"".join(self._parts)
        compressed = self._compressor.compress(data)
        # The Chunk record (as mcap.records.Chunk writes it), without copying the data.
        head = _CHUNK_HEAD.pack(int(Opcode.CHUNK), _CHUNK_HEAD.size - 9 + len(compressed),
                                self._chunk_start, self._chunk_end, len(data),
                                zlib.crc32(data), 4, b"zstd", len(compressed))
        start = self._position
        self._write(head)
        self._write(compressed)
        record_length = len(head) + len(compressed)
        index_start = self._position
        offsets, pieces, length = {}, [], 0
        for cid, arrays in self._index.items():
            pairs = arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
            body = pairs.tobytes()
            offsets[cid] = index_start + length
            pieces.append(_INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), 6 + len(body), cid,
                                           len(body)))
            pieces.append(body)
            length += 9 + 6 + len(body)
        self._write(b"".join(pieces))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=start, chunk_length=record_length, message_index_offsets=offsets,
            message_index_length=length, compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._reset_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream."""
        self._finish_chunk()
        try:
            self._stream.flush()
        except OSError as exc:
            raise _named(exc, self._stream) from None

    def finish(self) -> None:
        """Close the open chunk and write the data end, the summary and the footer (the
        stream stays open)."""
        self._finish_chunk()
        self._write(_record_bytes(DataEnd(self._data_crc)))
        summary_start = self._position
        builder = RecordBuilder()
        groups = []

        def group(opcode: Opcode, records) -> None:
            begin = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=builder.count - begin))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self._counts, chunk_count=self._chunks,
            message_count=self._messages, metadata_count=self._metadata,
            message_start_time=self._start_time, message_end_time=self._end_time,
            schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + builder.count
        for offset in groups:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offsets_start), crc)
        self._write(summary)
        self._write(_record_bytes(Footer(summary_start=summary_start,
                                         summary_offset_start=offsets_start,
                                         summary_crc=crc)))
        self._write(MCAP0_MAGIC)
