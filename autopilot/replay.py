"""Re-execute a run: the logged raw telemetry, at the logged tick times, through the loop's own code.

It lives with the Bridge it drives: ``logs/`` reads the run log, this module
rebuilds the loop from the log's attachments and runs it again.

``replay_run(run)`` builds :class:`autopilot.bridge.Bridge` from the run's
``controller.json`` (or another controller file's text), ``scenario.toml``
and ``config.toml`` attachments, then, per the replay rule of
docs/CONTRACTS.md, for each logged tick (``/command``: ``tick``,
``tick_mono_ns``, ``flight_time_s``) hands it every ``/mavlink/in`` frame
whose arrival (its log time on the bridge's monotonic clock) is
``<= tick_mono_ns`` and not yet fed, in logged order, then calls
``Bridge.tick(tick_mono_ns, flight_time_s)``.

It compares, tick by tick, the replayed commands with the logged ones
(``elevator_rad``, ``throttle_norm``: maximum and RMS difference, ticks that
differ, first such tick; ``engaged``) and the replayed packets with the
logged ``/mavlink/out`` frames of that tick (the frames sent after the tick's
snapshot, grouped by their common send stamp). With the run's own
controller every difference must be exactly zero: the loop is deterministic.
With another controller the telemetry is still the flown one (open loop:
the vehicle is not re-simulated), so the difference says what the other
controller would have commanded from the same inputs.

Optionally every replayed record (raw frames in and out included) goes to a
recorder, e.g. a new ``McapRecorder`` on the original's run clock.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.bridge import Bridge
from autopilot.recording import Recorder
from logs.channels import (
    ATTACHMENT_CONFIG,
    ATTACHMENT_CONTROLLER,
    ATTACHMENT_SCENARIO,
    COMMAND,
    MAVLINK_IN,
    MAVLINK_OUT,
)
from logs.errors import LogFormatError
from logs.reader import Run

#: The attachments replay builds the loop from.
REQUIRED_ATTACHMENTS = (ATTACHMENT_CONTROLLER, ATTACHMENT_SCENARIO, ATTACHMENT_CONFIG)
#: The ``/command`` fields replay reads: the tick's clock, and what it compares.
_COMMAND_FIELDS = ("tick", "tick_mono_ns", "flight_time_s", "engaged", "elevator_rad", "throttle_norm")
#: Replay waits while the recorder holds more than this fraction of its queue (it is not real time).
_BACKPRESSURE_FRACTION = 0.5


@dataclass(frozen=True)
class CommandDifference:
    """Replayed minus logged, for one command field over all ticks."""

    field: str
    max_abs: float
    rms: float
    ticks_different: int
    first_tick_different: int | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "field": self.field,
            "max_abs": self.max_abs,
            "rms": self.rms,
            "ticks_different": self.ticks_different,
            "first_tick_different": self.first_tick_different,
        }


@dataclass(frozen=True)
class ReplayResult:
    ticks: int
    packets_fed: int
    controller_sha256: str
    logged_controller_sha256: str | None
    commands: tuple[CommandDifference, ...]
    engaged_ticks_different: int
    packet_ticks_compared: int
    packet_ticks_different: int

    @property
    def identical(self) -> bool:
        """Every command bit-identical and every compared tick's packets byte-identical."""
        return (
            all(d.ticks_different == 0 for d in self.commands)
            and self.engaged_ticks_different == 0
            and self.packet_ticks_different == 0
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "packets_fed": self.packets_fed,
            "controller_sha256": self.controller_sha256,
            "logged_controller_sha256": self.logged_controller_sha256,
            "same_controller": self.controller_sha256 == self.logged_controller_sha256,
            "identical": self.identical,
            "commands": [d.to_dict() for d in self.commands],
            "engaged_ticks_different": self.engaged_ticks_different,
            "packet_ticks_compared": self.packet_ticks_compared,
            "packet_ticks_different": self.packet_ticks_different,
        }


