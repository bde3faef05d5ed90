"""Read a run log: channels, counts, numpy arrays, time-ordered messages, attachments, metadata.

``open_run(path)`` scans the file once, record by record from the start of
the data section, without trusting the summary at the end:

* it reads each top-level record's opcode and length; a chunk's header is
  parsed and its compressed body skipped (kept as an offset); the message
  indexes written after each chunk give every message's time and offset;
* schemas and channels come from the summary when the file is finished, and
  otherwise from inside the chunks (a chunk whose message indexes are missing,
  or that mentions a channel not yet known, is decompressed and scanned
  record by record);
* the scan ends at the footer (``finished = True``) or where the file stops:
  a record whose length runs past the end of the file is the incomplete tail
  of a file that was never finished (a process killed with SIGKILL, a full
  disk, a power cut). It is ignored, everything before it is read, and the
  run is marked ``recovered = True`` with ``recovery_note`` saying what was
  cut. With the recorder's flush period (``logs/recorder.py``), that tail is
  at most the last 0.5 s of the run.

Errors: a file that is not MCAP, is cut before its first chunk, or whose
records are damaged (bad chunk CRC, zstd stream that does not decode, record
fields that do not parse) raises :class:`~logs.errors.LogFormatError` naming
the file and the byte offset; :meth:`Run.require` raises it for a run that
lacks channels a command needs.

Arrays (:meth:`Run.arrays`): one numpy array per schema field, in time order
(by ``log_time``, ties in write order), plus ``log_time_ns`` (int64, the MCAP
log time on the run clock) and ``time_s`` (float64, seconds since the run
clock's origin, i.e. the recorder's start). Numbers are float64 with ``NaN``
for ``null``; integers int64 (float64 with ``NaN`` if some are ``null``);
booleans bool; strings object arrays; number lists a 2-D float64 array when
all rows have the same length; nested objects flattened as
``<field>_<subfield>`` (``/events``: ``timestamp_sec``, ``timestamp_nsec``).
Raw MAVLink channels give ``log_time_ns``, ``time_s`` and ``data`` (an object
array of ``bytes``).

Speed (an hour at 100 Hz is 4 M messages): the scan memory-maps the file, so
it touches only record heads and message indexes. :meth:`Run.arrays_many`
decodes only the wanted fields of the wanted channels, in batches of a few
MiB of JSON per msgspec call; for runs of at least ``PARALLEL_MIN_MESSAGES``
wanted messages it splits the chunks into contiguous shares decoded by
forked worker processes (Linux, and only while this process runs no other
Python thread), whose columns come back through pipes and are joined in
chunk order: the arrays, and any error, are those of a single pass.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import json
import mmap
import operator
import os
import pickle
import signal
import struct
import sys
import threading
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from logs.channels import BY_TOPIC, METADATA_RUN, METADATA_RUN_END, RECORDER
from logs.errors import LogFormatError

MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_CHUNK_HEAD = struct.Struct("<QQQI")  # message_start_time, message_end_time, uncompressed_size, uncompressed_crc
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_INDEX_HEAD = struct.Struct("<HI")  # channel_id, byte length of the (log_time, offset) entries
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_ATTACHMENT, _OP_STATISTICS = 0x06, 0x07, 0x09, 0x0B
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F

#: Keys added to every ``arrays()`` result beside the schema's fields.
TIME_KEYS = ("log_time_ns", "time_s")


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of a run: topic, encoding, schema, and how many messages it has."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema: dict[str, Any] | None
    count: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None

    @property
    def rate_hz(self) -> float:
        """Mean message rate over the channel's own span (0 with fewer than two messages)."""
        if self.count < 2 or self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        span_s = (self.last_log_time_ns - self.first_log_time_ns) / 1e9
        return (self.count - 1) / span_s if span_s > 0 else 0.0


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class Message:
    """One message in time order: ``payload`` is a dict (JSON channel) or ``bytes`` (raw)."""

    topic: str
    log_time_ns: int
    payload: Any


@dataclass
class _Chunk:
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
class _Scan:
    profile: str = ""
    library: str = ""
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)
    chunks: list[_Chunk] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    data_end: bool = False
    footer: bool = False
    statistics_message_count: int | None = None
    cut_at: int | None = None


