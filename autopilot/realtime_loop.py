"""The real-time loop: ticks on absolute monotonic deadlines (:class:`~autopilot.timing.DeadlineClock`).

Flight time is ``k * period``. While waiting it sleeps in ``select`` on the
link so packets are read as they arrive, and reads the link as it spins.
Once the grid is aligned to the telemetry (``align_to_telemetry``), a tick
whose fresh airspeed and pitch both came in its window runs at once, before
its deadline (``tick_on_telemetry``). In the ``low-cpu`` timing mode it
neither spins nor ticks early: one wake-up per tick, at its deadline.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from autopilot.bridge import TickOutput
from autopilot.config import TimingMode
from autopilot.flight_series import FlightSeries
from autopilot.loop_link import LoopLink, StopFlag, log_event, record_tick
from autopilot.realtime_os import LEVEL_INFO, LEVEL_WARNING, enter_realtime, realtime_request
from autopilot.timing import POLL_STOP_NS, SPIN_MAX_PERIOD_SHARE, DeadlineClock, loop_deadlines, telemetry_aligner

_NS_PER_S = 1_000_000_000


class TelemetryPacing:
    """The grid aligned to the telemetry (:class:`~autopilot.timing.PhaseAligner`), and ticks run on it.

    Once aligned, the spin covers the arrival window and, with
    ``tick_on_telemetry``, :meth:`poll` ends the wait as soon as fresh
    airspeed and pitch that came in this tick's window are in. Re-alignment
    turns that off until the new phase is known.
    """

    def __init__(self, io: LoopLink, deadlines: Any, note: Callable[[int, str], None]) -> None:
        self.io, self.deadlines, self.note = io, deadlines, note
        self.config = io.bridge.config
        self.aligner = telemetry_aligner(self.config)
        self.early_ok = False
        self.used_arrival: int | None = None
        self.window_start = 0
        self.fresh: int | None = None  # the arrival that let the tick run early (poll), else None
        #: The low-CPU mode never spins: aligned, only the grid moves (no arrival window, no early ticks).
        self.spins = self.config.timing.mode != TimingMode.LOW_CPU

    def begin(self, deadline_ns: int) -> None:
        self.window_start = deadline_ns - self.deadlines.window_ns - self.deadlines.spin_ns
        self.fresh = None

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
            if not aligner.reason and self.spins:
                deadlines.window_ns = min(aligner.window_ns, round(SPIN_MAX_PERIOD_SHARE * deadlines.period_ns))
                self.early_ok = self.config.timing.tick_on_telemetry
                deadlines.poll_stop_ns = 0 if self.early_ok else POLL_STOP_NS
            self.note(LEVEL_INFO if delay_ns or not aligner.reason else LEVEL_WARNING, aligner.describe())
        elif aligner.realigning and deadlines.window_ns:
            deadlines.window_ns = 0
            deadlines.poll_stop_ns = POLL_STOP_NS
            self.early_ok = False
            self.note(LEVEL_WARNING, aligner.describe())


def realtime_loop(
    io: LoopLink,
    series: FlightSeries,
    state: dict[str, Any],
    duration_s: float,
    stop: StopFlag,
    on_tick: Callable[[TickOutput], None] | None,
) -> None:
    """Fly real time until ``duration_s`` of flight time or ``stop``, the loop thread in its real-time settings."""
    cfg = io.bridge.config
    clock = io.clock

    def note(level: int, message: str) -> None:
        now = clock()
        io.recorder.record("/events", now, log_event(now, level, "realtime", message))
        series.events.append((now, "realtime", level, message))

    realtime = enter_realtime(realtime_request(cfg))
    try:
        for level, message in realtime.messages():
            note(level, message)
        deadlines = loop_deadlines(cfg, clock)
        deadlines.start(clock() + cfg.timing.period_ns)
        pacing = TelemetryPacing(io, deadlines, note) if cfg.timing.align_to_telemetry else None
        if cfg.timing.mode == TimingMode.LOW_CPU:
            note(LEVEL_INFO, "timing mode low-cpu: no spin, one wake-up per tick at its deadline")
        _tick_on_deadlines(io, series, state, deadlines, pacing, round(duration_s * _NS_PER_S), stop, on_tick)
        if deadlines.margin is not None:
            note(LEVEL_INFO, deadlines.margin.describe())
    finally:
        realtime.restore()


def _tick_on_deadlines(
    io: LoopLink,
    series: FlightSeries,
    state: dict[str, Any],
    deadlines: DeadlineClock,
    pacing: TelemetryPacing | None,
    duration_ns: int,
    stop: StopFlag,
    on_tick: Callable[[TickOutput], None] | None,
) -> None:
    """The ticks: wait for the deadline (or the tick's telemetry), drain, tick, send, record, advance."""
    bridge, clock = io.bridge, io.clock

    def read_only() -> bool:  # read while spinning; the tick waits for its deadline
        io.read_one()
        return False

    low_cpu = bridge.config.timing.mode == TimingMode.LOW_CPU
    # Low CPU: one wake-up per tick, at the deadline; what arrived meanwhile waits in the socket (its kernel
    # receive stamp says when it came) and is read right after the wake, before the tick's snapshot.
    sleep = time.sleep if low_cpu else io.sleep
    poll = None if low_cpu else read_only if pacing is None else pacing.poll
    while not stop:
        offset_ns = deadlines.index * deadlines.period_ns
        if offset_ns > duration_ns:
            break
        deadline = deadlines.deadline_ns
        flight_time_s = offset_ns / 1e9
        bridge.prepare_tick(flight_time_s)
        if pacing is not None:
            pacing.begin(deadline)
        wake = deadlines.wait(sleep, poll)
        io.drain()
        tick_ns = clock()
        io.floor_ns = tick_ns + 1
        early_due = pacing.early_due(deadline, wake) if pacing is not None else None
        out = bridge.tick_command(tick_ns, flight_time_s)
        sent = io.send(out)
        bridge.finish_tick(out)
        record_tick(io, series, out, deadline, wake, sent, deadlines.overruns, on_tick, early_due_ns=early_due)
        state["ticks"] += 1
        state["flight_time_s"] = out.flight_time_s
        if pacing is not None:
            pacing.after_tick(deadline, out, state)
        deadlines.advance()
        state["overruns"] = deadlines.overruns
        io.collector.collect()
