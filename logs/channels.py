"""The run log's channels: shared contract 3, in one place.

Every topic of a run's MCAP file, its message encoding and its JSON Schema.
Field names carry their units. Writers (the loop, through a recorder) and
readers (``log info``, replay, analyze, the Rerun view) use these names and
nothing else. The README's "Run logs" section lists the same table
(``tests/logs/test_logs_readme.py`` keeps them in step).

Clocks: every payload says which clock its times come from:

* ``mono_ns`` / ``*_mono_ns``: the bridge's ``time.monotonic_ns()``;
* ``vehicle_time_us`` / ``time_boot_ms``: the vehicle's (or simulator's) clock;
* ``flight_time_s``: seconds since the loop engaged on its tick clock (in
  lockstep, the simulator's time).

The MCAP ``log_time`` of a record is the run clock in nanoseconds (wall-clock
epoch of the run start plus monotonic time elapsed), see ``logs/recorder.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

JSON = "json"
RAW_MAVLINK = "mavlink2"  # schema-less channel; each message is one raw MAVLink frame


@dataclass(frozen=True)
class Channel:
    """A topic, its schema name and JSON Schema (``None`` for raw bytes)."""

    topic: str
    schema_name: str
    schema: dict[str, Any] | None
    description: str

    @property
    def message_encoding(self) -> str:
        return JSON if self.schema is not None else RAW_MAVLINK


def _num(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _opt_num(description: str) -> dict[str, Any]:
    return {"type": ["number", "null"], "description": description}


def _int(description: str) -> dict[str, Any]:
    return {"type": "integer", "description": description}


def _object(title: str, properties: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
    }


_TICK_FIELDS = {
    "tick": _int("tick index since the loop started, 0-based"),
    "tick_mono_ns": _int("monotonic instant the tick took its telemetry snapshot"),
    "flight_time_s": _num("seconds since engage on the tick clock (lockstep: simulated time)"),
}

TELEMETRY = Channel(
    "/telemetry",
    "hil_autopilot.Telemetry",
    _object(
        "Telemetry as received",
        {
            "arrival_mono_ns": _int("monotonic arrival time at the bridge"),
            "message": {"type": "string", "description": "MAVLink message name it came from"},
            "vehicle_time_us": _opt_num("vehicle timestamp (time_boot_ms*1000 or time_usec)"),
            "airspeed_m_s": _opt_num("indicated airspeed"),
            "groundspeed_m_s": _opt_num("ground speed"),
            "pitch_rad": _opt_num("pitch, positive nose up"),
            "pitch_rate_rad_s": _opt_num("pitch rate, positive nose up"),
            "roll_rad": _opt_num("roll, positive right wing down"),
            "altitude_m": _opt_num("altitude above mean sea level"),
            "climb_m_s": _opt_num("climb rate, positive up"),
            "throttle_pct": _opt_num("throttle reported by the vehicle, percent"),
            "accepted": {"type": "boolean", "description": "false when rejected as implausible"},
            "reject_reason": {"type": ["string", "null"], "description": "why it was rejected"},
        },
        required=["arrival_mono_ns", "message", "accepted"],
    ),
    "Each decoded telemetry message the loop uses, with vehicle and arrival time",
)

SETPOINT = Channel(
    "/setpoint",
    "hil_autopilot.Setpoint",
    _object(
        "Setpoints",
        {**_TICK_FIELDS, "airspeed_m_s": _num("airspeed setpoint"), "pitch_rad": _num("pitch setpoint, positive nose up")},
    ),
    "Airspeed and pitch setpoints, one per tick",
)

COMMAND = Channel(
    "/command",
    "hil_autopilot.Command",
    _object(
        "Actuator commands",
        {
            **_TICK_FIELDS,
            "engaged": {"type": "boolean", "description": "false while in failsafe"},
            "output": {"type": "string", "description": "hil or rc-override"},
            "elevator_rad": _num("commanded elevator, positive trailing edge down"),
            "throttle_norm": _num("commanded throttle 0..1"),
            "elevator_norm": _num("elevator normalised -1..1 over [min, max]"),
            "elevator_pwm_us": _opt_num("RC override PWM, rc-override output only (0 = released)"),
            "throttle_pwm_us": _opt_num("RC override PWM, rc-override output only (0 = released)"),
            "elevator_unlimited_rad": _num("controller output before position/rate limits"),
            "throttle_unlimited_norm": _num("controller output before position/rate limits"),
            "elevator_saturated": {"type": "boolean", "description": "a position or rate limit was active"},
            "throttle_saturated": {"type": "boolean", "description": "a position or rate limit was active"},
        },
        required=[*_TICK_FIELDS, "engaged", "output", "elevator_rad", "throttle_norm"],
    ),
    "Commands sent to the vehicle, in engineering units, normalised and PWM",
)

CONTROLLER_STATE = Channel(
    "/controller_state",
    "hil_autopilot.ControllerState",
    _object(
        "Controller state",
        {
            **_TICK_FIELDS,
            "error_model": {"type": "array", "items": {"type": "number"}, "description": "setpoint minus measurement, model units, inputs order"},
            "x": {"type": "array", "items": {"type": "number"}, "description": "discrete controller state after the update"},
            "measured_airspeed_m_s": _opt_num("measurement the tick used"),
            "measured_pitch_rad": _opt_num("measurement the tick used"),
        },
    ),
    "Discrete controller state and the errors it saw",
)

LOOP_TIMING = Channel(
    "/loop_timing",
    "hil_autopilot.LoopTiming",
    _object(
        "Loop timing",
        {
            **_TICK_FIELDS,
            "deadline_mono_ns": _int("the tick's absolute deadline (lockstep: frame arrival)"),
            "wake_mono_ns": _int("when the loop woke for it"),
            "lateness_us": _num("wake minus deadline (an early tick: wake minus its telemetry's arrival)"),
            "compute_us": _num("snapshot to command sent"),
            "telemetry_to_command_us": _opt_num("arrival of the freshest telemetry to command sent"),
            "overruns": _int("ticks missed so far"),
            "early": {
                "type": "boolean",
                "description": "the tick ran before its deadline, once its fresh telemetry was in (lateness is then "
                "from that arrival); not in logs of earlier versions",
            },
        },
        required=[*_TICK_FIELDS, "deadline_mono_ns", "wake_mono_ns", "lateness_us", "compute_us",
                  "telemetry_to_command_us", "overruns"],
    ),
    "Per-tick scheduling: lateness, compute time, overruns",
)

EVENTS = Channel(
    "/events",
    "foxglove.Log",
    _object(
        "foxglove.Log",
        {
            "timestamp": {
                "type": "object",
                "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
                "required": ["sec", "nsec"],
            },
            "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL (foxglove.LogLevel)"},
            "message": {"type": "string"},
            "name": {"type": "string", "description": "event kind: engage, failsafe, reject, error, ..."},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    ),
    "Engage, failsafe, rejected input and errors, in the shape of foxglove.Log",
)

SIM_TRUE_STATE = Channel(
    "/sim/true_state",
    "hil_autopilot.SimTrueState",
    _object(
        "Simulator true state",
        {
            "arrival_mono_ns": _int("monotonic arrival time at the bridge"),
            "vehicle_time_us": _num("simulated time"),
            "airspeed_m_s": _num("true airspeed"),
            "pitch_rad": _num("true pitch"),
            "pitch_rate_rad_s": _num("true pitch rate"),
            "altitude_m": _num("altitude"),
            "distance_m": _opt_num("distance flown, when known"),
        },
        required=["arrival_mono_ns", "vehicle_time_us", "airspeed_m_s", "pitch_rad"],
    ),
    "The built-in simulator's true state (HIL_STATE_QUATERNION), when it flies",
)

RECORDER = Channel(
    "/recorder",
    "hil_autopilot.RecorderStats",
    _object(
        "Recorder statistics",
        {
            "mono_ns": _int("when written"),
            "records": _int("records written so far"),
            "dropped": _int("records dropped so far (queue full, or recorded after close)"),
            "failed": _int("records accepted but not writable (unknown topic, payload not JSON)"),
        },
    ),
    "The recorder's own counters, at least once a second and at close",
)

MAVLINK_IN = Channel("/mavlink/in", "", None, "Every raw MAVLink frame received, log_time = arrival")
MAVLINK_OUT = Channel("/mavlink/out", "", None, "Every raw MAVLink frame sent, log_time = send")

ALL_CHANNELS: tuple[Channel, ...] = (
    TELEMETRY,
    SETPOINT,
    COMMAND,
    CONTROLLER_STATE,
    LOOP_TIMING,
    EVENTS,
    SIM_TRUE_STATE,
    RECORDER,
    MAVLINK_IN,
    MAVLINK_OUT,
)
BY_TOPIC: dict[str, Channel] = {c.topic: c for c in ALL_CHANNELS}


def _imported(channel: Channel, nullable: tuple[str, ...], schema_name: str) -> Channel:
    """``channel`` as a log imported from another autopilot writes it: ``nullable`` fields may be ``null``."""
    properties = dict(channel.schema["properties"])
    schema = {**channel.schema, "title": f"{channel.schema['title']} (imported)", "properties": properties}
    for name in nullable:
        prop = schema["properties"][name]
        schema["properties"][name] = {**prop, "type": ["number", "null"],
                                      "description": prop["description"] + "; null: not in the imported log"}
    return Channel(channel.topic, schema_name, schema, channel.description + " (imported from another autopilot's log)")


#: ``/setpoint`` and ``/command`` of a run log imported from a .tlog, .bin or .ulg (``logs.foreign``):
#: a target or output the log lacks is ``null``; ``elevator_rad`` always is (no log gives the surface angle).
IMPORTED_SETPOINT = _imported(SETPOINT, ("airspeed_m_s", "pitch_rad"), "hil_autopilot.ImportedSetpoint")
IMPORTED_COMMAND = _imported(
    COMMAND, ("elevator_rad", "throttle_norm", "elevator_norm"), "hil_autopilot.ImportedCommand"
)
IMPORTED_CHANNELS: tuple[Channel, ...] = tuple(
    {SETPOINT.topic: IMPORTED_SETPOINT, COMMAND.topic: IMPORTED_COMMAND}.get(c.topic, c) for c in ALL_CHANNELS
)

#: Attachment names (MCAP attachments) and metadata record names.
ATTACHMENT_CONTROLLER = "controller.json"
ATTACHMENT_AIRCRAFT = "aircraft.toml"
ATTACHMENT_SCENARIO = "scenario.toml"
ATTACHMENT_CONFIG = "config.toml"
METADATA_RUN = "run"  # software_version, source_sha256, command_line, host, start_time_utc, controller_sha256, ...
METADATA_RUN_END = "run_end"  # ticks, dropped, ended ("clean", "signal", "error")

#: foxglove.LogLevel values.
LEVEL_DEBUG, LEVEL_INFO, LEVEL_WARNING, LEVEL_ERROR, LEVEL_FATAL = 1, 2, 3, 4, 5
