"""The first pass over a run log: every top-level MCAP record read from its head, chunk bodies left alone.

:func:`scan_file` memory-maps the file and walks its records from the start
of the data section, without trusting the summary at the end (see
``logs/reader.py`` for what a reader gets from it). It keeps, in a
:class:`Scan`: the header's profile and library, schemas and channels,
metadata, attachments (CRC-checked), the statistics' message count, each
chunk's head (:class:`Chunk`: where its compressed records are, their size
and CRC) with the message indexes that follow it, whether the data section
ended, whether the footer came, and where a cut file stops (``cut_at``).

It owns the rules for a file that ends early: a record whose length runs
past the end of the file is the incomplete tail of a run that was never
finished, and everything before it is kept (:func:`recovery_note` says what
was cut); a file that is cut yet ends with a footer, that is not MCAP, or
that ends before its first chunk raises :class:`~logs.errors.LogFormatError`
naming the file and the byte offset, as does a damaged record.
"""

from __future__ import annotations

import io
import mmap
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from logs.errors import LogFormatError
from logs.mcap_format import (
    CHUNK_HEAD,
    INDEX_ENTRY,
    INDEX_HEAD,
    MAGIC,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    OP_STATISTICS,
    RECORD_HEAD,
    U32,
    U64,
)

#: Records read whole (small ones: the file's description, not its messages).
_DESCRIPTION_OPS = frozenset({OP_SCHEMA, OP_CHANNEL, OP_HEADER, OP_METADATA, OP_ATTACHMENT, OP_STATISTICS})


@dataclass(frozen=True)
class Attachment:
    """An attachment of the run: a file the loop flew with (controller, scenario, config, aircraft)."""

    name: str
    media_type: str
    log_time_ns: int
    data: bytes


@dataclass
class Chunk:
    """Where one chunk's compressed records are, what they decompress to, and its message indexes."""

    offset: int  # file offset of the chunk record
    body_offset: int  # file offset of the compressed records
    body_size: int
    compression: str
    uncompressed_size: int
    uncompressed_crc: int
    start_ns: int
    end_ns: int
    index: dict[int, np.ndarray] | None = None  # channel id -> (log_time, offset) entries


@dataclass
class Scan:
    """What the scan of one file found (see the module docstring)."""

    profile: str = ""
    library: str = ""
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)
    chunks: list[Chunk] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    data_end: bool = False
    footer: bool = False
    statistics_message_count: int | None = None
    cut_at: int | None = None




def _map(f: io.BufferedReader, size: int) -> bytes | mmap.mmap:
    """The file's bytes, memory-mapped (the scan then touches only record heads and indexes), else read."""
    if size >= len(MAGIC):
        try:
            return mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ)
        except (OSError, ValueError):  # a file that cannot be mapped (some network or special file systems)
            pass
    return f.read()


def scan_file(path: Path) -> tuple[int, Scan]:
    """``(size in bytes, scan)`` of the file at ``path``; ``OSError`` if it cannot be read."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        data = _map(f, size)
        try:
            return size, scan_bytes(data, path)
        finally:
            if isinstance(data, mmap.mmap):
                data.close()


def scan_bytes(data: bytes | mmap.mmap, path: Path) -> Scan:
    """Walk the top-level records of the file's bytes ``data`` (a memory map: chunk bodies are not touched)."""
    size = len(data)
    magic = data[: len(MAGIC)]
    if magic != MAGIC:
        raise LogFormatError(f"{path} is not an MCAP file (it starts with {magic[:8]!r}, expected {MAGIC!r})")
    scan = Scan()
    unpack_head = RECORD_HEAD.unpack_from
    offset = len(MAGIC)
    while True:
        if offset + RECORD_HEAD.size > size:
            scan.cut_at = offset
            break
        opcode, length = unpack_head(data, offset)
        body_offset = offset + RECORD_HEAD.size
        if body_offset + length > size:
            scan.cut_at = offset
            break
        try:
            if _read_record(scan, data, opcode, offset, length, path):
                break
        except LogFormatError:
            raise
        except Exception as exc:
            raise LogFormatError(
                f"{path} has a damaged record (opcode 0x{opcode:02x}) at byte {offset}: {exc}"
            ) from exc
        offset = body_offset + length
    _check_end(scan, data, path)
    return scan


def _read_record(scan: Scan, data: bytes | mmap.mmap, opcode: int, offset: int, length: int, path: Path) -> bool:
    """Take the record at ``offset`` (body of ``length`` bytes) into ``scan``; ``True`` at the footer: the scan ends."""
    body_offset = offset + RECORD_HEAD.size
    if opcode == OP_CHUNK:
        scan.chunks.append(_read_chunk_head(data, offset, body_offset, length))
    elif opcode == OP_MESSAGE_INDEX:
        _read_message_index(scan, data, body_offset, length)
    elif opcode in _DESCRIPTION_OPS:
        _read_description(scan, opcode, data[body_offset : body_offset + length], offset, path)
    elif opcode == OP_MESSAGE:
        raise LogFormatError(f"{path} has a message outside a chunk at byte {offset}; run logs are chunked")
    elif opcode == OP_DATA_END:
        scan.data_end = True
    elif opcode == OP_FOOTER:
        end = body_offset + length
        if data[end : end + len(MAGIC)] == MAGIC:
            scan.footer = True
        else:
            scan.cut_at = end
        return True
    return False


