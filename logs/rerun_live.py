"""The live Rerun sink: the recorder port, feeding a viewer off the control thread.

:class:`RerunSink` implements ``autopilot.recording.Recorder``. On the loop's
thread ``record`` only appends the record to a bounded queue (a full queue
drops the record and counts it); ``record_raw`` queues received frames the
same way (the background thread keeps only ``SERVO_OUTPUT_RAW``, the
elevator the vehicle reports) and counts sent ones as ignored. A background thread wakes every
``flush_period_s``, hands the queued records to ``logs.rerun_convert``'s
converter and sends the batch with ``send_columns``, so a run watched live has
the same entity paths as the same run converted from its MCAP log.

Nothing here raises into the loop: a record the converter cannot use, a
failing send or a viewer that cannot be reached gives one
:class:`RerunSinkWarning` per kind of failure and a counter in
:attr:`RerunSink.stats`.

Targets (:class:`RerunTarget`, the ``--rerun`` option):

* ``off``: no sink (``rerun`` is not even imported);
* ``spawn``: start a local viewer (listening on 127.0.0.1 only) and stream to it;
* ``save PATH``: write an ``.rrd`` file (refuses to overwrite one);
* ``connect URL``: stream to a viewer elsewhere, e.g. on the ground laptop
  (``rerun+http://HOST:9876/proxy``; without a URL, the local default).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logs.channels import MAVLINK_IN
from logs.errors import LogError
from logs.rerun_layout import APPLICATION_ID

if TYPE_CHECKING:
    import rerun as rr

    from design.controller_file import ControllerFile
    from logs.rerun_design import OutputLimits, Predictor

MODES = ("off", "spawn", "save", "connect")
_RAW_IN = MAVLINK_IN.topic

#: The background thread gives up the GIL this often while converting
#: (about 100 µs of work), and between two ``send_columns``, so a waking control
#: thread waits for a short slice of work, not for the interpreter's switch
#: interval (5 ms by default).
_YIELD_EVERY_RECORDS = 32


def _yield_gil() -> None:
    time.sleep(0)


class RerunSinkWarning(RuntimeWarning):
    """The live Rerun view lost data or could not reach its viewer; the run goes on."""


@dataclass(frozen=True)
class RerunTarget:
    """Where the live view goes: ``mode`` in :data:`MODES`, with its ``path`` or ``url``."""

    mode: str
    path: Path | None = None
    url: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise LogError(f"--rerun mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.mode == "save" and self.path is None:
            raise LogError("--rerun save needs a PATH for the .rrd file, e.g. --rerun save run.rrd")
        if self.mode != "save" and self.path is not None:
            raise LogError(f"--rerun {self.mode} takes no path, got {str(self.path)!r}")
        if self.mode != "connect" and self.url is not None:
            raise LogError(f"--rerun {self.mode} takes no URL, got {self.url!r}")

    @classmethod
    def parse(cls, value: str | Sequence[str]) -> RerunTarget:
        """From the option's words: ``off``, ``spawn``, ``save PATH``, ``connect [URL]``.

        A single string is split on whitespace or one ``=`` (``save=run.rrd``).
        """
        if isinstance(value, str):
            words = value.split("=", 1) if "=" in value else value.split()
        else:
            words = [str(w) for w in value]
        if not words or len(words) > 2:
            raise LogError(
                f"--rerun takes 'off', 'spawn', 'save PATH' or 'connect [URL]', got {' '.join(words)!r}"
            )
        mode, arg = words[0], (words[1] if len(words) == 2 else None)
        if mode == "save":
            return cls("save", path=Path(arg) if arg is not None else None)
        if mode == "connect":
            return cls("connect", url=arg)
        if arg is not None:
            raise LogError(f"--rerun {mode} takes no argument, got {arg!r}")
        return cls(mode)


@dataclass(frozen=True)
class SinkStats:
    """What the sink did.

    ``records`` taken by the converter; ``dropped``: not drawn because the
    queue was full, the sink closed or the viewer could not be attached;
    ``raw_ignored``: raw MAVLink frames not drawn (all but received
    ``SERVO_OUTPUT_RAW``); ``bad_records``: records off their schema;
    ``send_errors``: failed sends, attach or flush.
    """

    records: int
    dropped: int
    raw_ignored: int
    bad_records: int
    send_errors: int


class RerunSink:
    """Recorder port to a ``rr.RecordingStream``, converting and sending off the loop's thread.

    Parameters
    ----------
    recording:
        The stream to send to. Injected: the sink never uses rerun's global
        recording.
    connect:
        Called once with ``recording`` on the background thread before
        anything is sent, to attach it to a viewer (``spawn``,
        ``connect_grpc``: these block for seconds when no viewer answers).
        ``None`` when the stream already has its sink (e.g. ``save``). If it
        raises, the sink warns and drops (and counts) every record.
    limits, predictor:
        Passed to ``logs.rerun_convert.RerunConverter``.
    queue_size:
        Records held between two batches before new ones are dropped
        (default 65 536: over 20 s at 400 Hz with 8 records a tick).
    flush_period_s:
        How often the background thread sends a batch (default 0.1 s).
    close_timeout_s:
        How long :meth:`close` waits for the last batch, the design prediction
        and the stream's flush (default 10 s).
    """

    __slots__ = (
        "_bad_records",
        "_close_timeout_s",
        "_closed",
        "_connect",
        "_converter",
        "_dropped",
        "_failed",
        "_flush_period_s",
        "_is_servo",
        "_queue",
        "_queue_size",
        "_raw_ignored",
        "_raw_skipped",
        "_recording",
        "_records",
        "_send_errors",
        "_stop",
        "_thread",
        "_undelivered",
        "_wake",
        "_warned",
    )

    def __init__(
        self,
        recording: rr.RecordingStream,
        *,
        connect: Callable[[rr.RecordingStream], object] | None = None,
        limits: OutputLimits | None = None,
        predictor: Predictor | None = None,
        queue_size: int = 65_536,
        flush_period_s: float = 0.1,
        close_timeout_s: float = 10.0,
    ) -> None:
        from logs.rerun_convert import RerunConverter, servo_output_raw_frame

        if queue_size < 1:
            raise LogError(f"queue_size must be at least 1 record, got {queue_size}")
        if not flush_period_s > 0.0:
            raise LogError(f"flush_period_s must be positive, got {flush_period_s}")
        if not close_timeout_s > 0.0:
            raise LogError(f"close_timeout_s must be positive, got {close_timeout_s}")
        self._recording = recording
        self._connect = connect
        self._converter = RerunConverter(limits=limits, predictor=predictor)
        self._is_servo = servo_output_raw_frame
        self._queue: deque[tuple[str, int, Mapping[str, Any] | bytes]] = deque()
        self._queue_size = queue_size
        self._flush_period_s = flush_period_s
        self._close_timeout_s = close_timeout_s
        self._wake = threading.Event()
        self._stop = False
        # Each counter has one writer thread: _dropped and _raw_ignored the caller's, the rest the sink's.
        self._records = self._dropped = self._undelivered = self._raw_ignored = self._raw_skipped = 0
        self._bad_records = self._send_errors = 0
        self._failed = False
        self._warned: set[str] = set()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="rerun-sink", daemon=True)
        self._thread.start()

    # -- control thread ------------------------------------------------------

    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        """Queue one record; drops and counts it when the queue is full or the sink closed."""
        queue = self._queue
        if len(queue) >= self._queue_size or self._closed:
            self._dropped += 1
            return
        queue.append((topic, mono_ns, payload))

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        """Queue a received frame (the sink's thread keeps ``SERVO_OUTPUT_RAW``); count and skip sent ones."""
        if topic != _RAW_IN:
            self._raw_ignored += 1
            return
        queue = self._queue
        if len(queue) >= self._queue_size or self._closed:
            self._dropped += 1
            return
        queue.append((topic, mono_ns, data))

    # -- background thread ---------------------------------------------------

    def _run(self) -> None:
        try:
            if self._connect is not None:
                self._connect(self._recording)
            self._converter.begin(self._recording)
        except Exception as exc:  # noqa: BLE001 - no viewer must not stop the run
            self._failed = True
            self._send_errors += 1
            self._warn("connect", f"Rerun: no live view ({exc!r}); records are counted as dropped")
        while not self._stop:
            self._wake.wait(self._flush_period_s)
            self._drain()
        self._drain()
        if self._failed:
            return
        self._send(self._converter.finish)
        self._send(self._converter.send_layout)
        try:
            self._recording.flush(timeout_sec=self._close_timeout_s)
            self._recording.disconnect()
        except Exception as exc:  # noqa: BLE001 - closing the view must not fail the run
            self._send_errors += 1
            self._warn("flush", f"Rerun: the viewer did not take the last data ({exc!r})")

    def _drain(self) -> None:
        queue = self._queue
        if self._failed:
            while queue:
                queue.popleft()
                self._undelivered += 1
            return
        add, is_servo = self._converter.add, self._is_servo
        taken = 0
        while queue:
            topic, mono_ns, payload = queue.popleft()
            if topic == _RAW_IN and is_servo(payload) is None:
                self._raw_skipped += 1
                continue
            taken += 1
            if taken % _YIELD_EVERY_RECORDS == 0:
                time.sleep(0)  # let the control thread take the GIL
            try:
                add(topic, mono_ns, payload)
            except Exception as exc:  # noqa: BLE001 - count, warn once, go on
                self._bad_records += 1
                self._warn("record", f"Rerun: a {topic} record could not be drawn ({exc!r}); counting the others")
        self._records += taken
        if self._converter.unplaceable:
            self._warn("record", "Rerun: a record could not be drawn (off its schema); counting the others")
        if taken:
            self._send(self._send_batch)

    def _send_batch(self, recording: rr.RecordingStream) -> None:
        self._converter.send(recording, pause=_yield_gil)

    def _send(self, send: Callable[[rr.RecordingStream], object]) -> None:
        try:
            send(self._recording)
        except Exception as exc:  # noqa: BLE001 - a viewer problem must not stop the run
            self._send_errors += 1
            self._warn("send", f"Rerun: sending to the viewer failed ({exc!r}); the run goes on")

    def _warn(self, kind: str, message: str) -> None:
        if kind not in self._warned:
            self._warned.add(kind)
            warnings.warn(message, RerunSinkWarning, stacklevel=2)

    # -- lifetime ------------------------------------------------------------

    @property
    def stats(self) -> SinkStats:
        """Counters so far; ``dropped`` includes records a failed viewer never got."""
        return SinkStats(
            records=self._records,
            dropped=self._dropped + self._undelivered,
            raw_ignored=self._raw_ignored + self._raw_skipped,
            bad_records=self._bad_records + self._converter.unplaceable,
            send_errors=self._send_errors,
        )

    def close(self) -> SinkStats:
        """Send what is left and the design prediction, flush and disconnect; never raises.

        The background thread does it; this waits at most ``close_timeout_s``
        for it and leaves a stuck viewer behind with a warning. Idempotent.
        """
        if not self._closed:
            self._closed = True
            self._stop = True
            self._wake.set()
        self._thread.join(self._close_timeout_s)
        if self._thread.is_alive():
            self._warn("close", f"Rerun: the live view did not finish within {self._close_timeout_s} s; left behind")
        return self.stats

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


#: Port of a spawned local viewer (Rerun's default).
VIEWER_PORT = 9876


def viewer_command(executable: str | Path, *, port: int = VIEWER_PORT) -> list[str]:
    """The command line of a local viewer listening on 127.0.0.1 only.

    Rerun's own ``spawn`` starts the viewer bound to ``0.0.0.0``; the house
    rule is loopback unless asked otherwise (``connect URL`` is the way to a
    viewer elsewhere).
    """
    return [str(executable), "--bind", "127.0.0.1", "--port", str(port), "--memory-limit", "75%"]


def spawn_local_viewer(*, port: int = VIEWER_PORT, executable: str | Path | None = None) -> str:
    """Start a Rerun viewer on 127.0.0.1:``port`` unless one already listens there; returns its URL.

    The viewer is the ``rerun`` executable installed with rerun-sdk (beside
    the running Python, else on ``PATH``), detached from this process so it
    outlives the run. Raises ``FileNotFoundError`` when there is none.
    """
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return url  # a viewer (or something) already listens: use it
    except OSError:
        pass
    if executable is None:
        beside = Path(sys.executable).with_name("rerun")
        found = str(beside) if beside.exists() else shutil.which("rerun")
        if found is None:
            raise FileNotFoundError("no 'rerun' viewer executable beside Python or on PATH (pip install rerun-sdk)")
        executable = found
    subprocess.Popen(
        viewer_command(executable, port=port),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, "RERUN_APP_ONLY": "true"},
    )
    return url


