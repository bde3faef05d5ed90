"""The lockstep loop: one tick per ``HIL_STATE_QUATERNION`` (the end of a simulator frame).

Flight time is its ``time_usec`` minus the first frame's; the simulator is
the clock, so the loop may wait for the log writer (:func:`let_the_recorder_catch_up`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from autopilot.bridge import TickOutput
from autopilot.errors import LinkError
from autopilot.flight_series import FlightSeries
from autopilot.loop_link import LoopLink, StopFlag, log_event, record_tick
from autopilot.recording import Recorder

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

def lockstep_loop(
    io: LoopLink,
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
                    io.recorder.record("/events", now, log_event(now, 3, "lockstep", "no simulator frame for "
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
        record_tick(io, series, out, arrival, tick_ns, sent, 0, on_tick)
        state["ticks"] += 1
        state["flight_time_s"] = flight_time_s
        let_the_recorder_catch_up(io.recorder)
        io.collector.collect()


def _spin_for_frame(io: LoopLink, handled: int, spin_ns: int) -> bool:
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
