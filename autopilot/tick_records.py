"""What the bridge reports: its records (``/telemetry``, ``/sim/true_state``, ``/events`` and each tick's
``/setpoint``, ``/command``, ``/controller_state``) and its counters.

Every part of the bridge appends to one :class:`Records` in the order things
happen; the tick hands the list over in its :class:`~autopilot.bridge.TickOutput`.
A ``/telemetry`` or ``/sim/true_state`` payload is deferred (:class:`Deferred`):
it is built by :func:`built` when the tick's records are taken, after its
command is out, so reading a measurement costs no dictionary. Topics and
fields are those of ``logs/channels.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

LEVEL_DEBUG, LEVEL_INFO, LEVEL_WARNING, LEVEL_ERROR = 1, 2, 3, 4

_NS_PER_S = 1_000_000_000
_TELEMETRY_FIELDS = ("airspeed_m_s", "groundspeed_m_s", "pitch_rad", "pitch_rate_rad_s", "roll_rad", "altitude_m",
                     "climb_m_s", "throttle_pct")
#: What ``/events`` says emitted the bridge's events (kept from before the bridge was split, so records stay the same).
_EVENT_FILE = "autopilot/bridge.py"

Record = tuple[str, int, Any]


@dataclass
class BridgeCounters:
    """What the bridge saw and refused, by kind."""

    chunks: int = 0
    messages: int = 0
    bad_data: int = 0
    other_system: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    vehicle_heartbeats: int = 0
    failsafes: int = 0
    engages: int = 0
    speed_changes: int = 0

    def reject(self, kind: str) -> None:
        """Count one rejection of ``kind`` (``rejected[kind]``)."""
        self.rejected[kind] = self.rejected.get(kind, 0) + 1


class Deferred:
    """A record payload built when the tick's records are taken, after its command is out (``build(*args)``)."""

    __slots__ = ("args", "build")

    def __init__(self, build: Any, *args: Any) -> None:
        self.build, self.args = build, args


def built(records: list[Record]) -> list[tuple[str, int, dict[str, Any]]]:
    """``records`` with every :class:`Deferred` payload built, in place."""
    for i, (topic, mono_ns, payload) in enumerate(records):
        if type(payload) is Deferred:
            records[i] = (topic, mono_ns, payload.build(*payload.args))
    return records


def telemetry_payload(
    arrival_mono_ns: int, message: str, vehicle_time_us: int | None, reason: str | None,
    keys: tuple[str, ...], values: tuple[float, ...],
) -> dict[str, Any]:
    """A ``/telemetry`` payload: ``keys`` of ``values`` (a non-finite value as ``None``), the other fields ``None``."""
    payload: dict[str, Any] = {
        "arrival_mono_ns": arrival_mono_ns, "message": message, "vehicle_time_us": vehicle_time_us,
    }
    payload.update(dict.fromkeys(_TELEMETRY_FIELDS))
    payload["accepted"] = reason is None
    payload["reject_reason"] = reason
    for key, value in zip(keys, values, strict=True):
        payload[key] = value if math.isfinite(value) else None
    return payload


def true_state_payload(
    arrival_mono_ns: int, vehicle_time_us: int, airspeed_m_s: float, pitch_rad: float, pitch_rate_rad_s: float,
    altitude_m: float,
) -> dict[str, Any]:
    """A ``/sim/true_state`` payload (the simulator's true state of a ``HIL_STATE_QUATERNION``)."""
    return {
        "arrival_mono_ns": arrival_mono_ns,
        "vehicle_time_us": vehicle_time_us,
        "airspeed_m_s": airspeed_m_s,
        "pitch_rad": pitch_rad,
        "pitch_rate_rad_s": pitch_rate_rad_s,
        "altitude_m": altitude_m,
        "distance_m": None,
    }