def _read_message_index(scan: Scan, data: bytes | mmap.mmap, body_offset: int, length: int) -> None:
    """The message index of one channel of the chunk just read: ``(log_time, offset)`` entries, not copied."""
    channel_id, nbytes = INDEX_HEAD.unpack_from(data, body_offset)
    count = nbytes // INDEX_ENTRY.itemsize
    if length < INDEX_HEAD.size or INDEX_HEAD.size + count * INDEX_ENTRY.itemsize > length:
        raise ValueError(f"message index of {nbytes} bytes overruns its record of {length} bytes")
    first = body_offset + INDEX_HEAD.size
    entries = np.frombuffer(data[first : first + count * INDEX_ENTRY.itemsize], dtype=INDEX_ENTRY)
    if scan.chunks:
        chunk = scan.chunks[-1]
        if chunk.index is None:
            chunk.index = {}
        chunk.index[channel_id] = entries


def _read_description(scan: Scan, opcode: int, body: bytes, offset: int, path: Path) -> None:
    """A schema, channel, header, metadata, attachment (CRC-checked) or statistics record, parsed by ``mcap``."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Attachment as McapAttachment
    from mcap.records import Channel as McapChannel
    from mcap.records import Header, Metadata, Schema, Statistics

    stream = ReadDataStream(io.BytesIO(body))
    if opcode == OP_SCHEMA:
        s = Schema.read(stream)
        scan.schemas[s.id] = (s.name, s.encoding, s.data)
    elif opcode == OP_CHANNEL:
        c = McapChannel.read(stream)
        scan.channels[c.id] = (c.topic, c.message_encoding, c.schema_id)
    elif opcode == OP_HEADER:
        h = Header.read(stream)
        scan.profile, scan.library = h.profile, h.library
    elif opcode == OP_METADATA:
        m = Metadata.read(stream)
        scan.metadata[m.name] = dict(m.metadata)
    elif opcode == OP_ATTACHMENT:
        a = McapAttachment.read(stream)
        (crc,) = U32.unpack_from(body, len(body) - 4)
        if crc != 0 and crc != zlib.crc32(memoryview(body)[:-4]):
            raise LogFormatError(f"attachment {a.name!r} in {path} at byte {offset} fails its CRC check")
        scan.attachments[a.name] = Attachment(a.name, a.media_type, a.log_time, a.data)
    else:
        scan.statistics_message_count = Statistics.read(stream).message_count


def _check_end(scan: Scan, data: bytes | mmap.mmap, path: Path) -> None:
    """Refuse a file cut yet ending with a footer (corrupt), and one cut before its first chunk."""
    if scan.cut_at is not None and _ends_with_footer(data):
        raise LogFormatError(
            f"{path} is corrupt: the record at byte {scan.cut_at} runs past the end of the file, "
            f"yet the file ends with a footer (it was finished)"
        )
    if not scan.chunks and not scan.footer:
        raise LogFormatError(
            f"{path} is truncated: it ends at byte {len(data)} before its first complete chunk of messages"
        )


def _ends_with_footer(data: bytes | mmap.mmap) -> bool:
    """Whether the file ends with a footer record and the magic: it was finished."""
    tail = RECORD_HEAD.size + 20 + len(MAGIC)  # footer: opcode, length, 8 + 8 + 4 bytes
    size = len(data)
    if size < len(MAGIC) + tail:
        return False
    opcode, length = RECORD_HEAD.unpack_from(data, size - tail)
    return opcode == OP_FOOTER and length == 20 and data[size - len(MAGIC) :] == MAGIC


def _read_chunk_head(data: bytes | mmap.mmap, offset: int, body_offset: int, length: int) -> Chunk:
    start_ns, end_ns, uncompressed_size, crc = CHUNK_HEAD.unpack_from(data, body_offset)
    (name_len,) = U32.unpack_from(data, body_offset + CHUNK_HEAD.size)
    if name_len > 64:
        raise ValueError(f"chunk compression name of {name_len} bytes")
    name_offset = body_offset + CHUNK_HEAD.size + 4
    compression = bytes(data[name_offset : name_offset + name_len]).decode()
    (records_len,) = U64.unpack_from(data, name_offset + name_len)
    records_offset = name_offset + name_len + 8
    if records_offset + records_len > body_offset + length:
        raise ValueError(f"chunk records of {records_len} bytes overrun the chunk of {length} bytes")
    return Chunk(offset, records_offset, records_len, compression, uncompressed_size, crc, start_ns, end_ns)



def recovery_note(scan: Scan, size: int) -> str:
    """What was cut from a file that was never finished, for ``Run.recovery_note``."""
    if scan.cut_at is not None and scan.cut_at < size:
        tail = f"the last {size - scan.cut_at} bytes (an incomplete record) were ignored"
    else:
        tail = "no incomplete record at the end"
    where = "after its data section" if scan.data_end else "before its summary"
    return f"never finished: the file ends {where} with no footer; {tail}"
