"""The MCAP run-log writer; it meets the recorder port of ``autopilot/recording.py`` structurally.

The control loop calls :meth:`McapRecorder.record` / :meth:`McapRecorder.record_raw`
from its own thread. Each call only appends ``(topic, mono_ns, payload)`` to a
bounded in-memory queue (a ``collections.deque`` guarded by its length, no
lock, no allocation beyond the tuple) and returns; when the queue is full the
record is dropped and counted. A writer thread owns the MCAP writer (:mod:`logs.mcap_writer`): it
encodes JSON payloads, writes messages into zstd-compressed chunks, and at
least every ``flush_period_s`` closes the chunk in progress and flushes (and
by default fsyncs) the file, so a process killed with SIGKILL loses at most
the last flush period. ``close()`` drains the queue and finishes the file
(summary, footer); a file that was never finished is still readable by
``logs.reader.open_run``.

File layout (what a reader may rely on; ``logs/run_file.py`` opens the file
and writes everything before the first message):

* header, then the ``run`` metadata record and every attachment, written
  before the first message, so an unfinished file has them;
* one schema and channel per topic of ``logs.channels.ALL_CHANNELS``,
  registered up front (JSON Schema for JSON channels, schema-less for the raw
  MAVLink channels);
* messages in chunks, each chunk followed by its message indexes;
* a ``/recorder`` message (records written, dropped, failed) at every flush
  and at close, stamped with the latest record time written so far (so a
  replay with the original's ``run_clock`` stays on that clock); at close a
  ``run_end`` metadata record (``records``, ``dropped``, ``failed``,
  ``end_time_utc``, ``last_record_mono_ns``, ``ended`` and whatever
  :meth:`McapRecorder.set_run_end` added), then the summary.

Run clock: MCAP ``log_time`` (and ``publish_time``) of a record is
``wall_ns0 + (mono_ns - mono_ns0)`` where ``(wall_ns0, mono_ns0)`` are
``time.time_ns()`` and ``time.monotonic_ns()`` read together when the
recorder is created (or given as ``run_clock``, e.g. by replay so a replayed
run keeps the original's times). Both numbers are in the ``run`` metadata as
``run_clock_wall_ns`` and ``run_clock_mono_ns``, so a reader maps log times
back to the bridge's monotonic clock exactly.

GIL: a writer thread holding the interpreter lock delays the loop's thread
when it wakes up by up to the interpreter's switch interval (5 ms by
default). The writer gives the lock up every 32 records (``time.sleep(0)``),
and while a recorder is open it lowers ``sys.setswitchinterval`` to
``gil_switch_interval_s`` (default 0.5 ms) if it was higher, restoring the
previous value at close; pass ``None`` to leave it alone.
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from logs.channels import (
    ALL_CHANNELS,
    METADATA_RUN_END,
    RECORDER,
    Channel,
)
from logs.errors import LogError
from logs.payloads import encode_payload
from logs.run_file import open_new_file, run_metadata, start_file

#: Default bound of the record queue: 30 s of a 400 Hz loop at ~10 records a tick.
DEFAULT_QUEUE_SIZE = 120_000
#: Default longest time between two flushes (a SIGKILL loses at most this much).
DEFAULT_FLUSH_PERIOD_S = 0.5
#: Default uncompressed size at which a chunk is closed early.
DEFAULT_CHUNK_SIZE_BYTES = 256 * 1024
#: Default GIL switch interval while a recorder is open (see module docstring).
DEFAULT_GIL_SWITCH_INTERVAL_S = 0.0005
#: How often the writer thread wakes to drain the queue.
_POLL_PERIOD_S = 0.02
#: The writer checks the flush clock every this many records while draining.
_FLUSH_CHECK_EVERY = 256
#: The writer gives up the GIL every this many records (~100 µs of work).
_YIELD_EVERY = 32



def _check_options(
    queue_size: int, flush_period_s: float, chunk_size_bytes: int, gil_switch_interval_s: float | None
) -> None:
    """``LogError`` naming the option, the value and what is allowed, for ``McapRecorder.create``."""
    if queue_size < 1:
        raise LogError(f"queue_size must be at least 1, got {queue_size}")
    if not 0.0 < flush_period_s <= 1.0:
        raise LogError(f"flush_period_s must be in (0, 1] s, got {flush_period_s}")
    if chunk_size_bytes < 1024:
        raise LogError(f"chunk_size_bytes must be at least 1024, got {chunk_size_bytes}")
    if gil_switch_interval_s is not None and gil_switch_interval_s <= 0.0:
        raise LogError(f"gil_switch_interval_s must be positive or None, got {gil_switch_interval_s}")


class McapRecorder:
    """Writes one run's MCAP file from a bounded queue on a writer thread.

    Build with :meth:`create`; use as a context manager (or call
    :meth:`close`). ``record``/``record_raw`` never block and never raise.
    The payload handed to ``record`` is owned by the recorder from then on:
    the caller must not mutate it afterwards (it is encoded later, on the
    writer thread).

    Counters, readable from any thread at any time:

    * ``records``: records accepted into the queue;
    * ``dropped``: records refused (queue full, or the recorder closed);
    * ``written``: records written to the file;
    * ``failed``: records accepted but not written (unknown topic, payload
      not JSON-encodable, raw bytes on a JSON topic or the reverse).
    """

    __slots__ = (
        "_channel_ids",
        "_closed",
        "_dropped",
        "_encodings",
        "_error",
        "_failed",
        "_file",
        "_flush_period_s",
        "_fsync",
        "_last_mono_ns",
        "_lock",
        "_mono_ns0",
        "_open",
        "_path",
        "_previous_switch_interval_s",
        "_queue",
        "_queue_size",
        "_records",
        "_run_end",
        "_sequences",
        "_stop",
        "_thread",
        "_wall_ns0",
        "_writer",
        "_written",
    )

    def __init__(self) -> None:
        raise TypeError("build a McapRecorder with McapRecorder.create(...)")

    @classmethod
    def create(
        cls,
        path_or_dir: str | os.PathLike[str] | None = None,
        *,
        aircraft_name: str,
        metadata: Mapping[str, Any] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        fsync: bool = True,
        run_clock: tuple[int, int] | None = None,
        gil_switch_interval_s: float | None = DEFAULT_GIL_SWITCH_INTERVAL_S,
        channels: Iterable[Channel] = ALL_CHANNELS,
    ) -> McapRecorder:
        """Open a new run log and start its writer thread.

        ``path_or_dir``: a ``.mcap`` path that must not exist (never overwritten),
        or a directory (any other path; created if needed) to hold ``<UTC
        timestamp>-<aircraft>.mcap`` (``-1``, ``-2``, ... if taken); ``None``
        means ``runs/``. ``aircraft_name`` goes into that name and the ``run``
        metadata; ``metadata`` adds to the ``run`` metadata (values become
        strings), overriding its defaults ``software_version``,
        ``command_line``, ``host``, ``start_time_utc``, ``aircraft``.
        ``attachments``: name (``logs.channels.ATTACHMENT_*``) -> bytes, media
        type by extension (``.json``, ``.toml``, ``.txt``).
        ``queue_size`` (default 120 000) bounds the records waiting for the
        writer: beyond it they are dropped and counted. ``flush_period_s``
        (default 0.5 s, at most 1 s) is the longest time between two flushes
        (chunk closed, file flushed); a chunk closes earlier at
        ``chunk_size_bytes`` uncompressed (default 256 KiB). ``fsync``
        (default ``True``) syncs each flush, so a power loss also loses at
        most one flush period. ``run_clock`` ``(wall_ns0, mono_ns0)`` anchors
        ``log_time`` (default: ``time.time_ns()``, ``time.monotonic_ns()``
        now). ``gil_switch_interval_s`` bounds ``sys.getswitchinterval()``
        while open (default 0.5 ms; ``None``: left alone). ``channels`` (default
        all of ``logs.channels``) are registered.
        """
        _check_options(queue_size, flush_period_s, chunk_size_bytes, gil_switch_interval_s)
        clock = run_clock if run_clock is not None else (time.time_ns(), time.monotonic_ns())
        wall_ns0, mono_ns0 = int(clock[0]), int(clock[1])
        start_utc = datetime.fromtimestamp(wall_ns0 / 1e9, UTC)
        path, file = open_new_file(path_or_dir, aircraft_name, start_utc)
        try:
            started = start_file(
                file,
                chunk_size_bytes=chunk_size_bytes,
                channels=tuple(channels),
                run_metadata=run_metadata(aircraft_name, metadata, wall_ns0, mono_ns0, start_utc, queue_size),
                attachments=dict(attachments or {}),
                log_time_ns=wall_ns0,
            )
        except Exception as exc:
            file.close()
            raise LogError(f"cannot start run log {path}: {exc}") from exc
        self = object.__new__(cls)
        self._init(path, file, started, queue_size, flush_period_s, fsync, (wall_ns0, mono_ns0))
        self._start_writer(gil_switch_interval_s)
        return self

    def _init(
        self,
        path: Path,
        file: BinaryIO,
        started: tuple[Any, dict[str, int], dict[str, bool]],
        queue_size: int,
        flush_period_s: float,
        fsync: bool,
        run_clock: tuple[int, int],
    ) -> None:
        """Every field but the writer thread's, on a started file (``create`` is the only caller)."""
        self._path = path
        self._file = file
        self._writer, self._channel_ids, self._encodings = started
        self._queue = collections.deque()
        self._queue_size = int(queue_size)
        self._flush_period_s = float(flush_period_s)
        self._fsync = bool(fsync)
        self._wall_ns0, self._mono_ns0 = run_clock
        self._records = 0
        self._dropped = 0
        self._written = 0
        self._failed = 0
        self._error: BaseException | None = None
        self._run_end: dict[str, str] = {}
        self._closed = False
        self._last_mono_ns = self._mono_ns0
        self._sequences: dict[str, int] = {}

    def _start_writer(self, gil_switch_interval_s: float | None) -> None:
        """Lower the GIL switch interval if asked (restored at close), open the queue, start the writer thread."""
        self._previous_switch_interval_s = None
        if gil_switch_interval_s is not None and sys.getswitchinterval() > gil_switch_interval_s:
            self._previous_switch_interval_s = sys.getswitchinterval()
            sys.setswitchinterval(gil_switch_interval_s)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._open = True
        self._thread = threading.Thread(target=self._run_writer, name=f"mcap-writer {self._path.name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ port
    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        """Queue one JSON record for ``topic`` at ``mono_ns``; never blocks, never raises."""
        if self._open and len(self._queue) < self._queue_size:
            self._queue.append((topic, mono_ns, payload, False))
            self._records += 1
        else:
            self._dropped += 1

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        """Queue one raw MAVLink frame for ``topic`` at ``mono_ns``; never blocks, never raises."""
        if self._open and len(self._queue) < self._queue_size:
            self._queue.append((topic, mono_ns, data, True))
            self._records += 1
        else:
            self._dropped += 1

    def pump(self, max_records: int) -> int:
        """Write up to ``max_records`` queued records on the calling thread; how many it wrote.

        For a caller with idle time that would otherwise spin (the lockstep
        loop while the simulator steps): the records are written in that
        time instead of on the writer thread, which saves handing the
        interpreter lock back and forth. Never waits: if the writer thread
        is writing, it returns 0 at once. Chunk compression, flushes and
        fsync stay on the writer thread.
        """
        if not self._queue or self._error is not None or not self._lock.acquire(blocking=False):
            return 0
        try:
            return self._write_queued(max_records)
        except Exception as exc:  # noqa: BLE001 - never into the caller's loop; the writer thread reports it
            self._error = exc
            self._open = False
            self._queue.clear()
            return 0
        finally:
            self._lock.release()

    # -------------------------------------------------------------- counters
    @property
    def path(self) -> Path:
        return self._path

    @property
    def records(self) -> int:
        return self._records

    @property
    def dropped(self) -> int:
        return self._dropped

    @property
    def written(self) -> int:
        return self._written

    @property
    def failed(self) -> int:
        return self._failed

    @property
    def queue_size(self) -> int:
        """The queue's bound: beyond it, records are dropped."""
        return self._queue_size

    @property
    def queued(self) -> int:
        """Records waiting for the writer thread right now."""
        return len(self._queue)

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread, if any (records are then dropped)."""
        return self._error

    @property
    def run_clock(self) -> tuple[int, int]:
        """``(wall_ns0, mono_ns0)``: ``log_time = wall_ns0 + (mono_ns - mono_ns0)``."""
        return (self._wall_ns0, self._mono_ns0)

    # ------------------------------------------------------------- lifecycle
    def set_run_end(self, **values: Any) -> None:
        """Extra ``run_end`` metadata written at close (e.g. ``ticks=1200``); values become strings."""
        self._run_end.update({str(k): str(v) for k, v in values.items()})

    def close(self, *, ended: str = "clean", timeout_s: float = 30.0) -> None:
        """Stop accepting records, write what is queued, finish the file.

        ``ended`` goes to the ``run_end`` metadata (``clean``, ``signal``,
        ``error``). Idempotent. Raises :class:`LogError` if the writer thread
        failed (the file then holds what was written before the failure) or
        does not finish within ``timeout_s``.
        """
        if self._closed:
            return
        self._closed = True
        self._open = False
        self._run_end.setdefault("ended", ended)
        self._stop.set()
        self._thread.join(timeout_s)
        if self._previous_switch_interval_s is not None:
            sys.setswitchinterval(self._previous_switch_interval_s)
        if self._thread.is_alive():
            raise LogError(f"run log writer for {self._path} did not finish within {timeout_s} s")
        if self._error is not None:
            raise LogError(f"run log {self._path} could not be written: {self._error}") from self._error

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            ended = "clean"
        elif issubclass(exc_type, KeyboardInterrupt):
            ended = "signal"
        else:
            ended = "error"
        self.close(ended=ended)

    # ----------------------------------------------------------- writer side
    def _run_writer(self) -> None:
        try:
            last_flush = time.monotonic()
            while True:
                stopping = self._stop.wait(_POLL_PERIOD_S)
                if self._error is not None:
                    raise self._error
                last_flush = self._drain(last_flush)
                if self._writer.chunk_full:  # filled by pump() on another thread
                    with self._lock:
                        self._writer.close_chunk()
                if time.monotonic() - last_flush >= self._flush_period_s:
                    with self._lock:
                        self._flush()
                    last_flush = time.monotonic()
                if stopping:
                    self._drain(last_flush)
                    break
            with self._lock:
                self._finish()
        except BaseException as exc:  # noqa: BLE001 - the thread must record any failure
            self._error = exc
            self._open = False
            self._queue.clear()
            try:
                self._file.close()
            except OSError:
                pass

    def _drain(self, last_flush: float) -> float:
        queue = self._queue
        n = 0
        while queue:
            with self._lock:
                n += self._write_queued(_YIELD_EVERY)
                if self._writer.chunk_full:
                    self._writer.close_chunk()
            time.sleep(0)  # give up the GIL: a loop thread waiting for it runs now, not at the switch interval
            if n >= _FLUSH_CHECK_EVERY and time.monotonic() - last_flush >= self._flush_period_s:
                n = 0
                with self._lock:
                    self._flush()
                last_flush = time.monotonic()
        return last_flush

    def _write_queued(self, max_records: int) -> int:
        """Write up to ``max_records`` from the queue (the caller holds ``_lock``); how many."""
        queue = self._queue
        n = 0
        while queue and n < max_records:
            self._write_one(*queue.popleft())
            n += 1
        return n

    def _write_one(self, topic: str, mono_ns: int, payload: Any, raw: bool) -> None:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None or self._encodings[topic] != raw:
            self._failed += 1
            return
        if raw:
            if not isinstance(payload, (bytes, bytearray, memoryview)):
                self._failed += 1
                return
            data = bytes(payload)
        else:
            try:
                data = encode_payload(payload)
            except (TypeError, ValueError, OverflowError, RecursionError):
                self._failed += 1
                return
        sequence = self._sequences.get(topic, 0)
        self._sequences[topic] = sequence + 1
        mono_ns = int(mono_ns)
        if mono_ns > self._last_mono_ns:
            self._last_mono_ns = mono_ns
        log_time = self._wall_ns0 + (mono_ns - self._mono_ns0)
        self._writer.add_message(channel_id, log_time=log_time, data=data, publish_time=log_time, sequence=sequence)
        self._written += 1

    def _write_stats(self) -> None:
        """A ``/recorder`` message stamped with the latest record time written (the data's own clock)."""
        mono_ns = self._last_mono_ns
        stats = {"mono_ns": mono_ns, "records": self._written, "dropped": self._dropped, "failed": self._failed}
        channel_id = self._channel_ids.get(RECORDER.topic)
        if channel_id is not None:
            log_time = self._wall_ns0 + (mono_ns - self._mono_ns0)
            sequence = self._sequences.get(RECORDER.topic, 0)
            self._sequences[RECORDER.topic] = sequence + 1
            self._writer.add_message(
                channel_id, log_time=log_time, data=encode_payload(stats), publish_time=log_time, sequence=sequence
            )

    def _flush(self) -> None:
        self._write_stats()
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def _finish(self) -> None:
        self._write_stats()
        run_end = {
            "records": str(self._written),
            "dropped": str(self._dropped),
            "failed": str(self._failed),
            "end_time_utc": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "last_record_mono_ns": str(self._last_mono_ns),
            **self._run_end,
        }
        self._writer.add_metadata(METADATA_RUN_END, run_end)
        self._writer.finish()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._file.close()