def open_run(path: str | os.PathLike[str], *, validate_crcs: bool = True) -> Run:
    """Open the run log at ``path`` (finished or not); raise ``LogFormatError`` if unusable.

    ``validate_crcs`` checks each chunk's and attachment's CRC-32 when it is
    decompressed or read (default ``True``).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            data = _map(f, size)
            try:
                scan = _scan(data, path)
            finally:
                if isinstance(data, mmap.mmap):
                    data.close()
    except OSError as exc:
        raise LogFormatError(f"cannot read run log {path}: {exc}") from exc
    return Run(path, size, scan, validate_crcs=validate_crcs)


class Run:
    """A run log opened by :func:`open_run`. Data is read lazily from the file."""

    def __init__(self, path: Path, size: int, scan: _Scan, *, validate_crcs: bool) -> None:
        self.path = path
        self.size_bytes = size
        self._scan = scan
        self._validate_crcs = validate_crcs
        self._cache: tuple[int, bytes] | None = None
        self._complete_indexes()
        self.finished: bool = scan.footer
        self.recovered: bool = not scan.footer
        self.recovery_note: str = _recovery_note(scan, size) if self.recovered else ""
        self.metadata: dict[str, dict[str, str]] = scan.metadata
        self.attachments: dict[str, Attachment] = scan.attachments
        self.channels: list[ChannelInfo] = self._channel_infos()
        self._by_topic = {c.topic: c for c in self.channels}
        stated = scan.statistics_message_count
        if self.finished and stated is not None and stated != self.message_count:
            raise LogFormatError(
                f"run log {path} is inconsistent: its summary counts {stated} messages, its chunks index "
                f"{self.message_count} (corrupt file)"
            )

    # -------------------------------------------------------------- summary
    @property
    def counts(self) -> dict[str, int]:
        """Topic -> number of messages."""
        return {c.topic: c.count for c in self.channels}

    @property
    def topics(self) -> list[str]:
        return [c.topic for c in self.channels]

    @property
    def run_metadata(self) -> dict[str, str]:
        return self.metadata.get(METADATA_RUN, {})

    @property
    def run_end(self) -> dict[str, str] | None:
        """The ``run_end`` metadata, ``None`` when the run never finished."""
        return self.metadata.get(METADATA_RUN_END)

    @property
    def run_clock(self) -> tuple[int, int] | None:
        """``(wall_ns0, mono_ns0)`` of the recorder: ``mono_ns = log_time - wall_ns0 + mono_ns0``."""
        meta = self.run_metadata
        try:
            return int(meta["run_clock_wall_ns"]), int(meta["run_clock_mono_ns"])
        except (KeyError, ValueError):
            return None

    @property
    def message_count(self) -> int:
        return sum(c.count for c in self.channels)

    @property
    def start_ns(self) -> int | None:
        times = [c.first_log_time_ns for c in self.channels if c.first_log_time_ns is not None]
        return min(times) if times else None

    @property
    def end_ns(self) -> int | None:
        times = [c.last_log_time_ns for c in self.channels if c.last_log_time_ns is not None]
        return max(times) if times else None

    @property
    def duration_s(self) -> float:
        """Last message time minus first message time."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def channel(self, topic: str) -> ChannelInfo:
        try:
            return self._by_topic[topic]
        except KeyError:
            raise LogFormatError(f"run log {self.path} has no channel {topic!r}; it has {self.topics}") from None

    def require(self, topics: Iterable[str], *, purpose: str) -> None:
        """Raise ``LogFormatError`` unless every topic has at least one message."""
        missing = [t for t in topics if self.counts.get(t, 0) == 0]
        if missing:
            have = [t for t, n in self.counts.items() if n > 0]
            raise LogFormatError(
                f"run log {self.path} has no messages on {', '.join(missing)}, which {purpose} needs; "
                f"channels with messages: {', '.join(have) or 'none'}"
            )

    def recorder_stats(self) -> dict[str, int]:
        """``records``, ``dropped``, ``failed`` at the end: ``run_end`` if finished, else the last ``/recorder`` message."""
        end = self.run_end
        if end is not None and "dropped" in end:
            return {k: int(end.get(k, "0")) for k in ("records", "dropped", "failed")}
        if self.counts.get(RECORDER.topic, 0) == 0:
            return {"records": self.message_count, "dropped": 0, "failed": 0}
        stats = self.arrays(RECORDER.topic)
        return {k: int(stats[k][-1]) if k in stats else 0 for k in ("records", "dropped", "failed")}

    def attachment_json(self, name: str) -> dict[str, Any] | None:
        """The attachment ``name`` parsed as JSON, ``None`` when absent."""
        attachment = self.attachments.get(name)
        if attachment is None:
            return None
        try:
            return json.loads(attachment.data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogFormatError(f"attachment {name!r} of {self.path} is not valid JSON: {exc}") from exc

    def verify(self, *, workers: int | None = None) -> int:
        """Decompress every chunk and check its CRC; return how many. ``LogFormatError`` on damage.

        ``workers`` as for :meth:`arrays_many` (by default several for runs of
        at least ``PARALLEL_MIN_MESSAGES`` messages); the first damaged chunk
        in file order is the one reported either way.
        """
        chunks = self._scan.chunks

        def check(lo: int, hi: int) -> int:
            with self._chunks() as reader:
                for chunk in chunks[lo:hi]:
                    reader.data(chunk)
            return hi - lo

        ranges = _split_evenly(len(chunks), workers if workers is not None else _default_workers(self.message_count))
        return sum(_in_forked_workers(check, ranges))

    # ----------------------------------------------------------------- data
    def raw_messages(self, topic: str) -> tuple[np.ndarray, list[bytes]]:
        """``(log_time_ns, data)`` of every message on ``topic`` in time order."""
        times, datas = self._extract([topic])[topic]
        return times, datas

    def payloads(self, topic: str) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """``(log_time_ns, decoded JSON payloads)`` of a JSON channel, in time order."""
        return self.payloads_many([topic])[topic]

    def payloads_many(self, topics: Iterable[str]) -> dict[str, tuple[np.ndarray, list[dict[str, Any]]]]:
        topics = list(topics)
        for topic in topics:
            if self.channel(topic).schema is None:
                raise LogFormatError(f"channel {topic!r} of {self.path} is raw bytes, not JSON")
        out = {}
        for topic, (times, datas) in self._extract(topics).items():
            out[topic] = (times, self._decode(topic, datas))
        return out

    def arrays(self, topic: str, fields: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Every field of ``topic`` (or only ``fields``) as a numpy array, plus ``log_time_ns`` and ``time_s``.

        See the module docstring for the array types.
        """
        return self.arrays_many([topic], fields=None if fields is None else {topic: fields})[topic]

    def arrays_many(
        self,
        topics: Iterable[str],
        *,
        fields: Mapping[str, Iterable[str]] | None = None,
        workers: int | None = None,
    ) -> dict[str, dict[str, np.ndarray]]:
        """``arrays`` of several topics in one pass over the file (faster than one call per topic).

        ``fields`` maps a topic to the only fields wanted (a nested object's
        field gives all its ``<field>_<subfield>`` columns); topics not in it
        get every field.

        ``workers``: how many processes decode the chunks, each a contiguous
        share (default: one per CPU this process may use, at most
        ``MAX_WORKERS``, for runs of at least ``PARALLEL_MIN_MESSAGES``
        wanted messages; 1 otherwise). See :func:`_in_forked_workers`: the
        result is the same for any number.
        """
        topics = list(topics)
        wall_ns0 = self.run_clock[0] if self.run_clock else (self.start_ns or 0)
        builders: dict[int, _TopicColumns] = {}
        for topic in topics:
            info = self.channel(topic)
            wanted = None if fields is None or topic not in fields else list(fields[topic])
            builders[info.id] = _TopicColumns(info, wanted, path=self.path, first=self._first_data(info))
        chunks = [c for c in self._scan.chunks if any(cid in builders and len(e) for cid, e in (c.index or {}).items())]
        messages = sum(len(e) for c in chunks for cid, e in c.index.items() if cid in builders)
        ranges = _split_evenly(len(chunks), workers if workers is not None else _default_workers(messages))
        parts = _in_forked_workers(lambda lo, hi: self._fill(builders, chunks[lo:hi]), ranges)
        for part in parts:
            for cid, state in part.items():
                builders[cid].merge(state)
        return {topic: builders[self.channel(topic).id].finish(wall_ns0) for topic in topics}

    def _fill(self, builders: dict[int, _TopicColumns], chunks: list[_Chunk]) -> dict[int, tuple[list, dict]]:
        """Decode ``chunks`` into ``builders``; return and clear what they gathered (``_TopicColumns.take``)."""
        with self._chunks() as reader:
            for chunk in chunks:
                buf = reader.data(chunk)
                present = [(cid, e) for cid, e in chunk.index.items() if cid in builders and len(e)]
                datas = _slices(buf, np.concatenate([e["offset"] for _, e in present]))  # one call for every channel
                start = 0
                for cid, entries in present:
                    builders[cid].add(entries["log_time"], datas[start : start + len(entries)])
                    start += len(entries)
        return {cid: builder.take() for cid, builder in builders.items()}

    def _first_data(self, info: ChannelInfo) -> bytes | None:
        """The first message of a JSON channel that has no schema properties (to learn its keys)."""
        if info.schema is None or info.schema.get("properties") or info.count == 0:
            return None
        return self._extract([info.topic])[info.topic][1][0]

    def iter_messages(self, topics: Iterable[str] | None = None, *, decode: bool = True) -> Iterator[Message]:
        """Messages of ``topics`` (default all) in ``log_time`` order (ties in write order), chunk by chunk."""
        wanted = {c.id: c for c in self.channels if topics is None or c.topic in set(topics)}
        chunks = sorted(self._scan.chunks, key=lambda c: (c.start_ns, c.offset))
        heap: list[tuple[int, int, int, int, Any]] = []  # log_time, chunk, offset (write order on ties), channel, payload
        i = 0
        with self._chunks() as reader:
            while i < len(chunks) or heap:
                while i < len(chunks) and (not heap or chunks[i].start_ns <= heap[0][0]):
                    buf = reader.data(chunks[i])
                    for channel_id, entries in (chunks[i].index or {}).items():
                        info = wanted.get(channel_id)
                        if info is None:
                            continue
                        payloads: list[Any] = _slices(buf, entries["offset"])
                        if decode and info.schema is not None:
                            payloads = self._decode(info.topic, payloads)
                        for t, offset, payload in zip(entries["log_time"].tolist(), entries["offset"].tolist(), payloads):
                            heapq.heappush(heap, (t, i, offset, channel_id, payload))
                    i += 1
                if not heap:
                    continue
                t, _, _, channel_id, payload = heapq.heappop(heap)
                yield Message(wanted[channel_id].topic, t, payload)

    # ------------------------------------------------------------- internals
    def _decode(self, topic: str, datas: list[bytes]) -> list[dict[str, Any]]:
        return _decode_objects(datas, topic=topic, path=self.path)

    def _extract(self, topics: list[str]) -> dict[str, tuple[np.ndarray, list[bytes]]]:
        ids = {self.channel(t).id: t for t in topics}
        times: dict[str, list[np.ndarray]] = {t: [] for t in topics}
        datas: dict[str, list[bytes]] = {t: [] for t in topics}
        with self._chunks() as reader:
            for chunk in self._scan.chunks:
                present = [cid for cid in (chunk.index or {}) if cid in ids and len(chunk.index[cid])]
                if not present:
                    continue
                buf = reader.data(chunk)
                for cid in present:
                    entries = chunk.index[cid]
                    times[ids[cid]].append(entries["log_time"])
                    datas[ids[cid]].extend(_slices(buf, entries["offset"]))
        out = {}
        for topic in topics:
            t = np.concatenate(times[topic]) if times[topic] else np.zeros(0, dtype="<u8")
            order = np.argsort(t, kind="stable")
            d = datas[topic]
            if not np.all(order == np.arange(len(order))):
                d = [d[k] for k in order]
                t = t[order]
            out[topic] = (t.astype(np.int64), d)
        return out

    def _chunk_data(self, chunk: _Chunk) -> bytes:
        if self._cache is not None and self._cache[0] == chunk.offset:
            return self._cache[1]
        with self._chunks() as chunks:
            data = chunks.data(chunk)
        self._cache = (chunk.offset, data)
        return data

    def _chunks(self) -> _ChunkReader:
        return _ChunkReader(self.path, validate_crc=self._validate_crcs)

    def _complete_indexes(self) -> None:
        """Index chunks that have no message index, and learn channels defined inside chunks."""
        scan = self._scan
        if not scan.footer and scan.chunks:
            scan.chunks[-1].index = None  # its message indexes may have been cut short
        for chunk in scan.chunks:
            unknown = chunk.index is None or any(cid not in scan.channels for cid in chunk.index)
            if not unknown:
                continue
            buf = self._chunk_data(chunk)
            index = _index_chunk(self.path, chunk, buf, scan)
            if chunk.index is None:
                chunk.index = index

    def _channel_infos(self) -> list[ChannelInfo]:
        scan = self._scan
        per_channel: dict[int, list[np.ndarray]] = {}
        for chunk in scan.chunks:
            for cid, entries in (chunk.index or {}).items():
                if len(entries):
                    per_channel.setdefault(cid, []).append(entries)
        counts: dict[int, int] = {}
        first: dict[int, int] = {}
        last: dict[int, int] = {}
        for cid, parts in per_channel.items():
            log_times = np.concatenate([p.view("<u8") for p in parts])[0::2]  # (log_time, offset) pairs
            counts[cid] = len(log_times)
            first[cid], last[cid] = int(log_times.min()), int(log_times.max())
        infos = []
        for cid, (topic, encoding, schema_id) in sorted(scan.channels.items()):
            schema_name, schema = "", None
            if schema_id in scan.schemas:
                schema_name, schema_encoding, data = scan.schemas[schema_id]
                if schema_encoding == "jsonschema":
                    try:
                        schema = json.loads(data)
                    except (ValueError, UnicodeDecodeError) as exc:
                        raise LogFormatError(f"schema {schema_name!r} in {self.path} is not JSON: {exc}") from exc
            if schema is None and encoding == "json":
                known = BY_TOPIC.get(topic)
                schema = known.schema if known is not None else {"properties": {}}
            infos.append(ChannelInfo(cid, topic, encoding, schema_name, schema, counts.get(cid, 0), first.get(cid), last.get(cid)))
        return infos


# --------------------------------------------------------------------- scan
def _map(f: io.BufferedReader, size: int) -> bytes | mmap.mmap:
    """The file's bytes, memory-mapped (the scan then touches only record heads and indexes), else read."""
    if size >= len(MCAP_MAGIC):
        try:
            return mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ)
        except (OSError, ValueError):  # a file that cannot be mapped (some network or special file systems)
            pass
    return f.read()


def _scan(data: bytes | mmap.mmap, path: Path) -> _Scan:
    """Walk the top-level records of the file's bytes ``data`` (a memory map: chunk bodies are not touched)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Attachment as McapAttachment
    from mcap.records import Channel as McapChannel
    from mcap.records import Header, Metadata, Schema, Statistics

    size = len(data)
    magic = data[: len(MCAP_MAGIC)]
    if magic != MCAP_MAGIC:
        raise LogFormatError(f"{path} is not an MCAP file (it starts with {magic[:8]!r}, expected {MCAP_MAGIC!r})")
    scan = _Scan()
    unpack_head = _RECORD_HEAD.unpack_from
    offset = len(MCAP_MAGIC)
    while True:
        if offset + _RECORD_HEAD.size > size:
            scan.cut_at = offset
            break
        opcode, length = unpack_head(data, offset)
        body_offset = offset + _RECORD_HEAD.size
        if body_offset + length > size:
            scan.cut_at = offset
            break
        try:
            if opcode == _OP_CHUNK:
                scan.chunks.append(_read_chunk_head(data, offset, body_offset, length))
            elif opcode == _OP_MESSAGE_INDEX:
                channel_id, nbytes = _INDEX_HEAD.unpack_from(data, body_offset)
                count = nbytes // _INDEX_ENTRY.itemsize
                if length < _INDEX_HEAD.size or _INDEX_HEAD.size + count * _INDEX_ENTRY.itemsize > length:
                    raise ValueError(f"message index of {nbytes} bytes overruns its record of {length} bytes")
                first = body_offset + _INDEX_HEAD.size
                entries = np.frombuffer(data[first : first + count * _INDEX_ENTRY.itemsize], dtype=_INDEX_ENTRY)
                if scan.chunks:
                    chunk = scan.chunks[-1]
                    if chunk.index is None:
                        chunk.index = {}
                    chunk.index[channel_id] = entries
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_HEADER, _OP_METADATA, _OP_ATTACHMENT, _OP_STATISTICS):
                body = data[body_offset : body_offset + length]
                stream = ReadDataStream(io.BytesIO(body))
                if opcode == _OP_SCHEMA:
                    s = Schema.read(stream)
                    scan.schemas[s.id] = (s.name, s.encoding, s.data)
                elif opcode == _OP_CHANNEL:
                    c = McapChannel.read(stream)
                    scan.channels[c.id] = (c.topic, c.message_encoding, c.schema_id)
                elif opcode == _OP_HEADER:
                    h = Header.read(stream)
                    scan.profile, scan.library = h.profile, h.library
                elif opcode == _OP_METADATA:
                    m = Metadata.read(stream)
                    scan.metadata[m.name] = dict(m.metadata)
                elif opcode == _OP_ATTACHMENT:
                    a = McapAttachment.read(stream)
                    (crc,) = _U32.unpack_from(body, len(body) - 4)
                    if crc != 0 and crc != zlib.crc32(memoryview(body)[:-4]):
                        raise LogFormatError(f"attachment {a.name!r} in {path} at byte {offset} fails its CRC check")
                    scan.attachments[a.name] = Attachment(a.name, a.media_type, a.log_time, a.data)
                else:
                    scan.statistics_message_count = Statistics.read(stream).message_count
            elif opcode == _OP_MESSAGE:
                raise LogFormatError(f"{path} has a message outside a chunk at byte {offset}; run logs are chunked")
            elif opcode == _OP_DATA_END:
                scan.data_end = True
            elif opcode == _OP_FOOTER:
                end = body_offset + length
                if data[end : end + len(MCAP_MAGIC)] == MCAP_MAGIC:
                    scan.footer = True
                else:
                    scan.cut_at = end
                break
        except LogFormatError:
            raise
        except Exception as exc:  # noqa: BLE001 - any parse failure of a damaged record
            raise LogFormatError(f"{path} has a damaged record (opcode 0x{opcode:02x}) at byte {offset}: {exc}") from exc
        offset = body_offset + length
    if scan.cut_at is not None and _ends_with_footer(data):
        raise LogFormatError(
            f"{path} is corrupt: the record at byte {scan.cut_at} runs past the end of the file, "
            f"yet the file ends with a footer (it was finished)"
        )
    if not scan.chunks and not scan.footer:
        raise LogFormatError(
            f"{path} is truncated: it ends at byte {size} before its first complete chunk of messages"
        )
    return scan


def _ends_with_footer(data: bytes | mmap.mmap) -> bool:
    """Whether the file ends with a footer record and the magic: it was finished."""
    tail = _RECORD_HEAD.size + 20 + len(MCAP_MAGIC)  # footer: opcode, length, 8 + 8 + 4 bytes
    size = len(data)
    if size < len(MCAP_MAGIC) + tail:
        return False
    opcode, length = _RECORD_HEAD.unpack_from(data, size - tail)
    return opcode == _OP_FOOTER and length == 20 and data[size - len(MCAP_MAGIC) :] == MCAP_MAGIC


def _read_chunk_head(data: bytes | mmap.mmap, offset: int, body_offset: int, length: int) -> _Chunk:
    start_ns, end_ns, uncompressed_size, crc = _CHUNK_HEAD.unpack_from(data, body_offset)
    (name_len,) = _U32.unpack_from(data, body_offset + _CHUNK_HEAD.size)
    if name_len > 64:
        raise ValueError(f"chunk compression name of {name_len} bytes")
    name_offset = body_offset + _CHUNK_HEAD.size + 4
    compression = bytes(data[name_offset : name_offset + name_len]).decode()
    (records_len,) = _U64.unpack_from(data, name_offset + name_len)
    records_offset = name_offset + name_len + 8
    if records_offset + records_len > body_offset + length:
        raise ValueError(f"chunk records of {records_len} bytes overrun the chunk of {length} bytes")
    return _Chunk(offset, records_offset, records_len, compression, uncompressed_size, crc, start_ns, end_ns)


class _ChunkReader:
    """Chunks of one file read through one open descriptor (``os.pread``) and one zstd context: one pass."""

    def __init__(self, path: Path, *, validate_crc: bool) -> None:
        self.path, self.validate_crc = path, validate_crc
        self.zstd: Any = None
        try:
            self.file = open(path, "rb")
        except OSError as exc:
            raise LogFormatError(f"cannot read run log {path}: {exc}") from exc

    def __enter__(self) -> _ChunkReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.file.close()

    def data(self, chunk: _Chunk) -> bytes:
        """The decompressed (and CRC-checked) records of ``chunk``."""
        try:
            body = os.pread(self.file.fileno(), chunk.body_size, chunk.body_offset)
        except OSError as exc:
            raise LogFormatError(f"cannot read run log {self.path}: {exc}") from exc
        if len(body) != chunk.body_size:
            raise LogFormatError(f"run log {self.path} ends inside the chunk at byte {chunk.offset} (it was cut since it was opened)")
        if chunk.compression == "zstd" and self.zstd is None:
            try:
                import zstandard
            except ImportError as exc:
                raise LogFormatError(f"chunk at byte {chunk.offset} of {self.path} needs zstd: {exc}") from exc
            self.zstd = zstandard.ZstdDecompressor()
        return _decompress(self.path, chunk, body, validate_crc=self.validate_crc, zstd=self.zstd)


def _decompress(path: Path, chunk: _Chunk, body: bytes, *, validate_crc: bool, zstd: Any) -> bytes:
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
            raise LogFormatError(f"chunk at byte {chunk.offset} of {path} uses unknown compression {chunk.compression!r}")
    except LogFormatError:
        raise
    except ImportError as exc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} needs {chunk.compression}: {exc}") from exc
    except Exception as exc:  # noqa: BLE001 - zstandard.ZstdError and friends
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} does not decompress: {exc}") from exc
    if len(data) != chunk.uncompressed_size:
        raise LogFormatError(
            f"chunk at byte {chunk.offset} of {path} decompresses to {len(data)} bytes, header says {chunk.uncompressed_size}"
        )
    if validate_crc and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} fails its CRC check (corrupt file)")
    return data


def _index_chunk(path: Path, chunk: _Chunk, buf: bytes, scan: _Scan) -> dict[int, np.ndarray]:
    """Walk a decompressed chunk: learn schemas/channels, index messages by channel."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema

    entries: dict[int, list[tuple[int, int]]] = {}
    pos = 0
    try:
        while pos < len(buf):
            opcode, length = _RECORD_HEAD.unpack_from(buf, pos)
            body = pos + _RECORD_HEAD.size
            if body + length > len(buf):
                raise ValueError(f"record of {length} bytes overruns the chunk")
            if opcode == _OP_MESSAGE:
                channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(buf, body)
                entries.setdefault(channel_id, []).append((log_time, pos))
            elif opcode == _OP_SCHEMA:
                s = Schema.read(ReadDataStream(io.BytesIO(buf[body : body + length])))
                scan.schemas.setdefault(s.id, (s.name, s.encoding, s.data))
            elif opcode == _OP_CHANNEL:
                c = McapChannel.read(ReadDataStream(io.BytesIO(buf[body : body + length])))
                scan.channels.setdefault(c.id, (c.topic, c.message_encoding, c.schema_id))
            pos = body + length
    except Exception as exc:  # noqa: BLE001 - damaged records inside a chunk
        raise LogFormatError(f"chunk at byte {chunk.offset} of {path} has a damaged record at {pos}: {exc}") from exc
    return {cid: np.array(e, dtype=_INDEX_ENTRY) for cid, e in entries.items()}


_LENGTH_BYTES = np.arange(1, 1 + _U64.size)  # a record's body length follows its opcode byte


def _slices(buf: bytes, offsets: np.ndarray) -> list[bytes]:
    """The data of the message records at ``offsets`` in a decompressed chunk.

    The record lengths are gathered with numpy at once; only the slicing is
    per message.
    """
    if not len(offsets):
        return []
    size = len(buf)
    if int(offsets.max()) + _RECORD_HEAD.size > size:
        raise LogFormatError(
            f"a message index points outside its chunk (corrupt file): offset {int(offsets.max())} in {size} bytes"
        )
    at = offsets.astype(np.int64)
    lengths = np.frombuffer(buf, dtype=np.uint8)[at[:, None] + _LENGTH_BYTES].view("<u8")[:, 0]
    if int(lengths.max()) > size:
        raise LogFormatError("a message index points past the end of its chunk (corrupt file)")
    ends = at + _RECORD_HEAD.size + lengths.astype(np.int64)
    if int(ends.max()) > size:
        raise LogFormatError("a message index points past the end of its chunk (corrupt file)")
    starts = (at + (_RECORD_HEAD.size + _MESSAGE_HEAD.size)).tolist()
    return [buf[a:b] for a, b in zip(starts, ends.tolist())]


# ----------------------------------------------------------------- workers
#: Most processes ``Run.arrays_many`` decodes with by default.
MAX_WORKERS = 4
#: Fewer wanted messages than this are decoded in this process alone (a fork costs a few ms).
PARALLEL_MIN_MESSAGES = 20_000

_T = TypeVar("_T")


def _default_workers(messages: int) -> int:
    if messages < PARALLEL_MIN_MESSAGES:
        return 1
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, MAX_WORKERS))


