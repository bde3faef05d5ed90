"""The runners: I/O and scheduling around the pure :class:`~autopilot.bridge.Bridge`.

A runner reads the link without blocking, stamps each read with its
monotonic arrival time (the kernel's receive stamp where the link has it,
never before the last tick's snapshot), records it raw on ``/mavlink/in``
and hands it to ``Bridge.on_packet``; at each tick it takes the snapshot
instant ``tick_mono_ns``, calls ``Bridge.tick_command``, sends the packets,
calls ``Bridge.finish_tick``, records the packets on ``/mavlink/out`` with
their send time, then hands the tick's records and its ``/loop_timing`` to
the recorder (which never waits). Nothing else: every decision is the
bridge's, so replay can re-execute it.

* Real time (:func:`fly`, ``lockstep=False``): ticks on absolute monotonic
  deadlines (:class:`~autopilot.timing.DeadlineClock`), flight time
  ``k * period``; while waiting it sleeps in ``select`` on the link so
  packets are read as they arrive, and reads the link as it spins. Once the
  grid is aligned to the telemetry (``align_to_telemetry``), a tick whose
  fresh airspeed and pitch both came in its window runs at once, before its
  deadline (``tick_on_telemetry``).
* Lockstep (``lockstep=True``): one tick per ``HIL_STATE_QUATERNION`` (the end
  of a simulator frame), flight time = its ``time_usec`` minus the first
  frame's.

Before the first tick the runner sends a HEARTBEAT each second (so a
vehicle that answers whoever speaks first learns the bridge's address) and
waits, bounded by ``heartbeat_wait_s``, for the vehicle's heartbeat. SIGINT
and SIGTERM (:class:`StopFlag`) end the loop between ticks; the last packets
are always the bridge's trim / release (:meth:`Bridge.stop`).
"""

from __future__ import annotations

import math
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge, TickOutput
from autopilot.collector import SlackCollector
from autopilot.errors import LinkError
from autopilot.realtime_os import LEVEL_INFO, LEVEL_WARNING, enter_realtime, realtime_request
from autopilot.recording import Recorder
from autopilot.timing import POLL_STOP_NS, SPIN_MAX_PERIOD_SHARE, loop_deadlines, telemetry_aligner

TOPIC_IN = "/mavlink/in"
TOPIC_OUT = "/mavlink/out"
TOPIC_TIMING = "/loop_timing"
#: How many of the last datagrams read a rehearsal (``warm_tick_path``) runs the tick's code on: one sample's.
REHEARSAL_DATAGRAMS = 2
_MAX_READS_PER_DRAIN = 2000
_NS_PER_S = 1_000_000_000

#: Lockstep only: the simulator is the clock, so the loop may wait for the log
#: writer without costing real time. Above this many queued records it pauses
#: after sending its command (while the simulator steps) until the backlog is
#: half that, for at most ``LOCKSTEP_BACKLOG_WAIT_S`` per tick (well inside the
#: simulator's lockstep timeout). This keeps memory bounded and the log
#: complete when the writer falls behind a fast simulator; in real time the
#: loop never waits, and a full queue drops records instead.
LOCKSTEP_BACKLOG_RECORDS = 4096
LOCKSTEP_BACKLOG_WAIT_S = 0.5
#: Lockstep only: after sending its answer the loop polls the link without
#: sleeping for up to this long before it waits in ``select``. A simulator on
#: the same host sends the next frame within it, which saves a sleep and a
#: wake-up (about 35 µs on a virtual machine) per frame; the cost is at most
#: this much CPU per frame when the simulator is slower. In real time the
#: loop never spins while waiting for telemetry (see :mod:`autopilot.timing`).
LOCKSTEP_SPIN_S = 0.0005
#: Lockstep only: queued log records written on the loop's thread between two
#: reads while it waits for the next frame (see ``_spin_for_frame``).
LOCKSTEP_PUMP_RECORDS = 4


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