class NoViewSink:
    """The sink when there is no live view (``off``, or no viewer could be had).

    Takes records and counts them as dropped; has the same ``stats`` and
    ``close`` as :class:`RerunSink`.
    """

    __slots__ = ("_dropped", "_raw_ignored")

    def __init__(self) -> None:
        self._dropped = self._raw_ignored = 0

    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        del topic, mono_ns, payload
        self._dropped += 1

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        del topic, mono_ns, data
        self._raw_ignored += 1

    @property
    def stats(self) -> SinkStats:
        return SinkStats(records=0, dropped=self._dropped, raw_ignored=self._raw_ignored, bad_records=0, send_errors=0)

    def close(self) -> SinkStats:
        return self.stats

    def __enter__(self) -> NoViewSink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_rerun_sink(
    target: RerunTarget | str | Sequence[str],
    *,
    controller: ControllerFile | None = None,
    limits: OutputLimits | None = None,
    predictor: Predictor | None = None,
    recording_id: str | None = None,
    queue_size: int = 65_536,
    flush_period_s: float = 0.1,
    close_timeout_s: float = 10.0,
) -> RerunSink | NoViewSink:
    """Build the live sink for a ``--rerun`` value (see :meth:`RerunTarget.parse`).

    ``controller`` (the controller file that flies) gives the actuator limits
    and the design prediction unless ``limits`` / ``predictor`` are given.
    ``off`` gives a :class:`NoViewSink` without importing ``rerun``. ``save``
    refuses an existing file (:class:`logs.errors.LogError`, raised before the
    run starts, like a bad option). ``spawn`` and ``connect`` attach to the
    viewer on the sink's thread, so a viewer that is missing or slow to answer
    never delays the run: it gives a :class:`RerunSinkWarning` and the records
    are counted as dropped. ``queue_size``, ``flush_period_s`` and
    ``close_timeout_s`` are :class:`RerunSink`'s. Both kinds of
    sink implement the recorder port and have ``stats`` and ``close()``; close
    the sink when the run ends.
    """
    if not isinstance(target, RerunTarget):
        target = RerunTarget.parse(target)
    if target.mode == "off":
        return NoViewSink()
    if target.mode == "save" and target.path is not None and target.path.exists():
        raise LogError(f"refusing to overwrite existing file {target.path}; choose another path or remove it")
    import rerun as rr

    from logs.rerun_design import OutputLimits, design_predictor

    if controller is not None:
        limits = OutputLimits.from_controller(controller.document) if limits is None else limits
        predictor = design_predictor(controller) if predictor is None else predictor
    recording = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    return RerunSink(
        recording,
        connect=_viewer_connection(target, recording),
        limits=limits,
        predictor=predictor,
        queue_size=queue_size,
        flush_period_s=flush_period_s,
        close_timeout_s=close_timeout_s,
    )


def _viewer_connection(
    target: RerunTarget, recording: rr.RecordingStream
) -> Callable[[rr.RecordingStream], object] | None:
    """How the sink's thread reaches the viewer: ``None`` for ``save`` (the file is opened now), else a connect.

    A viewer gets the live layout (following the newest tick) now; at the end
    the sink sends the finished flight's layout. A saved file gets only the
    finished one: it is opened after the flight.
    """
    from logs.rerun_layout import default_blueprint

    blueprint = default_blueprint()
    if target.mode == "save":
        try:
            recording.save(target.path)
        except Exception as exc:
            raise LogError(f"cannot write the Rerun recording {target.path}: {exc}") from exc
        return None
    if target.mode == "spawn":

        def connect(stream: rr.RecordingStream) -> None:
            stream.connect_grpc(spawn_local_viewer(), default_blueprint=blueprint)

        return connect
    url = target.url

    def connect_url(stream: rr.RecordingStream) -> None:
        stream.connect_grpc(url, default_blueprint=blueprint)

    return connect_url
