"""A chunk's records: read its compressed body, decompress and CRC-check it, index it, slice its messages.

:class:`ChunkReader` reads the chunks of one file through one open
descriptor (``os.pread``) and one zstd context, so one pass over many chunks
opens the file once. :func:`index_chunk` walks a decompressed chunk whose
message indexes are missing (a file that was never finished) and learns the
schemas and channels defined inside it; :func:`message_slices` cuts the
messages' data out of a decompressed chunk at the offsets its index gives.
Damage (a body cut short, a stream that does not decompress, a bad CRC, an
index pointing outside its chunk) raises :class:`~logs.errors.LogFormatError`
naming the file and the chunk's byte offset.
"""

from __future__ import annotations

import io
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from logs.errors import LogFormatError
from logs.mcap_format import (
    INDEX_ENTRY,
    MESSAGE_HEAD,
    OP_CHANNEL,
    OP_MESSAGE,
    OP_SCHEMA,
    RECORD_HEAD,
    U64,
)
from logs.mcap_scan import Chunk, Scan


class ChunkReader:
    """Chunks of one file read through one open descriptor (``os.pread``) and one zstd context: one pass."""

    def __init__(self, path: Path, *, validate_crc: bool) -> None:
        self.path, self.validate_crc = path, validate_crc
        self.zstd: Any = None
        try:
            self.file = open(path, "rb")  # noqa: SIM115 - held open by the reader, closed by its close()/__exit__
        except OSError as exc:
            raise LogFormatError(f"cannot read run log {path}: {exc}") from exc

    def __enter__(self) -> ChunkReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.file.close()

    def data(self, chunk: Chunk) -> bytes:
        """The decompressed (and CRC-checked) records of ``chunk``."""
        try:
            body = os.pread(self.file.fileno(), chunk.body_size, chunk.body_offset)
        except OSError as exc:
            raise LogFormatError(f"cannot read run log {self.path}: {exc}") from exc
        if len(body) != chunk.body_size:
            raise LogFormatError(
                f"run log {self.path} ends inside the chunk at byte {chunk.offset} (it was cut since it was opened)"
            )
        if chunk.compression == "zstd" and self.zstd is None:
            try:
                import zstandard
            except ImportError as exc:
                raise LogFormatError(f"chunk at byte {chunk.offset} of {self.path} needs zstd: {exc}") from exc
            self.zstd = zstandard.ZstdDecompressor()
        return _decompress(self.path, chunk, body, validate_crc=self.validate_crc, zstd=self.zstd)


def _decompress(path: Path, chunk: Chunk, body: bytes, *, validate_crc: bool, zstd: Any) -> bytes:
    """``zstd``: the ``zstandard.ZstdDecompressor`` for zstd chunks (reused across a pass)."""
    try:
        if chunk.compression == "zstd":
            data = zstd.decompress(body, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "":
            data = body
        elif chunk.compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found]

            data = lz4.frame.decompress(body)
        else:
            raise LogFormatError(
                f"chunk at byte {chunk.offset} of {path} uses unknown compression {chunk.compression!r}"
            )
    except LogFormatError:
        raise
    except ImportError as exc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} needs {chunk.compression}: {exc}") from exc
    except Exception as exc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} does not decompress: {exc}") from exc
    if len(data) != chunk.uncompressed_size:
        raise LogFormatError(
            f"chunk at byte {chunk.offset} of {path} decompresses to {len(data)} bytes, "
            f"header says {chunk.uncompressed_size}"
        )
    if validate_crc and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} fails its CRC check (corrupt file)")
    return data


def index_chunk(path: Path, chunk: Chunk, buf: bytes, scan: Scan) -> dict[int, np.ndarray]:
    """Walk a decompressed chunk: learn schemas/channels, index messages by channel."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema

    entries: dict[int, list[tuple[int, int]]] = {}
    pos = 0
    try:
        while pos < len(buf):
            opcode, length = RECORD_HEAD.unpack_from(buf, pos)
            body = pos + RECORD_HEAD.size
            if body + length > len(buf):
                raise ValueError(f"record of {length} bytes overruns the chunk")
            if opcode == OP_MESSAGE:
                channel_id, _, log_time, _ = MESSAGE_HEAD.unpack_from(buf, body)
                entries.setdefault(channel_id, []).append((log_time, pos))
            elif opcode == OP_SCHEMA:
                s = Schema.read(ReadDataStream(io.BytesIO(buf[body : body + length])))
                scan.schemas.setdefault(s.id, (s.name, s.encoding, s.data))
            elif opcode == OP_CHANNEL:
                c = McapChannel.read(ReadDataStream(io.BytesIO(buf[body : body + length])))
                scan.channels.setdefault(c.id, (c.topic, c.message_encoding, c.schema_id))
            pos = body + length
    except Exception as exc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} has a damaged record at {pos}: {exc}") from exc
    return {cid: np.array(e, dtype=INDEX_ENTRY) for cid, e in entries.items()}


_LENGTH_BYTES = np.arange(1, 1 + U64.size)  # a record's body length follows its opcode byte


def message_slices(buf: bytes, offsets: np.ndarray) -> list[bytes]:
    """The data of the message records at ``offsets`` in a decompressed chunk.

    The record lengths are gathered with numpy at once; only the slicing is
    per message.
    """
    if not len(offsets):
        return []
    size = len(buf)
    if int(offsets.max()) + RECORD_HEAD.size > size:
        raise LogFormatError(
            f"a message index points outside its chunk (corrupt file): offset {int(offsets.max())} in {size} bytes"
        )
    at = offsets.astype(np.int64)
    lengths = np.frombuffer(buf, dtype=np.uint8)[at[:, None] + _LENGTH_BYTES].view("<u8")[:, 0]
    if int(lengths.max()) > size:
        raise LogFormatError("a message index points past the end of its chunk (corrupt file)")
    ends = at + RECORD_HEAD.size + lengths.astype(np.int64)
    if int(ends.max()) > size:
        raise LogFormatError("a message index points past the end of its chunk (corrupt file)")
    starts = (at + (RECORD_HEAD.size + MESSAGE_HEAD.size)).tolist()
    return [buf[a:b] for a, b in zip(starts, ends.tolist())]