#: Per-tick fields of :class:`FlightSeries` and their dtypes.
SERIES_FIELDS: dict[str, str] = {
    "flight_time_s": "f8",
    "tick_mono_ns": "i8",
    "setpoint_airspeed_m_s": "f8",
    "setpoint_pitch_rad": "f8",
    "measured_airspeed_m_s": "f8",
    "measured_pitch_rad": "f8",
    "elevator_rad": "f8",
    "throttle_norm": "f8",
    "elevator_unlimited_rad": "f8",
    "throttle_unlimited_norm": "f8",
    "elevator_saturated": "?",
    "throttle_saturated": "?",
    "engaged": "?",
    "lateness_us": "f8",
    "compute_us": "f8",
    "telemetry_to_command_us": "f8",
    "overruns": "i8",
    "early": "?",
}
#: Default bound of a flight's series: one hour at 100 Hz (about 47 MB).
DEFAULT_MAX_SERIES_TICKS = 360_000


class FlightSeries:
    """Per-tick values of a flight for the summary, in preallocated arrays (a ring).

    Memory is bounded and taken up front: ``capacity`` rows of every field
    in :data:`SERIES_FIELDS` are allocated *and touched* at construction, so
    the loop never allocates for them and the process does not grow while
    it flies. A flight longer than ``capacity`` ticks keeps the most recent
    ``capacity`` (``wrapped`` is then true and the summary covers only them).
    Each field reads as a numpy array in time order, e.g. ``series.engaged``.
    ``events`` holds ``(mono_ns, name, level, message)`` of every event.
    """

    __slots__ = ("capacity", "ticks", "_arrays", "events")

    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        self.ticks = 0
        self._arrays = {name: np.zeros(self.capacity, dtype=dtype) for name, dtype in SERIES_FIELDS.items()}
        for array_ in self._arrays.values():
            array_.fill(0)
        self.events: list[tuple[int, str, int, str]] = []

    @property
    def wrapped(self) -> bool:
        return self.ticks > self.capacity

    def __len__(self) -> int:
        return min(self.ticks, self.capacity)

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            array_ = object.__getattribute__(self, "_arrays")[name]
        except KeyError:
            raise AttributeError(name) from None
        if self.ticks <= self.capacity:
            return array_[: self.ticks]
        split = self.ticks % self.capacity
        return np.concatenate((array_[split:], array_[:split]))

    def add(
        self, out: TickOutput, lateness_us: float, compute_us: float, t2c_us: float, overruns: int, early: bool = False
    ) -> None:
        i = self.ticks % self.capacity
        a = self._arrays
        measured = out.measured if out.measured is not None else (math.nan, math.nan)
        a["flight_time_s"][i] = out.flight_time_s
        a["tick_mono_ns"][i] = out.tick_mono_ns
        a["setpoint_airspeed_m_s"][i], a["setpoint_pitch_rad"][i] = out.setpoint
        a["measured_airspeed_m_s"][i], a["measured_pitch_rad"][i] = measured
        a["elevator_rad"][i], a["throttle_norm"][i] = out.command
        a["elevator_unlimited_rad"][i], a["throttle_unlimited_norm"][i] = out.unlimited
        a["elevator_saturated"][i], a["throttle_saturated"][i] = out.saturated
        a["engaged"][i] = out.engaged
        a["lateness_us"][i] = lateness_us
        a["compute_us"][i] = compute_us
        a["telemetry_to_command_us"][i] = t2c_us
        a["overruns"][i] = overruns
        a["early"][i] = early
        self.ticks += 1
        self.add_events(out)

    def add_events(self, out: TickOutput) -> None:
        for topic, mono_ns, payload in out.records:
            if topic == "/events":
                self.events.append((mono_ns, payload["name"], payload["level"], payload["message"]))