class Records:
    """The records and human-readable event messages since they were last taken."""

    __slots__ = ("messages", "pending")

    def __init__(self) -> None:
        self.pending: list[Record] = []
        self.messages: list[str] = []

    def telemetry(
        self, arrival_mono_ns: int, message: str, vehicle_time_us: int | None, reason: str | None,
        keys: tuple[str, ...], values: tuple[float, ...],
    ) -> None:
        """A ``/telemetry`` record (:func:`telemetry_payload`), built after the tick's command."""
        self.pending.append((
            "/telemetry", arrival_mono_ns,
            Deferred(telemetry_payload, arrival_mono_ns, message, vehicle_time_us, reason, keys, values),
        ))

    def true_state(
        self, arrival_mono_ns: int, vehicle_time_us: int, airspeed_m_s: float, pitch_rad: float,
        pitch_rate_rad_s: float, altitude_m: float,
    ) -> None:
        """A ``/sim/true_state`` record (:func:`true_state_payload`), built after the tick's command."""
        self.pending.append((
            "/sim/true_state", arrival_mono_ns,
            Deferred(true_state_payload, arrival_mono_ns, vehicle_time_us, airspeed_m_s, pitch_rad, pitch_rate_rad_s,
                     altitude_m),
        ))

    def event(self, mono_ns: int, level: int, name: str, message: str) -> None:
        """An ``/events`` record, its message kept for the tick's status line too."""
        self.messages.append(message)
        self.pending.append((
            "/events",
            mono_ns,
            {
                "timestamp": {"sec": mono_ns // _NS_PER_S, "nsec": mono_ns % _NS_PER_S},
                "level": level,
                "message": message,
                "name": name,
                "file": _EVENT_FILE,
                "line": 0,
            },
        ))

    def take(self) -> tuple[list[Record], tuple[str, ...]]:
        """The records (deferred payloads not yet built) and the messages, both emptied here."""
        records, self.pending = self.pending, []
        messages = tuple(self.messages)
        self.messages.clear()
        return records, messages


def append_tick_records(
    records: list[Any], out: Any, *, output: str, elevator_norm: float, elevator_pwm_us: int | None,
    throttle_pwm_us: int | None, error_model: Any, law_state: list[float],
) -> None:
    """Append the tick's ``/setpoint``, ``/command`` and ``/controller_state`` for ``out``
    (a :class:`~autopilot.bridge.TickOutput`).

    ``elevator_norm`` and the PWM values are what the actuator packet carried
    (:mod:`autopilot.outputs`; PWM ``None`` on the ``hil`` path, 0 when
    released); ``error_model`` is ``None`` when the law did not fly.
    """
    tick_mono_ns = out.tick_mono_ns
    tick_fields = {"tick": out.tick, "tick_mono_ns": tick_mono_ns, "flight_time_s": out.flight_time_s}
    setpoint, measured = out.setpoint, out.measured
    (elevator, throttle), unlimited, saturated = out.command, out.unlimited, out.saturated
    records.append(("/setpoint", tick_mono_ns, {**tick_fields, "airspeed_m_s": setpoint[0], "pitch_rad": setpoint[1]}))
    records.append((
        "/command",
        tick_mono_ns,
        {
            **tick_fields,
            "engaged": out.engaged,
            "output": output,
            "elevator_rad": elevator,
            "throttle_norm": throttle,
            "elevator_norm": elevator_norm,
            "elevator_pwm_us": elevator_pwm_us,
            "throttle_pwm_us": throttle_pwm_us,
            "elevator_unlimited_rad": unlimited[0],
            "throttle_unlimited_norm": unlimited[1],
            "elevator_saturated": saturated[0],
            "throttle_saturated": saturated[1],
        },
    ))
    records.append((
        "/controller_state",
        tick_mono_ns,
        {
            **tick_fields,
            "error_model": [] if error_model is None else list(error_model),
            "x": law_state,
            "measured_airspeed_m_s": None if measured is None else measured[0],
            "measured_pitch_rad": None if measured is None else measured[1],
        },
    ))