def _split_evenly(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ``(lo, hi)`` ranges covering ``range(n)`` (fewer when ``n`` is small)."""
    parts = max(1, min(parts, n))
    bounds = [round(k * n / parts) for k in range(parts + 1)]
    return [(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]


def _can_fork() -> bool:
    """``os.fork`` is safe here: Linux, and no other Python thread (its held locks would stay held in a child)."""
    return sys.platform == "linux" and threading.active_count() == 1


def _in_forked_workers(work: Callable[[int, int], _T], ranges: list[tuple[int, int]]) -> list[_T]:
    """``[work(lo, hi) for lo, hi in ranges]``, all ranges but the first computed in forked child processes.

    Each child runs ``work`` on its range and sends the result back pickled
    through a pipe while this process works on the first range; results are
    returned in range order. A child that fails (an exception, a signal, a
    result that does not arrive whole) sends nothing and its range is
    computed again here, so an error is raised here, in range order, exactly
    as a sequential pass raises it. Without ``_can_fork`` it is that
    sequential pass.
    """
    if len(ranges) < 2 or not _can_fork():
        return [work(lo, hi) for lo, hi in ranges]
    children: dict[int, tuple[int, int]] = {}  # range index -> (pid, read end of its pipe), until reaped
    try:
        for n, (lo, hi) in enumerate(ranges[1:], start=1):
            try:
                children[n] = _fork_worker(work, lo, hi)
            except OSError:  # no more processes: the ranges left are computed here
                break
        results = [work(*ranges[0])]
        for n, (lo, hi) in enumerate(ranges[1:], start=1):
            ok, value = _child_result(*children.pop(n)) if n in children else (False, None)
            results.append(value if ok else work(lo, hi))
        return results
    finally:
        for pid, fd in children.values():  # left by an exception (an interrupt): stop and reap them
            with contextlib.suppress(OSError):
                os.close(fd)
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)


_F_SETPIPE_SZ = 1031  # Linux fcntl: a pipe's capacity (default 64 KiB)
_PIPE_BYTES = 1 << 20
_SIZES = struct.Struct("<QQ")  # pickle stream bytes, number of out-of-band buffers


def _fork_worker(work: Callable[[int, int], Any], lo: int, hi: int) -> tuple[int, int]:
    """Fork a child that sends ``work(lo, hi)`` back; return its pid and the read end of its pipe.

    The result goes as a protocol-5 pickle with out-of-band buffers (the
    numpy arrays' memory is written to the pipe as it is, not copied into
    the pickle first): sizes, pickle stream, then each buffer.
    """
    import fcntl  # POSIX only, as fork is

    read_fd, write_fd = os.pipe()
    with contextlib.suppress(OSError):
        fcntl.fcntl(write_fd, _F_SETPIPE_SZ, _PIPE_BYTES)
    pid = os.fork()
    if pid == 0:  # the child: compute, send, leave without running the parent's exit handlers
        status = 1
        try:
            os.close(read_fd)
            buffers: list[pickle.PickleBuffer] = []
            stream = pickle.dumps(work(lo, hi), protocol=5, buffer_callback=buffers.append)
            raws = [b.raw() for b in buffers]
            with os.fdopen(write_fd, "wb", buffering=0) as out:
                for part in (_SIZES.pack(len(stream), len(raws)), struct.pack(f"<{len(raws)}Q", *(r.nbytes for r in raws)), stream, *raws):
                    view = memoryview(part)
                    while len(view):
                        view = view[out.write(view) :]
            status = 0
        except BaseException:  # noqa: BLE001 - the parent recomputes the range and raises the error itself
            pass
        finally:
            os._exit(status)
    os.close(write_fd)
    return pid, read_fd


def _read_exact(pipe: io.FileIO, size: int) -> bytearray | None:
    """``size`` bytes from ``pipe``, ``None`` if it ends first."""
    data = bytearray(size)
    view = memoryview(data)
    while len(view):
        got = pipe.readinto(view)
        if not got:
            return None
        view = view[got:]
    return data


def _child_result(pid: int, fd: int) -> tuple[bool, Any]:
    """``(True, result)`` of a child that finished, else ``(False, None)``; reaps it and closes ``fd``."""
    try:
        with os.fdopen(fd, "rb", buffering=0) as pipe:
            value = _receive(pipe)
    except BaseException:  # an interrupt while waiting: stop the child, reap it, go on with the interrupt
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    _, status = os.waitpid(pid, 0)
    return (True, value[0]) if status == 0 and value is not None else (False, None)


def _receive(pipe: io.FileIO) -> tuple[Any] | None:
    """What ``_fork_worker``'s child sent, as a 1-tuple; ``None`` if it did not arrive whole."""
    head = _read_exact(pipe, _SIZES.size)
    if head is None:
        return None
    stream_size, count = _SIZES.unpack(head)
    sizes = _read_exact(pipe, 8 * count)
    stream = _read_exact(pipe, stream_size) if sizes is not None else None
    if stream is None:
        return None
    buffers = [_read_exact(pipe, size) for size in struct.unpack(f"<{count}Q", sizes)]
    if any(b is None for b in buffers):
        return None
    try:
        return (pickle.loads(stream, buffers=buffers),)
    except Exception:  # noqa: BLE001 - a damaged payload: recompute
        return None


def _recovery_note(scan: _Scan, size: int) -> str:
    if scan.cut_at is not None and scan.cut_at < size:
        tail = f"the last {size - scan.cut_at} bytes (an incomplete record) were ignored"
    else:
        tail = "no incomplete record at the end"
    where = "after its data section" if scan.data_end else "before its summary"
    return f"never finished: the file ends {where} with no footer; {tail}"


# ------------------------------------------------------------------ columns
class _TopicColumns:
    """Builds one topic's numpy columns batch by batch (bounded temporaries, one concatenation at the end).

    JSON messages are decoded with msgspec into a struct of only the wanted
    fields (others are skipped, about three times faster than decoding dicts
    and picking fields). Messages are gathered over chunks into batches of
    about ``batch_bytes`` of JSON, each decoded in one call and turned into
    numpy arrays at once, so the per-call costs are paid per batch, not per
    chunk.
    """

    def __init__(
        self, info: ChannelInfo, wanted: list[str] | None, *, path: Path, first: bytes | None, batch_bytes: int = 4 << 20
    ) -> None:
        import msgspec

        self.topic, self.path, self.raw = info.topic, path, info.schema is None
        self.times: list[np.ndarray] = []
        self.parts: dict[str, list[np.ndarray]] = {}
        self.batch: list[bytes] = []
        self.batch_bytes, self.pending_bytes = batch_bytes, 0
        if self.raw:
            return
        properties: dict[str, Any] = dict(info.schema.get("properties", {}))
        if not properties and first is not None:
            properties = {key: {} for key in _decode_objects([first], topic=info.topic, path=path)[0]}
        if wanted is not None:
            properties = {name: properties.get(name, {}) for name in wanted}
        self.names = [name for name in properties if name not in TIME_KEYS]
        self.properties = properties
        row = msgspec.defstruct(
            "Row",
            [(f"f{i}", object, None) for i in range(len(self.names))],
            rename={f"f{i}": n for i, n in enumerate(self.names)},
            gc=False,  # rows are not tracked by the cyclic GC: no collections while decoding a million
        )
        self.decoder = msgspec.json.Decoder(list[row])
        self.getters = [operator.attrgetter(f"f{i}") for i in range(len(self.names))]

    def _columns_of(self, values: list[Any], name: str) -> dict[str, list[Any]]:
        prop = self.properties[name]
        if prop.get("type") == "object" and "properties" in prop:
            return {f"{name}_{sub}": [v.get(sub) if isinstance(v, dict) else None for v in values] for sub in prop["properties"]}
        return {name: values}

    def _prop(self, column: str) -> dict[str, Any]:
        if column in self.properties:
            return self.properties[column]
        name, sub = next((n, column[len(n) + 1 :]) for n in self.names if column.startswith(f"{n}_"))
        return self.properties[name]["properties"][sub]

    def add(self, log_times: np.ndarray, datas: list[bytes]) -> None:
        if not datas:
            return
        self.times.append(log_times)
        if self.raw:
            data = np.empty(len(datas), dtype=object)
            data[:] = datas
            self.parts.setdefault("data", []).append(data)
            return
        piece = b",".join(datas)
        self.batch.append(piece)
        self.pending_bytes += len(piece)
        if self.pending_bytes >= self.batch_bytes:
            self._decode_batch()

    def _decode_batch(self) -> None:
        import msgspec

        if not self.batch:
            return
        text = b"[" + b",".join(self.batch) + b"]"
        self.batch, self.pending_bytes = [], 0
        try:
            rows = self.decoder.decode(text)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise LogFormatError(f"channel {self.topic!r} of {self.path} holds a message that is not a JSON object: {exc}") from exc
        del text
        for name, getter in zip(self.names, self.getters):
            for column, values in self._columns_of(list(map(getter, rows)), name).items():
                try:
                    array = _column(values, self._prop(column))
                except (TypeError, ValueError) as exc:
                    raise LogFormatError(
                        f"field {column!r} of channel {self.topic!r} in {self.path} holds a value of another type "
                        f"than its schema's {self._prop(column).get('type')!r}: {exc}"
                    ) from exc
                self.parts.setdefault(column, []).append(array)

    def take(self) -> tuple[list[np.ndarray], dict[str, list[np.ndarray]]]:
        """What was gathered so far, ``(times, parts)``, handed over (see ``merge``) and cleared here."""
        self._decode_batch()
        state = (self.times, self.parts)
        self.times, self.parts = [], {}
        return state

    def merge(self, state: tuple[list[np.ndarray], dict[str, list[np.ndarray]]]) -> None:
        """Append a ``take`` of later chunks."""
        times, parts = state
        self.times.extend(times)
        for column, arrays in parts.items():
            self.parts.setdefault(column, []).extend(arrays)

    def finish(self, wall_ns0: int) -> dict[str, np.ndarray]:
        self._decode_batch()
        times = np.concatenate(self.times).astype(np.int64) if self.times else np.zeros(0, dtype=np.int64)
        in_order = bool(np.all(times[1:] >= times[:-1]))  # then the stable sort below is the identity
        order = None if in_order else np.argsort(times, kind="stable")
        out: dict[str, np.ndarray] = {"log_time_ns": times if in_order else times[order]}
        out["time_s"] = (out["log_time_ns"] - wall_ns0) / 1e9
        if self.raw:
            columns = ["data"]
        else:
            columns = [c for name in self.names for c in self._columns_of([], name)]
        for column in columns:
            parts = self.parts.get(column)
            if not parts:
                array = np.empty(0, dtype=object) if self.raw else _column([], self._prop(column))
            else:
                array = _concatenate(parts)
            out[column] = array if in_order else array[order]
        return out


def _concatenate(parts: list[np.ndarray]) -> np.ndarray:
    """Chunks' arrays of one field as one; rows of unequal width become an object array of lists."""
    if all(p.ndim == 1 and p.dtype != object for p in parts) or all(p.dtype == object for p in parts):
        return np.concatenate(parts)
    widths = {p.shape[1] for p in parts if p.ndim == 2 and len(p)}
    if all(p.ndim == 2 or len(p) == 0 for p in parts) and len(widths) <= 1:
        width = widths.pop() if widths else 0
        return np.concatenate([p.reshape(len(p), width) for p in parts])
    rows: list[Any] = []
    for p in parts:
        rows.extend(p.tolist())
    column = np.empty(len(rows), dtype=object)
    column[:] = rows
    return column


def _decode_objects(datas: list[bytes], *, topic: str, path: Path) -> list[Any]:
    """``datas`` decoded as one JSON array (msgspec: ~3x the stdlib's speed)."""
    import msgspec

    if not datas:
        return []
    try:
        return msgspec.json.decode(b"[" + b",".join(datas) + b"]")
    except msgspec.DecodeError as exc:
        raise LogFormatError(f"channel {topic!r} of {path} holds a message that is not JSON: {exc}") from exc


def _column(values: list[Any], prop: dict[str, Any]) -> np.ndarray:
    kinds = prop.get("type")
    kinds = set(kinds) if isinstance(kinds, list) else {kinds}
    kinds.discard("null")
    if kinds == {"integer"}:
        if None not in values:
            return np.array(values, dtype=np.int64)
        return np.array(values, dtype=np.float64)
    if kinds == {"number"}:
        return np.array(values, dtype=np.float64)
    if kinds == {"boolean"}:
        return np.array(list(map(bool, values)), dtype=bool)
    if kinds == {"array"}:
        lengths = {len(v) for v in values if isinstance(v, list)}
        if len(lengths) == 1 and all(isinstance(v, list) for v in values):
            return np.array(values, dtype=np.float64).reshape(len(values), lengths.pop())
        if not values:
            return np.zeros((0, 0), dtype=np.float64)
    column = np.empty(len(values), dtype=object)
    column[:] = values
    return column