@dataclass
class FlightResult:
    """What a flight did: ticks, timing, why it ended, the series.

    ``achieved_rate_hz`` is ticks per second of the monotonic clock between
    the first and last tick (in lockstep, frames flown per wall-clock second);
    in real time with ``align_to_telemetry``, from ``aligned_at_tick`` (the
    first tick on the delayed grid, see :class:`~autopilot.timing.PhaseAligner`)
    to the last, since the delay is a deliberate phase step, not drift.
    ``alignments`` counts them (more than one when the telemetry's phase
    moved in flight; ``aligned_at_tick`` is then the latest).
    """

    ticks: int
    overruns: int
    wall_s: float
    flight_time_s: float
    achieved_rate_hz: float
    ended: str
    series: FlightSeries
    lockstep: bool
    aligned_at_tick: int | None = None
    alignments: int = 0


def _hello_encoder(bridge: Bridge) -> Any:
    return mavlink.MAVLink(None, srcSystem=bridge.config.link.source_system, srcComponent=bridge.config.link.source_component)


class _Io:
    """The link, the recorder and the bridge, wired together for one flight."""

    __slots__ = ("bridge", "link", "recorder", "clock", "reads", "aged", "floor_ns", "recent", "collector")

    def __init__(self, bridge: Bridge, link: Any, recorder: Recorder, clock: Callable[[], int]) -> None:
        self.bridge, self.link, self.recorder, self.clock = bridge, link, recorder, clock
        self.reads = 0
        #: The link reports each datagram's age (kernel receive stamp): arrival = now - age.
        self.aged = hasattr(link, "last_read_age_ns")
        #: No arrival is stamped before this (just after the last tick's snapshot): a packet read after a
        #: tick counts as arrived after it, so replay feeds it to the next tick, as the flight did.
        self.floor_ns = 0
        #: The last datagrams read, for a rehearsal of the tick's code (``warm_tick_path``).
        self.recent: deque[bytes] = deque(maxlen=REHEARSAL_DATAGRAMS)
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
        self.recent.append(data)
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


def wait_for_vehicle(io: _Io, timeout_s: float, stop: StopFlag | None = None) -> None:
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