def replay_run(run: Run, *, controller_text: str | None = None, recorder: Recorder | None = None) -> ReplayResult:
    """Replay ``run`` (see module docstring); ``controller_text`` replaces the run's controller file.

    Raises ``LogFormatError`` when the run lacks what replay needs, and the
    loop's ``ConfigError`` when the controller does not fit the run's config
    (e.g. another rate).
    """
    offset_ns = _check_replayable(run)
    texts = {name: run.attachments[name].data.decode("utf-8") for name in REQUIRED_ATTACHMENTS}
    logged_text = texts[ATTACHMENT_CONTROLLER]
    bridge = Bridge.from_texts(
        controller_text if controller_text is not None else logged_text,
        texts[ATTACHMENT_SCENARIO],
        texts[ATTACHMENT_CONFIG],
        source=str(run.path),
    )
    logged = _Logged.read(run, offset_ns)
    replayed = _Replayed(len(logged.tick))
    _run_ticks(bridge, logged, replayed, recorder)
    command = logged.command
    diffs = tuple(
        _difference(name, values, np.asarray(command[name], dtype=float), logged.tick)
        for name, values in (("elevator_rad", replayed.elevator), ("throttle_norm", replayed.throttle))
    )
    return ReplayResult(
        ticks=len(logged.tick),
        packets_fed=replayed.fed,
        controller_sha256=str(bridge.controller.sha256),
        logged_controller_sha256=_sha(logged_text),
        commands=diffs,
        engaged_ticks_different=int(np.sum(replayed.engaged != np.asarray(command["engaged"], dtype=bool))),
        packet_ticks_compared=replayed.packet_compared,
        packet_ticks_different=int(replayed.packet_different),
    )


def _check_replayable(run: Run) -> int:
    """``LogFormatError`` unless ``run`` has what replay needs; its log time minus the bridge's monotonic time."""
    missing = [name for name in REQUIRED_ATTACHMENTS if name not in run.attachments]
    if missing:
        raise LogFormatError(
            f"run log {run.path} lacks the attachment(s) {', '.join(missing)} replay builds the loop from; "
            f"it has {', '.join(run.attachments) or 'none'}"
        )
    run.require([COMMAND.topic, MAVLINK_IN.topic], purpose="replay")
    clock = run.run_clock
    if clock is None:
        raise LogFormatError(
            f"run log {run.path} has no run clock (run_clock_wall_ns/run_clock_mono_ns in its 'run' metadata)"
        )
    return clock[0] - clock[1]


@dataclass(frozen=True)
class _Logged:
    """What the run logged, on the bridge's monotonic clock: its ticks, the frames it read, the frames it sent."""

    command: dict[str, np.ndarray]
    tick: np.ndarray
    tick_mono: list[int]
    flight_time: list[float]
    in_mono: np.ndarray
    in_data: np.ndarray
    out_groups: list[tuple[int, list[bytes]]]

    @classmethod
    def read(cls, run: Run, offset_ns: int) -> _Logged:
        arrays = run.arrays_many(
            [COMMAND.topic, MAVLINK_IN.topic, MAVLINK_OUT.topic],
            fields={COMMAND.topic: _COMMAND_FIELDS},
        )
        command = arrays[COMMAND.topic]
        first_tick_ns = int(command["tick_mono_ns"][0]) if len(command["tick"]) else 0
        return cls(
            command=command,
            tick=command["tick"],
            tick_mono=command["tick_mono_ns"].tolist(),
            flight_time=command["flight_time_s"].tolist(),
            in_mono=arrays[MAVLINK_IN.topic]["log_time_ns"] - offset_ns,
            in_data=arrays[MAVLINK_IN.topic]["data"],
            out_groups=_out_groups(arrays[MAVLINK_OUT.topic], offset_ns, first_tick_ns),
        )


