"""The link, the recorder and the bridge wired together for one flight, and what both loops share.

:class:`LoopLink` reads the link without blocking, stamps each read with its
monotonic arrival time (the kernel's receive stamp where the link has it,
never before the last tick's snapshot), records it raw on ``/mavlink/in``
and hands it to ``Bridge.on_packet``; it sends a tick's packets and records
them on ``/mavlink/out`` with their send time. :func:`record_tick` hands a
tick's records and its ``/loop_timing`` to the recorder (which never waits).
:func:`wait_for_vehicle` says hello until the vehicle's heartbeat comes.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge, TickOutput
from autopilot.collector import SlackCollector
from autopilot.errors import LinkError
from autopilot.flight_series import FlightSeries
from autopilot.recording import Recorder

TOPIC_IN = "/mavlink/in"
TOPIC_OUT = "/mavlink/out"
TOPIC_TIMING = "/loop_timing"
_MAX_READS_PER_DRAIN = 2000
_NS_PER_S = 1_000_000_000


class StopFlag:
    """Set by SIGINT/SIGTERM (inside :meth:`installed`) or by :meth:`set`; the loop stops between ticks."""

    __slots__ = ("reason",)

    def __init__(self) -> None:
        self.reason: str | None = None

    def set(self, reason: str = "stop requested") -> None:
        if self.reason is None:
            self.reason = reason

    def __bool__(self) -> bool:
        return self.reason is not None

    @contextmanager
    def installed(self) -> Iterator[StopFlag]:
        """Route SIGINT and SIGTERM to this flag for the duration (main thread only)."""
        previous = {}

        def handler(signum: int, frame: Any) -> None:
            del frame
            self.set(f"signal {signal.Signals(signum).name}")

        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, handler)
        try:
            yield self
        finally:
            for signum, old in previous.items():
                signal.signal(signum, old)


def _hello_encoder(bridge: Bridge) -> Any:
    return mavlink.MAVLink(None, srcSystem=bridge.config.link.source_system, srcComponent=bridge.config.link.source_component)


class LoopLink:
    """The link, the recorder and the bridge, wired together for one flight."""

    __slots__ = ("aged", "bridge", "clock", "collector", "floor_ns", "link", "reads", "recorder")

    def __init__(self, bridge: Bridge, link: Any, recorder: Recorder, clock: Callable[[], int]) -> None:
        self.bridge, self.link, self.recorder, self.clock = bridge, link, recorder, clock
        self.reads = 0
        #: The link reports each datagram's age (kernel receive stamp): arrival = now - age.
        self.aged = hasattr(link, "last_read_age_ns")
        #: No arrival is stamped before this (just after the last tick's snapshot): a packet read after a
        #: tick counts as arrived after it, so replay feeds it to the next tick, as the flight did.
        self.floor_ns = 0
        #: Python's garbage collection, between ticks (entered by :func:`fly` for the flight's loop).
        self.collector = SlackCollector()

    def drain(self) -> int:
        """Read everything waiting, stamping and recording each read; return how many."""
        count = 0
        while count < _MAX_READS_PER_DRAIN and self.read_one():
            count += 1
        return count

    def read_one(self) -> bool:
        """One non-blocking read, stamped (the kernel's arrival when the link has it), recorded and handed on."""
        link = self.link
        data = link.read()
        if not data:
            return False
        now = self.clock()
        arrival = max(now - link.last_read_age_ns, self.floor_ns) if self.aged else now
        self.recorder.record_raw(TOPIC_IN, arrival, data)
        self.bridge.on_packet(data, arrival)
        self.reads += 1
        return True

    def sleep(self, timeout_s: float) -> None:
        if self.link.wait_readable(timeout_s):
            self.drain()

    def send(self, out: TickOutput) -> int:
        """Send the tick's packets; return the instant the last one (the command) was handed to the link.

        The stamp is taken just before that ``send``: on loopback the kernel
        delivers the datagram inside the call and may then run the woken
        receiver (the simulator) on this core before the call returns, which
        a stamp taken after it would count as the loop's own latency.
        """
        link, recorder = self.link, self.recorder
        packets = out.packets
        for packet in packets[:-1]:
            link.send(packet)
        sent = self.clock()
        if packets:
            link.send(packets[-1])
        for packet in packets:
            recorder.record_raw(TOPIC_OUT, sent, packet)
        return sent

    def record(self, out: TickOutput) -> None:
        recorder = self.recorder
        for topic, mono_ns, payload in out.records:
            recorder.record(topic, mono_ns, payload)


def wait_for_vehicle(io: LoopLink, timeout_s: float, stop: StopFlag | None = None) -> None:
    """Say hello each second until the vehicle's heartbeat arrives (or ``stop``); ``LinkError`` after ``timeout_s``."""
    encoder = _hello_encoder(io.bridge)
    cfg = io.bridge.config
    start = io.clock()
    next_hello = start
    while not io.bridge.vehicle_seen and not stop:
        now = io.clock()
        if now - start > timeout_s * _NS_PER_S:
            raise LinkError(
                f"no HEARTBEAT from vehicle system {cfg.link.target_system} component {cfg.link.target_component} on "
                f"{getattr(io.link, 'url', 'the link')} within {timeout_s:g} s (heartbeat_wait_s); "
                f"packets from other systems: {io.bridge.counters.other_system}"
            )
        if now >= next_hello:
            packet = bytes(
                encoder.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                ).pack(encoder)
            )
            io.link.send(packet)
            io.recorder.record_raw(TOPIC_OUT, io.clock(), packet)
            next_hello = now + _NS_PER_S
        io.sleep(0.05)
    for topic, mono_ns, payload in io.bridge.take_records():
        io.recorder.record(topic, mono_ns, payload)