def _timing_record(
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


def fly(
    bridge: Bridge,
    link: Any,
    recorder: Recorder,
    *,
    duration_s: float,
    stop: StopFlag | None = None,
    on_tick: Callable[[TickOutput], None] | None = None,
    clock: Callable[[], int] = time.monotonic_ns,
    max_series_ticks: int = DEFAULT_MAX_SERIES_TICKS,
) -> FlightResult:
    """Fly ``bridge`` over ``link`` for ``duration_s`` of flight time (real time or lockstep per its config).

    ``on_tick`` (optional) is called after each tick's records are handed
    over, e.g. for a progress line; it must be quick. The bridge's final
    trim/release is sent however the flight ends. The result's series holds
    the flight's ticks, at most ``max_series_ticks`` (the most recent).
    """
    stop = StopFlag() if stop is None else stop
    io = _Io(bridge, link, recorder, clock)
    cfg = bridge.config
    series = FlightSeries(min(math.ceil(duration_s * cfg.timing.rate_hz) + 2, max_series_ticks))
    ended = "duration"
    wall_start = clock()
    state: dict[str, Any] = {"ticks": 0, "overruns": 0, "flight_time_s": 0.0, "aligned_at_tick": None, "alignments": 0}
    try:
        wait_for_vehicle(io, cfg.link.heartbeat_wait_s, stop)
        wall_start = clock()
        with io.collector:
            if cfg.timing.lockstep:
                _lockstep_loop(io, series, state, duration_s, stop, on_tick)
            else:
                _realtime_loop(io, series, state, duration_s, stop, on_tick)
        now, collected = clock(), io.collector.describe()
        io.recorder.record("/events", now, _log_event(now, LEVEL_INFO, "loop", collected))
        series.events.append((now, "loop", LEVEL_INFO, collected))
        if stop:
            ended = stop.reason or "stop"
    except BaseException as exc:
        ended = f"error: {type(exc).__name__}"
        raise
    finally:
        final = bridge.stop(clock(), ended)
        io.send(final)
        io.record(final)
        series.add_events(final)
    wall_s = (clock() - wall_start) / 1e9
    ticks = state["ticks"]
    tick_ns = series.tick_mono_ns
    aligned = state["aligned_at_tick"]
    if aligned is not None and ticks == len(tick_ns) and aligned < len(tick_ns) - 1:
        tick_ns = tick_ns[aligned:]
    span_ns = int(tick_ns[-1] - tick_ns[0]) if len(tick_ns) > 1 else 0
    rate = (len(tick_ns) - 1) * 1e9 / span_ns if span_ns > 0 else math.nan
    return FlightResult(
        ticks=ticks,
        overruns=state["overruns"],
        wall_s=wall_s,
        flight_time_s=state["flight_time_s"],
        achieved_rate_hz=rate,
        ended=ended,
        series=series,
        lockstep=cfg.timing.lockstep,
        aligned_at_tick=aligned,
        alignments=state["alignments"],
    )


def _finish_tick(
    io: _Io,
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
    payload, lateness_us, compute_us, t2c_us = _timing_record(out, deadline_ns, wake_ns, sent_ns, overruns, early_due_ns)
    io.record(out)
    io.recorder.record(TOPIC_TIMING, out.tick_mono_ns, payload)
    series.add(out, lateness_us, compute_us, t2c_us, overruns, early_due_ns is not None)
    if on_tick is not None:
        on_tick(out)


class _TelemetryPacing:
    """The grid aligned to the telemetry (:class:`~autopilot.timing.PhaseAligner`), and ticks run on it.

    Once aligned, the spin covers the arrival window and, with
    ``tick_on_telemetry``, :meth:`poll` ends the wait as soon as fresh
    airspeed and pitch that came in this tick's window are in. Re-alignment
    turns that off until the new phase is known. While ticks run on their
    telemetry, with ``warm_tick_path``, :meth:`warm` rehearses the tick's
    code on an understudy bridge before the spin (:meth:`Bridge.rehearse`).
    """

    def __init__(self, io: _Io, deadlines: Any, note: Callable[[int, str], None]) -> None:
        self.io, self.deadlines, self.note = io, deadlines, note
        self.config = io.bridge.config
        self.aligner = telemetry_aligner(self.config)
        self.early_ok = False
        self.used_arrival: int | None = None
        self.window_start = 0
        self.fresh: int | None = None  # the arrival that let the tick run early (poll), else None
        self.flight_time_s = 0.0
        warming = self.config.timing.tick_on_telemetry and self.config.timing.warm_tick_path
        self.understudy = io.bridge.understudy() if warming else None
        self.rehearsals = 0

    def begin(self, deadline_ns: int, flight_time_s: float) -> None:
        self.window_start = deadline_ns - self.deadlines.window_ns - self.deadlines.spin_ns
        self.fresh = None
        self.flight_time_s = flight_time_s

    def warm(self) -> None:
        """Before the spin: the tick's code once on the last datagrams, on the understudy (ticking on telemetry).

        A rehearsal only warms caches: one that fails stops the rehearsals, with a warning, and the flight goes on.
        """
        if self.early_ok and self.understudy is not None and self.io.recent:
            try:
                self.understudy.rehearse(tuple(self.io.recent), self.io.clock(), self.flight_time_s)
            except Exception as exc:  # noqa: BLE001 - whatever it was, the real bridge flies on without rehearsals
                self.understudy = None
                self.note(LEVEL_WARNING, f"rehearsals of the tick's code stopped (warm_tick_path): {exc!r}")
                return
            self.rehearsals += 1

    def poll(self) -> bool:
        """One read; whether the tick may run now.

        Only on telemetry that came in this tick's window: one that came before it is a sample the previous
        tick missed, and running on it at once would keep every tick a sample behind.
        """
        self.io.read_one()
        if not self.early_ok:
            return False
        fresh = self.io.bridge.fresh_telemetry_arrival(self.used_arrival)
        self.fresh = fresh if fresh is not None and fresh >= self.window_start else None
        return self.fresh is not None

    def early_due(self, deadline_ns: int, wake_ns: int) -> int | None:
        """For a tick that ran before its deadline, the arrival of the telemetry that completed its input."""
        if wake_ns >= deadline_ns or self.fresh is None:
            return None
        return min(deadline_ns, self.fresh)

    def after_tick(self, deadline_ns: int, out: TickOutput, state: dict[str, Any]) -> None:
        self.used_arrival = out.telemetry_arrival_mono_ns
        aligner, deadlines = self.aligner, self.deadlines
        delay_ns = aligner.observe(deadline_ns, out.telemetry_arrival_mono_ns)
        if delay_ns is not None:
            deadlines.delay(delay_ns)
            state["aligned_at_tick"] = aligner.aligned_at_tick
            state["alignments"] = aligner.alignments
            if not aligner.reason:
                deadlines.window_ns = min(aligner.window_ns, round(SPIN_MAX_PERIOD_SHARE * deadlines.period_ns))
                self.early_ok = self.config.timing.tick_on_telemetry
                deadlines.poll_stop_ns = 0 if self.early_ok else POLL_STOP_NS
            self.note(LEVEL_INFO if delay_ns or not aligner.reason else LEVEL_WARNING, aligner.describe())
        elif aligner.realigning and deadlines.window_ns:
            deadlines.window_ns = 0
            deadlines.poll_stop_ns = POLL_STOP_NS
            self.early_ok = False
            self.note(LEVEL_WARNING, aligner.describe())


def _realtime_loop(
    io: _Io,
    series: FlightSeries,
    state: dict[str, Any],
    duration_s: float,
    stop: StopFlag,
    on_tick: Callable[[TickOutput], None] | None,
) -> None:
    cfg = io.bridge.config
    clock = io.clock

    def note(level: int, message: str) -> None:
        now = clock()
        io.recorder.record("/events", now, _log_event(now, level, "realtime", message))
        series.events.append((now, "realtime", level, message))

    realtime = enter_realtime(realtime_request(cfg))
    try:
        for level, message in realtime.messages():
            note(level, message)
        deadlines = loop_deadlines(cfg, clock)
        deadlines.start(clock() + cfg.timing.period_ns)
        pacing = _TelemetryPacing(io, deadlines, note) if cfg.timing.align_to_telemetry else None

        def read_only() -> bool:  # read while spinning; the tick waits for its deadline
            io.read_one()
            return False

        poll = read_only if pacing is None else pacing.poll
        warm = None if pacing is None or pacing.understudy is None else pacing.warm
        duration_ns = round(duration_s * _NS_PER_S)
        bridge = io.bridge
        while not stop:
            offset_ns = deadlines.index * deadlines.period_ns
            if offset_ns > duration_ns:
                break
            deadline = deadlines.deadline_ns
            flight_time_s = offset_ns / 1e9
            bridge.prepare_tick(flight_time_s)
            if pacing is not None:
                pacing.begin(deadline, flight_time_s)
            wake = deadlines.wait(io.sleep, poll, warm)
            io.drain()
            tick_ns = clock()
            io.floor_ns = tick_ns + 1
            early_due = pacing.early_due(deadline, wake) if pacing is not None else None
            out = bridge.tick_command(tick_ns, flight_time_s)
            sent = io.send(out)
            bridge.finish_tick(out)
            _finish_tick(io, series, out, deadline, wake, sent, deadlines.overruns, on_tick, early_due_ns=early_due)
            state["ticks"] += 1
            state["flight_time_s"] = out.flight_time_s
            if pacing is not None:
                pacing.after_tick(deadline, out, state)
            deadlines.advance()
            state["overruns"] = deadlines.overruns
            io.collector.collect()
        if pacing is not None and pacing.understudy is not None:
            note(LEVEL_INFO, f"rehearsed the tick's code before {pacing.rehearsals} of {state['ticks']} spins "
                             "(warm_tick_path; from the alignment on)")
        if deadlines.margin is not None:
            note(LEVEL_INFO, deadlines.margin.describe())
    finally:
        realtime.restore()


def _lockstep_loop(
    io: _Io,
    series: FlightSeries,
    state: dict[str, Any],
    duration_s: float,
    stop: StopFlag,
    on_tick: Callable[[TickOutput], None] | None,
) -> None:
    bridge = io.bridge
    cfg = bridge.config
    clock = io.clock
    handled = 0
    first_us: int | None = None
    silent_limit_ns = round(5 * cfg.timing.lockstep_timeout_s * _NS_PER_S)
    last_frame_ns = clock()
    warned = False
    spin_ns = round(LOCKSTEP_SPIN_S * _NS_PER_S)
    while not stop:
        if bridge.frames == handled:
            if not _spin_for_frame(io, handled, spin_ns) and io.link.wait_readable(0.05):
                io.drain()
            now = clock()
            if bridge.frames == handled:
                waited = now - last_frame_ns
                if waited > cfg.timing.lockstep_timeout_s * _NS_PER_S and not warned:
                    warned = True
                    io.recorder.record("/events", now, _log_event(now, 3, "lockstep", "no simulator frame for "
                                                                 f"{cfg.timing.lockstep_timeout_s:g} s; waiting"))
                if waited > silent_limit_ns:
                    raise LinkError(
                        f"lockstep: no HIL_STATE_QUATERNION frame from system {cfg.link.target_system} for "
                        f"{waited / 1e9:.1f} s (5 x lockstep_timeout_s)"
                    )
                continue
        arrival = bridge.frame_arrival_mono_ns or clock()
        handled = bridge.frames
        last_frame_ns = arrival
        warned = False
        sim_us = bridge.sim_time_us or 0
        if first_us is None:
            first_us = sim_us
        flight_time_s = (sim_us - first_us) / 1e6
        if flight_time_s > duration_s:
            break
        tick_ns = clock()
        out = bridge.tick_command(tick_ns, flight_time_s)
        sent = io.send(out)
        bridge.finish_tick(out)
        _finish_tick(io, series, out, arrival, tick_ns, sent, 0, on_tick)
        state["ticks"] += 1
        state["flight_time_s"] = flight_time_s
        let_the_recorder_catch_up(io.recorder)
        io.collector.collect()


def _spin_for_frame(io: _Io, handled: int, spin_ns: int) -> bool:
    """Read the link without sleeping for up to ``spin_ns``; True once a frame after ``handled`` is in.

    Between reads, a recorder that can write on this thread (``pump``) writes
    a few queued records: the simulator is stepping, so this time is idle, and
    using it saves handing the interpreter lock to the log writer thread and
    back on every frame. A few records take ~15 µs, the most a frame's
    arrival can wait for the next read.
    """
    bridge, clock = io.bridge, io.clock
    pump = getattr(io.recorder, "pump", None)
    until = clock() + spin_ns
    while True:
        io.drain()
        if bridge.frames != handled:
            return True
        if clock() >= until:
            return False
        if pump is not None:
            pump(LOCKSTEP_PUMP_RECORDS)


def let_the_recorder_catch_up(
    recorder: Recorder,
    *,
    high_water: int = LOCKSTEP_BACKLOG_RECORDS,
    max_wait_s: float = LOCKSTEP_BACKLOG_WAIT_S,
    sleep: Callable[[float], None] = time.sleep,
) -> float:
    """Lockstep backpressure (see ``LOCKSTEP_BACKLOG_RECORDS``); returns the seconds waited.

    A recorder without a ``queued`` count is never waited for.
    """
    queued = getattr(recorder, "queued", None)
    if queued is None or queued <= high_water:
        return 0.0
    start = time.monotonic()
    while recorder.queued > high_water // 2 and time.monotonic() - start < max_wait_s:
        sleep(0.001)
    return time.monotonic() - start


def _log_event(mono_ns: int, level: int, name: str, message: str) -> dict[str, Any]:
    return {
        "timestamp": {"sec": mono_ns // _NS_PER_S, "nsec": mono_ns % _NS_PER_S},
        "level": level,
        "message": message,
        "name": name,
        "file": "autopilot/runner.py",
        "line": 0,
    }
