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
MiB of JSON per msgspec call; for runs of at least ``logs.workers.PARALLEL_MIN_MESSAGES``
wanted messages it splits the chunks into contiguous shares decoded by
forked worker processes (Linux, and only while this process runs no other
Python thread), whose columns come back through pipes and are joined in
chunk order: the arrays, and any error, are those of a single pass.

Where each part lives: ``logs/mcap_scan.py`` the first pass over the
records, ``logs/chunks.py`` a chunk's records, ``logs/columns.py`` the array
types, ``logs/workers.py`` the forked workers; this module the run as a
whole (:func:`open_run`, :class:`Run`).
"""

from __future__ import annotations

import heapq
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from logs.channels import BY_TOPIC, METADATA_RUN, METADATA_RUN_END, RECORDER
from logs.chunks import ChunkReader, index_chunk, message_slices
from logs.columns import TopicColumns, decode_objects
from logs.errors import LogFormatError
from logs.mcap_scan import Attachment, Chunk, Scan, recovery_note, scan_file
from logs.workers import default_workers, in_forked_workers, split_evenly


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
class Message:
    """One message in time order: ``payload`` is a dict (JSON channel) or ``bytes`` (raw)."""

    topic: str
    log_time_ns: int
    payload: Any


def open_run(path: str | os.PathLike[str], *, validate_crcs: bool = True) -> Run:
    """Open the run log at ``path`` (finished or not); raise ``LogFormatError`` if unusable.

    ``validate_crcs`` checks each chunk's and attachment's CRC-32 when it is
    decompressed or read (default ``True``).
    """
    path = Path(path)
    try:
        size, scan = scan_file(path)
    except OSError as exc:
        raise LogFormatError(f"cannot read run log {path}: {exc}") from exc
    return Run(path, size, scan, validate_crcs=validate_crcs)


class Run:
    """A run log opened by :func:`open_run`. Data is read lazily from the file."""

    def __init__(self, path: Path, size: int, scan: Scan, *, validate_crcs: bool) -> None:
        self.path = path
        self.size_bytes = size
        self._scan = scan
        self._validate_crcs = validate_crcs
        self._cache: tuple[int, bytes] | None = None
        self._complete_indexes()
        self.finished: bool = scan.footer
        self.recovered: bool = not scan.footer
        self.recovery_note: str = recovery_note(scan, size) if self.recovered else ""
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
        """``records``, ``dropped``, ``failed`` at the end: ``run_end`` if finished, else the last ``/recorder``."""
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
        at least ``logs.workers.PARALLEL_MIN_MESSAGES`` messages); the first damaged chunk
        in file order is the one reported either way.
        """
        chunks = self._scan.chunks

        def check(lo: int, hi: int) -> int:
            with self._chunks() as reader:
                for chunk in chunks[lo:hi]:
                    reader.data(chunk)
            return hi - lo

        ranges = split_evenly(len(chunks), workers if workers is not None else default_workers(self.message_count))
        return sum(in_forked_workers(check, ranges))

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
        ``logs.workers.MAX_WORKERS``, for runs of at least ``logs.workers.PARALLEL_MIN_MESSAGES``
        wanted messages; 1 otherwise). See :func:`logs.workers.in_forked_workers`: the
        result is the same for any number.
        """
        topics = list(topics)
        wall_ns0 = self.run_clock[0] if self.run_clock else (self.start_ns or 0)
        builders: dict[int, TopicColumns] = {}
        for topic in topics:
            info = self.channel(topic)
            wanted = None if fields is None or topic not in fields else list(fields[topic])
            builders[info.id] = TopicColumns(info, wanted, path=self.path, first=self._first_data(info))
        chunks = [c for c in self._scan.chunks if any(cid in builders and len(e) for cid, e in (c.index or {}).items())]
        messages = sum(len(e) for c in chunks for cid, e in c.index.items() if cid in builders)
        ranges = split_evenly(len(chunks), workers if workers is not None else default_workers(messages))
        parts = in_forked_workers(lambda lo, hi: self._fill(builders, chunks[lo:hi]), ranges)
        for part in parts:
            for cid, state in part.items():
                builders[cid].merge(state)
        return {topic: builders[self.channel(topic).id].finish(wall_ns0) for topic in topics}

    def _fill(self, builders: dict[int, TopicColumns], chunks: list[Chunk]) -> dict[int, tuple[list, dict]]:
        """Decode ``chunks`` into ``builders``; return and clear what they gathered (``TopicColumns.take``)."""
        with self._chunks() as reader:
            for chunk in chunks:
                buf = reader.data(chunk)
                present = [(cid, e) for cid, e in chunk.index.items() if cid in builders and len(e)]
                # one call for every channel
                datas = message_slices(buf, np.concatenate([e["offset"] for _, e in present]))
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
        # log_time, chunk, offset (write order on ties), channel, payload
        heap: list[tuple[int, int, int, int, Any]] = []
        i = 0
        with self._chunks() as reader:
            while i < len(chunks) or heap:
                while i < len(chunks) and (not heap or chunks[i].start_ns <= heap[0][0]):
                    buf = reader.data(chunks[i])
                    for channel_id, entries in (chunks[i].index or {}).items():
                        info = wanted.get(channel_id)
                        if info is None:
                            continue
                        payloads: list[Any] = message_slices(buf, entries["offset"])
                        if decode and info.schema is not None:
                            payloads = self._decode(info.topic, payloads)
                        times, offsets = entries["log_time"].tolist(), entries["offset"].tolist()
                        for t, offset, payload in zip(times, offsets, payloads):
                            heapq.heappush(heap, (t, i, offset, channel_id, payload))
                    i += 1
                if not heap:
                    continue
                t, _, _, channel_id, payload = heapq.heappop(heap)
                yield Message(wanted[channel_id].topic, t, payload)

    # ------------------------------------------------------------- internals
    def _decode(self, topic: str, datas: list[bytes]) -> list[dict[str, Any]]:
        return decode_objects(datas, topic=topic, path=self.path)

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
                    datas[ids[cid]].extend(message_slices(buf, entries["offset"]))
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

    def _chunk_data(self, chunk: Chunk) -> bytes:
        if self._cache is not None and self._cache[0] == chunk.offset:
            return self._cache[1]
        with self._chunks() as chunks:
            data = chunks.data(chunk)
        self._cache = (chunk.offset, data)
        return data

    def _chunks(self) -> ChunkReader:
        return ChunkReader(self.path, validate_crc=self._validate_crcs)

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
            index = index_chunk(self.path, chunk, buf, scan)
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
            count = counts.get(cid, 0)
            infos.append(ChannelInfo(cid, topic, encoding, schema_name, schema, count, first.get(cid), last.get(cid)))
        return infos
