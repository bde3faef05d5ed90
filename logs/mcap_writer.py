"""An MCAP writer for the recorder's hot path: chunked, zstd, message indexes, full summary.

The ``mcap`` library's ``Writer`` builds every record field by field in
Python (about 8 µs a message here, most of the log writer's time). This one
writes the same file structure with one ``struct`` call per message: data
section ``Header``, then ``Schema``/``Channel`` records as registered,
``Metadata`` and ``Attachment`` records where added, and zstd ``Chunk``
records each followed by its ``Message Index`` records; at :meth:`finish`,
``Data End`` and the summary (schemas, channels, statistics, chunk,
attachment and metadata indexes, summary offsets) and the footer with the
summary CRC. The mcap library's strict reader, ``rerun mcap convert`` and
:mod:`logs.reader` read it (``tests/logs``).

Record layouts follow the MCAP specification (https://mcap.dev/spec):
little-endian integers, strings and byte arrays length-prefixed (``uint32``;
chunk records and attachment data ``uint64``), maps and arrays prefixed
with their length in bytes. Channel and schema ids count from 1, as the
mcap library assigns them.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import zstandard

from logs.mcap_format import (
    MAGIC,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
    RECORD_HEAD,
    U16,
    U32,
    U64,
)

#: zstd level of the chunks (the mcap library's default, 3).
ZSTD_LEVEL = 3

#: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - RECORD_HEAD.size
_ID_U64 = struct.Struct("<HQ")


def _record(opcode: int, content: bytes) -> bytes:
    return RECORD_HEAD.pack(opcode, len(content)) + content


def _string(value: str) -> bytes:
    data = value.encode("utf-8")
    return U32.pack(len(data)) + data


def _string_map(values: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in values.items())
    return U32.pack(len(body)) + body


def _id_map(values: dict[int, int]) -> bytes:
    body = b"".join(_ID_U64.pack(k, v) for k, v in values.items())
    return U32.pack(len(body)) + body


class McapWriter:
    """Writes one MCAP file to ``stream`` (opened for binary writing, positioned at 0).

    Call :meth:`start` first and :meth:`finish` last; :meth:`flush` closes
    the chunk in progress and flushes the stream, so everything added so
    far is readable from the file. Not thread-safe: one thread writes.
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 256 * 1024) -> None:
        self._stream = stream
        self._offset = 0
        self._chunk_size = int(chunk_size)
        self._compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._attachment_count = 0
        self._metadata_count = 0
        self._chunk_count = 0
        self._new_chunk()

    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._chunk_bytes = 0
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._indexes: dict[int, list[int]] = {}

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    # ------------------------------------------------------------ data section
    def start(self, *, profile: str = "", library: str = "") -> None:
        """The magic and the ``Header`` record."""
        self._write(MAGIC)
        self._write(_record(OP_HEADER, _string(profile) + _string(library)))

    def register_schema(self, *, name: str, encoding: str, data: bytes) -> int:
        """Write a ``Schema`` record; its id (from 1)."""
        schema_id = len(self._schemas) + 1
        record = _record(OP_SCHEMA, U16.pack(schema_id) + _string(name) + _string(encoding) + U32.pack(len(data)) + data)
        self._schemas.append(record)
        self._write(record)
        return schema_id

    def register_channel(
        self, *, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        """Write a ``Channel`` record; its id (from 1)."""
        channel_id = len(self._channels) + 1
        content = (
            U16.pack(channel_id) + U16.pack(schema_id) + _string(topic) + _string(message_encoding)
            + _string_map(metadata or {})
        )
        record = _record(OP_CHANNEL, content)
        self._channels.append(record)
        self._channel_counts[channel_id] = 0
        self._write(record)
        return channel_id

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a ``Metadata`` record (outside any chunk) and index it."""
        record = _record(OP_METADATA, _string(name) + _string_map(values))
        offset = self._offset
        self._write(record)
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, U64.pack(offset) + U64.pack(len(record)) + _string(name)))
        self._metadata_count += 1

    def add_attachment(self, *, name: str, media_type: str, data: bytes, log_time: int, create_time: int) -> None:
        """Write an ``Attachment`` record (with its CRC) and index it."""
        head = U64.pack(log_time) + U64.pack(create_time) + _string(name) + _string(media_type) + U64.pack(len(data))
        crc = zlib.crc32(data, zlib.crc32(head))
        record = _record(OP_ATTACHMENT, head + data + U32.pack(crc))
        offset = self._offset
        self._write(record)
        self._attachment_indexes.append(
            _record(
                OP_ATTACHMENT_INDEX,
                U64.pack(offset) + U64.pack(len(record)) + U64.pack(log_time) + U64.pack(create_time)
                + U64.pack(len(data)) + _string(name) + _string(media_type),
            )
        )
        self._attachment_count += 1

    @property
    def chunk_full(self) -> bool:
        """Whether the chunk in progress has reached ``chunk_size`` (the owner then calls :meth:`close_chunk`)."""
        return self._chunk_bytes >= self._chunk_size

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Add a ``Message`` record to the chunk in progress.

        The chunk is not closed here, so adding a message never compresses or
        writes: the owner closes it (:meth:`close_chunk`, :meth:`flush`) once
        :attr:`chunk_full`, on the thread it chooses.
        """
        offset = self._chunk_bytes
        self._parts.append(_MESSAGE_HEAD.pack(OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time))
        self._parts.append(data)
        self._chunk_bytes = offset + _MESSAGE_HEAD.size + len(data)
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = []
        index.append(log_time)
        index.append(offset)
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        self._chunk_messages += 1
        self._channel_counts[channel_id] = self._channel_counts.get(channel_id, 0) + 1

    def close_chunk(self) -> None:
        """Compress and write the chunk in progress and its message indexes (nothing if it is empty)."""
        if self._chunk_messages == 0:
            return
        raw = b"".join(self._parts)
        compressed = self._compressor.compress(raw)
        head = U64.pack(self._chunk_start) + U64.pack(self._chunk_end) + U64.pack(len(raw)) + U32.pack(zlib.crc32(raw))
        head += _string("zstd") + U64.pack(len(compressed))
        chunk_offset = self._offset
        self._write(RECORD_HEAD.pack(OP_CHUNK, len(head) + len(compressed)) + head)
        self._write(compressed)
        chunk_length = self._offset - chunk_offset
        index_offsets: dict[int, int] = {}
        for channel_id, flat in self._indexes.items():
            index_offsets[channel_id] = self._offset
            pairs = struct.pack(f"<{len(flat)}Q", *flat)
            self._write(_record(OP_MESSAGE_INDEX, U16.pack(channel_id) + U32.pack(len(pairs)) + pairs))
        index_length = self._offset - chunk_offset - chunk_length
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                U64.pack(self._chunk_start) + U64.pack(self._chunk_end) + U64.pack(chunk_offset)
                + U64.pack(chunk_length) + _id_map(index_offsets) + U64.pack(index_length) + _string("zstd")
                + U64.pack(len(compressed)) + U64.pack(len(raw)),
            )
        )
        if self._message_count == 0:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        else:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        self._message_count += self._chunk_messages
        self._chunk_count += 1
        self._new_chunk()

    def flush(self) -> None:
        """Close the chunk in progress and flush the stream (no fsync)."""
        self.close_chunk()
        self._stream.flush()

    # ----------------------------------------------------------------- summary
    def finish(self) -> None:
        """Close the chunk in progress, write ``Data End``, the summary, the footer and the closing magic."""
        self.close_chunk()
        self._write(_record(OP_DATA_END, U32.pack(0)))
        summary_start = self._offset
        statistics = _record(
            OP_STATISTICS,
            U64.pack(self._message_count) + U16.pack(len(self._schemas)) + U32.pack(len(self._channels))
            + U32.pack(self._attachment_count) + U32.pack(self._metadata_count) + U32.pack(self._chunk_count)
            + U64.pack(self._start_time) + U64.pack(self._end_time) + _id_map(self._channel_counts),
        )
        groups = (
            (OP_SCHEMA, self._schemas),
            (OP_CHANNEL, self._channels),
            (OP_STATISTICS, [statistics]),
            (OP_CHUNK_INDEX, self._chunk_indexes),
            (OP_ATTACHMENT_INDEX, self._attachment_indexes),
            (OP_METADATA_INDEX, self._metadata_indexes),
        )
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            if not records:
                continue
            group = b"".join(records)
            offsets.append(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary), len(group))))
            summary += group
        summary_offset_start = summary_start + len(summary)
        for record in offsets:
            summary += record
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(bytes(summary))
        self._write(footer_head + U32.pack(crc))
        self._write(MAGIC)
        self._stream.flush()