class _Replayed:
    """What the replayed loop did, tick by tick, and how many logged frames it was fed."""

    def __init__(self, n: int) -> None:
        self.elevator = np.empty(n)
        self.throttle = np.empty(n)
        self.engaged = np.empty(n, dtype=bool)
        self.fed = 0
        self.packet_compared = 0
        self.packet_different = 0


def _run_ticks(bridge: Bridge, logged: _Logged, replayed: _Replayed, recorder: Recorder | None) -> None:
    """Feed each tick the frames that had arrived by its snapshot, tick, compare its packets, record."""
    queue_limit = _queue_limit(recorder)
    in_mono, in_data = logged.in_mono, logged.in_data
    fed = 0
    for k in range(len(logged.tick)):
        tick_ns = int(logged.tick_mono[k])
        while fed < len(in_mono) and in_mono[fed] <= tick_ns:
            data = in_data[fed]
            arrival = int(in_mono[fed])
            if recorder is not None:
                recorder.record_raw(MAVLINK_IN.topic, arrival, data)
            bridge.on_packet(data, arrival)
            fed += 1
        replayed.fed = fed
        out = bridge.tick(tick_ns, float(logged.flight_time[k]))
        replayed.elevator[k], replayed.throttle[k] = out.command
        replayed.engaged[k] = out.engaged
        if k < len(logged.out_groups):
            stamp, packets = logged.out_groups[k]
            replayed.packet_compared += 1
            replayed.packet_different += list(out.packets) != packets
        else:
            stamp = tick_ns
        if recorder is not None:
            for packet in out.packets:
                recorder.record_raw(MAVLINK_OUT.topic, stamp, packet)
            for topic, mono_ns, payload in out.records:
                recorder.record(topic, mono_ns, payload)
            _wait_for(recorder, queue_limit)


def _sha(controller_text: str) -> str | None:
    try:
        document = json.loads(controller_text)
    except ValueError:
        return None
    value = document.get("sha256") if isinstance(document, dict) else None
    return value if isinstance(value, str) else None


def _out_groups(out: dict[str, np.ndarray], offset_ns: int, first_tick_ns: int) -> list[tuple[int, list[bytes]]]:
    """The logged ``/mavlink/out`` frames sent from the first tick on, grouped by send stamp, in order.

    The loop sends each tick's packets together and stamps them all with one
    send time, so the k-th group is the k-th tick's packets.
    """
    stamps = (out["log_time_ns"] - offset_ns).tolist()
    groups: list[tuple[int, list[bytes]]] = []
    for stamp, data in zip(stamps, out["data"]):
        if stamp < first_tick_ns:
            continue
        if groups and groups[-1][0] == stamp:
            groups[-1][1].append(data)
        else:
            groups.append((int(stamp), [data]))
    return groups


def _difference(name: str, replayed: np.ndarray, logged: np.ndarray, ticks: np.ndarray) -> CommandDifference:
    d = replayed - logged
    differs = ~((replayed == logged) | (np.isnan(replayed) & np.isnan(logged)))
    finite = d[np.isfinite(d)]
    first = int(ticks[np.flatnonzero(differs)[0]]) if differs.any() else None
    return CommandDifference(
        field=name,
        max_abs=float(np.max(np.abs(finite))) if len(finite) else 0.0,
        rms=float(np.sqrt(np.mean(finite * finite))) if len(finite) else 0.0,
        ticks_different=int(differs.sum()),
        first_tick_different=first,
    )


def _queue_limit(recorder: Recorder | None) -> int | None:
    size = getattr(recorder, "queue_size", None)
    return None if size is None else max(1, int(size * _BACKPRESSURE_FRACTION))


def _wait_for(recorder: Recorder, limit: int | None, *, timeout_s: float = 60.0) -> None:
    """Replay is not real time: let the recorder's writer catch up instead of dropping records."""
    if limit is None:
        return
    deadline = time.monotonic() + timeout_s
    while getattr(recorder, "queued", 0) > limit and time.monotonic() < deadline:
        time.sleep(0.005)
