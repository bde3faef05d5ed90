"""The runners: I/O and scheduling around the pure :class:`~autopilot.bridge.Bridge`; :func:`fly` is the entry.

A runner reads the link without blocking, stamps each read with its
monotonic arrival time (the kernel's receive stamp where the link has it,
never before the last tick's snapshot), records it raw on ``/mavlink/in``
and hands it to ``Bridge.on_packet``; at each tick it takes the snapshot
instant ``tick_mono_ns``, calls ``Bridge.tick_command``, sends the packets,
calls ``Bridge.finish_tick``, records the packets on ``/mavlink/out`` with
their send time, then hands the tick's records and its ``/loop_timing`` to
the recorder (which never waits). Nothing else: every decision is the
bridge's, so replay can re-execute it. The parts:

* :mod:`autopilot.loop_link`: the link, recorder and bridge wired together
  (:class:`~autopilot.loop_link.LoopLink`), the hello before the first tick,
  :class:`~autopilot.loop_link.StopFlag`;
* :mod:`autopilot.realtime_loop`: real time, on absolute monotonic deadlines
  (:class:`~autopilot.timing.DeadlineClock`), flight time ``k * period``;
* :mod:`autopilot.lockstep_loop`: one tick per ``HIL_STATE_QUATERNION`` (the
  end of a simulator frame), flight time = its ``time_usec`` minus the first
  frame's;
* :mod:`autopilot.flight_series`: what the flight did, tick by tick.

Before the first tick the runner sends a HEARTBEAT each second (so a
vehicle that answers whoever speaks first learns the bridge's address) and
waits, bounded by ``heartbeat_wait_s``, for the vehicle's heartbeat. SIGINT
and SIGTERM (:class:`StopFlag`) end the loop between ticks; the last packets
are always the bridge's trim / release (:meth:`Bridge.stop`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from autopilot.bridge import Bridge, TickOutput
from autopilot.flight_series import DEFAULT_MAX_SERIES_TICKS, FlightResult, FlightSeries
from autopilot.lockstep_loop import lockstep_loop
from autopilot.loop_link import LoopLink, StopFlag, log_event, wait_for_vehicle
from autopilot.realtime_loop import realtime_loop
from autopilot.realtime_os import LEVEL_INFO
from autopilot.recording import Recorder

__all__ = ["FlightResult", "StopFlag", "fly"]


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
    io = LoopLink(bridge, link, recorder, clock)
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
                lockstep_loop(io, series, state, duration_s, stop, on_tick)
            else:
                realtime_loop(io, series, state, duration_s, stop, on_tick)
        now, collected = clock(), io.collector.describe()
        io.recorder.record("/events", now, log_event(now, LEVEL_INFO, "loop", collected))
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
    return FlightResult(
        ticks=state["ticks"],
        overruns=state["overruns"],
        wall_s=(clock() - wall_start) / 1e9,
        flight_time_s=state["flight_time_s"],
        achieved_rate_hz=_achieved_rate_hz(series, state),
        ended=ended,
        series=series,
        lockstep=cfg.timing.lockstep,
        aligned_at_tick=state["aligned_at_tick"],
        alignments=state["alignments"],
    )


def _achieved_rate_hz(series: FlightSeries, state: dict[str, Any]) -> float:
    """Ticks per second between the first and last tick (from the last alignment on, when there was one)."""
    tick_ns = series.tick_mono_ns
    aligned = state["aligned_at_tick"]
    if aligned is not None and state["ticks"] == len(tick_ns) and aligned < len(tick_ns) - 1:
        tick_ns = tick_ns[aligned:]
    span_ns = int(tick_ns[-1] - tick_ns[0]) if len(tick_ns) > 1 else 0
    return (len(tick_ns) - 1) * 1e9 / span_ns if span_ns > 0 else math.nan