def timing_record(
    out: TickOutput, deadline_ns: int, wake_ns: int, sent_ns: int, overruns: int, early_due_ns: int | None
) -> tuple[dict[str, Any], float, float, float]:
    lateness_us = (wake_ns - (deadline_ns if early_due_ns is None else early_due_ns)) / 1e3
    compute_us = (sent_ns - out.tick_mono_ns) / 1e3
    arrival = out.telemetry_arrival_mono_ns
    t2c_us = math.nan if arrival is None else (sent_ns - arrival) / 1e3
    payload = {
        "tick": out.tick,
        "tick_mono_ns": out.tick_mono_ns,
        "flight_time_s": out.flight_time_s,
        "deadline_mono_ns": deadline_ns,
        "wake_mono_ns": wake_ns,
        "lateness_us": lateness_us,
        "compute_us": compute_us,
        "telemetry_to_command_us": None if arrival is None else t2c_us,
        "overruns": overruns,
        "early": early_due_ns is not None,
    }
    return payload, lateness_us, compute_us, t2c_us


def record_tick(
    io: LoopLink,
    series: FlightSeries,
    out: TickOutput,
    deadline_ns: int,
    wake_ns: int,
    sent_ns: int,
    overruns: int,
    on_tick: Callable[[TickOutput], None] | None,
    *,
    early_due_ns: int | None = None,
) -> None:
    """Record the tick; ``early_due_ns``: it ran before its deadline, due when its telemetry came (lateness from there)."""
    payload, lateness_us, compute_us, t2c_us = timing_record(out, deadline_ns, wake_ns, sent_ns, overruns, early_due_ns)
    io.record(out)
    io.recorder.record(TOPIC_TIMING, out.tick_mono_ns, payload)
    series.add(out, lateness_us, compute_us, t2c_us, overruns, early_due_ns is not None)
    if on_tick is not None:
        on_tick(out)


def log_event(mono_ns: int, level: int, name: str, message: str) -> dict[str, Any]:
    return {
        "timestamp": {"sec": mono_ns // _NS_PER_S, "nsec": mono_ns % _NS_PER_S},
        "level": level,
        "message": message,
        "name": name,
        "file": "autopilot/runner.py",
        "line": 0,
    }
