"""What the loop hands its records to: the recorder port.

The loop calls these from its own thread on every tick, so an implementation
must never block, never raise, and count whatever it had to drop. The MCAP
writer (``logs/recorder.py``) and the live Rerun sink (``logs/rerun_live.py``)
implement it; ``NullRecorder`` records nothing and ``FanoutRecorder`` hands
each record to several.

Times are the bridge's ``time.monotonic_ns()``; the recorder maps them onto
the run clock for MCAP ``log_time``. Topics and payload fields are those of
``logs/channels.py``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol


class Recorder(Protocol):
    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        """Queue one JSON record for ``topic``; never blocks, never raises."""

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        """Queue one raw MAVLink frame for ``topic``; never blocks, never raises."""


class NullRecorder:
    """Records nothing."""

    __slots__ = ()

    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        del topic, mono_ns, payload

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        del topic, mono_ns, data


class FanoutRecorder:
    """Hands every record to each of several recorders, in order."""

    __slots__ = ("_recorders",)

    def __init__(self, *recorders: Recorder) -> None:
        self._recorders = tuple(recorders)

    def record(self, topic: str, mono_ns: int, payload: Mapping[str, Any]) -> None:
        for recorder in self._recorders:
            recorder.record(topic, mono_ns, payload)

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        for recorder in self._recorders:
            recorder.record_raw(topic, mono_ns, data)

    @property
    def queued(self) -> int:
        """The largest backlog among the recorders that report one (0 if none does)."""
        return max((getattr(r, "queued", 0) for r in self._recorders), default=0)

    def pump(self, max_records: int) -> int:
        """Let each recorder that can write on the caller's thread do so (see ``McapRecorder.pump``)."""
        written = 0
        for recorder in self._recorders:
            pump = getattr(recorder, "pump", None)
            if pump is not None:
                written += pump(max_records)
        return written
