"""Health and failsafe: whether the law may fly this tick, and the engage/failsafe transitions.

The law flies while the vehicle's heartbeat is at most ``heartbeat_timeout_s``
old and the freshest airspeed and pitch are accepted and at most
``telemetry_timeout_ticks`` periods old, all on the tick clock
(:class:`~autopilot.telemetry.TickClock`). Otherwise the failsafe holds: the
output path's released command (``hil``: trim; ``rc-override``: channels
released) every tick until healthy again, when the law re-engages bumplessly
(the bridge engages the law on the tick :meth:`Failsafe.engage` says so).
"""

from __future__ import annotations

from autopilot.telemetry import Sample
from autopilot.tick_records import (
    LEVEL_DEBUG,
    LEVEL_ERROR,
    LEVEL_INFO,
    BridgeCounters,
    Records,
)

_NS_PER_S = 1_000_000_000


class Failsafe:
    """The health check and the engaged state, with the ``engage``, ``failsafe`` and ``waiting`` events.

    ``released`` names what the output path gives the vehicle when the law is
    not flying (``"trim"``, ``"override released"``), for the failsafe's event.
    """

    __slots__ = (
        "_counters",
        "_heartbeat_timeout_ns",
        "_heartbeat_timeout_s",
        "_records",
        "_released",
        "_timeout_ns",
        "_timeout_ticks",
        "engaged",
        "reason",
    )

    def __init__(
        self, *, period_ns: int, telemetry_timeout_ticks: int, heartbeat_timeout_s: float, released: str,
        records: Records, counters: BridgeCounters,
    ) -> None:
        self._timeout_ticks = telemetry_timeout_ticks
        self._timeout_ns = telemetry_timeout_ticks * period_ns
        self._heartbeat_timeout_s = heartbeat_timeout_s
        self._heartbeat_timeout_ns = round(heartbeat_timeout_s * _NS_PER_S)
        self._released = released
        self._records, self._counters = records, counters
        #: Whether the law flew the last tick.
        self.engaged = False
        #: Why the law did not fly the last tick (``None`` when it did).
        self.reason: str | None = "not yet engaged"

    def check(
        self, now_ns: int, heartbeat_stamp_ns: int | None, airspeed: Sample | None, pitch: Sample | None
    ) -> str | None:
        """Why the law may not fly at tick-clock time ``now_ns``, or ``None`` when it may."""
        if heartbeat_stamp_ns is None:
            return "no vehicle heartbeat yet"
        if now_ns - heartbeat_stamp_ns > self._heartbeat_timeout_ns:
            return f"vehicle heartbeat lost (none for more than {self._heartbeat_timeout_s:g} s)"
        for name, sample in (("airspeed", airspeed), ("pitch", pitch)):
            if sample is None:
                return f"no {name} telemetry yet"
            if sample.reject_reason is not None:
                return f"freshest {name} rejected: {sample.reject_reason}"
            if now_ns - sample.stamp_ns > self._timeout_ns:
                return f"{name} telemetry stale (older than {self._timeout_ticks} ticks, {self._timeout_ns / 1e6:g} ms)"
        return None

    def vehicle_fresh(self, now_ns: int, heartbeat_stamp_ns: int | None) -> bool:
        """Whether the vehicle's heartbeat is within its timeout at ``now_ns``."""
        return heartbeat_stamp_ns is not None and now_ns - heartbeat_stamp_ns <= self._heartbeat_timeout_ns

    def engage(self, tick_mono_ns: int, flight_time_s: float) -> bool:
        """A healthy tick: ``True`` when the law engages on it (it was not flying), with an ``engage`` event."""
        self.reason = None
        if self.engaged:
            return False
        self.engaged = True
        self._counters.engages += 1
        self._records.event(tick_mono_ns, LEVEL_INFO, "engage", f"engaged at t = {flight_time_s:.3f} s")
        return True

    def disengage(self, reason: str, tick_mono_ns: int, flight_time_s: float) -> None:
        """An unhealthy tick: a ``failsafe`` event when the law was flying, else a ``waiting`` one when the
        reason changed."""
        if self.engaged:
            self.engaged = False
            self._counters.failsafes += 1
            self._records.event(
                tick_mono_ns, LEVEL_ERROR, "failsafe",
                f"failsafe at t = {flight_time_s:.3f} s: {reason}; {self._released}",
            )
        elif reason != self.reason:
            self._records.event(tick_mono_ns, LEVEL_DEBUG, "waiting", f"not engaged: {reason}")
        self.reason = reason

    def stop(self, reason: str) -> None:
        """The run ends: not flying, for ``reason`` (no event: the bridge's ``stop`` says it)."""
        self.engaged = False
        self.reason = reason
