"""Flights for the hardening tests: the real runner in a thread, and decoding what the bridge sent.

:class:`ThreadFlight` flies the real runner (:func:`autopilot.runner.fly`)
over a real :class:`~autopilot.link.MavlinkLink` in a thread of the test, so
a test can impair the link, restart the vehicle and read the bridge's
counters while it flies; every wait is bounded.
"""

from __future__ import annotations

import itertools
import math
import threading
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig
from autopilot.flight_series import FlightResult
from autopilot.link import MavlinkLink
from autopilot.recording import NullRecorder
from autopilot.runner import StopFlag, fly
from design.controller_file import ControllerFile


def decode_all(datagrams: list[bytes]) -> list[Any]:
    """Every message in ``datagrams``, each datagram parsed on its own (a fresh robust parser)."""
    out: list[Any] = []
    for data in datagrams:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        out += [m for m in parser.parse_buffer(data) or [] if m.get_msgId() >= 0]
    return out


#: A gentle airspeed step then level flight: the loop is engaged and working, nothing saturates.
STEADY_SCENARIO = """
name = "hardening"
duration_s = 3600.0
[[airspeed_m_s]]
kind = "step"
at_s = 1.0
delta = 0.5
"""


def check_commands(messages: list) -> int:
    """Every actuator command is finite and inside its limits; returns how many were checked."""
    checked = 0
    for msg in messages:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            assert all(math.isfinite(c) for c in msg.controls), msg
            assert -1.0 <= msg.controls[1] <= 1.0 and 0.0 <= msg.controls[3] <= 1.0, msg
            checked += 1
        elif kind == "RC_CHANNELS_OVERRIDE":
            assert msg.chan2_raw in (0, 65535) or 800 <= msg.chan2_raw <= 2200, msg
            assert msg.chan3_raw in (0, 65535) or 800 <= msg.chan3_raw <= 2200, msg
            checked += 1
    return checked


class ThreadFlight:
    """One real-time or lockstep flight of the real runner in a thread (a context manager)."""

    def __init__(self, controller: ControllerFile, scenario: Any, config: FlyConfig, *, duration_s: float,
                 recorder: Any = None) -> None:
        self.link = MavlinkLink(config.link.connect, source_system=config.link.source_system,
                                source_component=config.link.source_component)
        try:
            self.bridge = Bridge(controller, scenario, config, datagrams=self.link.delivers_datagrams)
        except BaseException:
            self.link.close()
            raise
        self.recorder = NullRecorder() if recorder is None else recorder
        self.stop = StopFlag()
        self.result: FlightResult | None = None
        self.error: BaseException | None = None
        self._duration_s = duration_s
        self._thread = threading.Thread(target=self._run, name="bridge-flight", daemon=True)

    def _run(self) -> None:
        try:
            self.result = fly(self.bridge, self.link, self.recorder, duration_s=self._duration_s, stop=self.stop)
        except BaseException as exc:  # noqa: BLE001 - whatever ends the flight is handed to the test in finish()
            self.error = exc

    def __enter__(self) -> ThreadFlight:
        self._thread.start()
        return self

    def finish(self, timeout_s: float = 30.0) -> FlightResult:
        """Stop the flight (if still going), wait for it, and return its result."""
        self.stop.set("test over")
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "the flight did not stop within its timeout"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result

    def __exit__(self, *exc: object) -> None:
        self.stop.set("test over")
        self._thread.join(30.0)
        self.link.close()


class ListRecorder:
    """Keeps every record of a flight in memory (the loop's recorder port; tests only)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, int, Any]] = []

    def record(self, topic: str, mono_ns: int, payload: Any) -> None:
        self.records.append((topic, mono_ns, payload))

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        self.records.append((topic, mono_ns, data))

    def topic(self, name: str) -> list[tuple[int, Any]]:
        return [(t, p) for topic, t, p in list(self.records) if topic == name]


def stale_engaged_ticks(recorder: ListRecorder, timeout_ns: int) -> list[int]:
    """Ticks that flew (engaged) on an airspeed or pitch sample older than ``timeout_ns`` (must be none)."""
    import bisect

    arrivals = {"airspeed": [], "pitch": []}
    for _, payload in recorder.topic("/telemetry"):
        if payload["accepted"] and payload["message"] in ("VFR_HUD", "ATTITUDE"):
            arrivals["airspeed" if payload["message"] == "VFR_HUD" else "pitch"].append(payload["arrival_mono_ns"])
    for values in arrivals.values():
        values.sort()
    bad = []
    for _, command in recorder.topic("/command"):
        if not command["engaged"]:
            continue
        now = command["tick_mono_ns"]
        for values in arrivals.values():
            i = bisect.bisect_right(values, now)
            if i == 0 or now - values[i - 1] > timeout_ns:
                bad.append(command["tick"])
                break
    return bad


def reengage_jumps(recorder: ListRecorder) -> list[tuple[float, float]]:
    """At each engage after a disengaged tick: the command's change from the tick before (bumpless: 0)."""
    commands = [p for _, p in recorder.topic("/command")]
    jumps = []
    for before, now in itertools.pairwise(commands):
        if now["engaged"] and not before["engaged"]:
            jumps.append((abs(now["elevator_rad"] - before["elevator_rad"]), abs(now["throttle_norm"] - before["throttle_norm"])))
    return jumps
