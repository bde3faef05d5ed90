"""Read a MAVLink telemetry log (``.tlog``: MAVProxy, Mission Planner, QGroundControl) with pymavlink.

A ``.tlog`` is a sequence of (8-byte big-endian microseconds since the Unix
epoch, one raw MAVLink 1 or 2 frame), as ``pymavlink.mavutil`` reads it.
Here the records are split by the frames' header lengths (bytes that do not
start a record are skipped, as mavutil resynchronises), every frame is kept
raw, and the types read below are decoded with pymavlink's
``ardupilotmega`` dialect (a superset of ``common``; CRC checked): decoding
only those is about 5 times faster than mavutil decoding every message of a
ground station's log. The vehicle is the first system whose HEARTBEAT is not a
ground station's; its messages count as received (``/mavlink/in``), every
other system's (ground station, companion, our bridge) as sent.

Read from the vehicle:

* ``ATTITUDE``: pitch, roll, pitch rate (``time_boot_ms`` as vehicle time);
* ``VFR_HUD``: airspeed, ground speed, altitude, climb, throttle (percent);
* targets: ``NAV_CONTROLLER_OUTPUT`` (``nav_pitch``; airspeed target =
  ``VFR_HUD.airspeed + aspd_error``, ``aspd_error`` in cm/s from ArduPilot,
  which sends it so, in m/s from others), else ``ATTITUDE_TARGET`` (pitch of
  ``q``); ``MAV_CMD_DO_CHANGE_SPEED`` (airspeed, ``param1`` 0 or 1) the
  vehicle acknowledged ``ACCEPTED`` when there is no ``NAV_CONTROLLER_OUTPUT``;
* outputs: ``HIL_ACTUATOR_CONTROLS`` sent to the vehicle (controls 1 and 3,
  as our bridge and PX4 use them), else the vehicle's ``SERVO_OUTPUT_RAW``
  normalised with the ``SERVOn_FUNCTION/MIN/TRIM/MAX/REVERSED`` parameters the
  log holds (``PARAM_VALUE``; elevator function 19, throttle 70);
* events: flight mode changes (``HEARTBEAT.custom_mode``), ``STATUSTEXT``,
  commands and their acknowledgements.
"""

from __future__ import annotations

import math
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from logs.errors import LogFormatError
from logs.foreign.series import Event, ForeignLog, Series, TelemetryGroup, ordered
from logs.foreign.servo import servo_outputs
from logs.foreign.tlog_export import (
    INCOMPAT_SIGNED,
    SIGNATURE_LEN,
    STX_V1,
    STX_V2,
    V1_OVERHEAD,
    V2_OVERHEAD,
    split_frames,
)

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_RESULT_ACCEPTED = 0
HIL_INDEX_ELEVATOR, HIL_INDEX_THROTTLE = 1, 3


def read_tlog(path: Path) -> ForeignLog:
    """The content of the ``.tlog`` at ``path`` (see module docstring)."""
    messages, raw, vehicle = _scan(path)
    if vehicle is None:
        raise LogFormatError(f"{path}: no vehicle HEARTBEAT (a system that is not a ground station) in this .tlog")
    sysid, autopilot = vehicle
    log = ForeignLog(
        format="tlog",
        path=path,
        clock="tlog timestamps: microseconds since the Unix epoch",
        vehicle=f"MAVLink system {sysid} (autopilot {autopilot})",
        wall_ns0=0,
        raw=raw,
    )
    mine = {k: [(t, m) for t, m in v if m.get_srcSystem() == sysid] for k, v in messages.items()}
    _telemetry(log, mine)
    _targets(log, mine, messages, ardupilot=autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA)
    _outputs(log, mine, [(t, m) for t, m in messages.get("HIL_ACTUATOR_CONTROLS", []) if m.get_srcSystem() != sysid])
    _events(log, mine, messages)
    log.check_measurements()
    return log


#: The message types read (the others are kept as raw frames only, not decoded).
DECODED = (
    "ATTITUDE",
    "VFR_HUD",
    "NAV_CONTROLLER_OUTPUT",
    "ATTITUDE_TARGET",
    "SERVO_OUTPUT_RAW",
    "HEARTBEAT",
    "STATUSTEXT",
    "COMMAND_ACK",
    "COMMAND_LONG",
    "COMMAND_INT",
    "PARAM_VALUE",
    "HIL_ACTUATOR_CONTROLS",
)
_TIMESTAMP = struct.Struct(">Q")


def tlog_records(data: bytes) -> tuple[list[tuple[int, bytes]], int]:
    """The ``(microseconds, frame)`` records of a .tlog's bytes, and the number of bytes skipped to resynchronise."""
    records, skipped, i, n = [], 0, 0, len(data)
    while i + _TIMESTAMP.size + 2 <= n:
        frames, _ = split_frames(data[i + 8 : i + 8 + _frame_length(data, i + 8)])
        if len(frames) != 1:
            skipped += 1
            i += 1
            continue
        records.append((_TIMESTAMP.unpack_from(data, i)[0], frames[0]))
        i += 8 + len(frames[0])
    return records, skipped + max(0, n - i)


def _frame_length(data: bytes, j: int) -> int:
    if data[j] == STX_V2 and j + 3 <= len(data):
        return V2_OVERHEAD + data[j + 1] + (SIGNATURE_LEN if data[j + 2] & INCOMPAT_SIGNED else 0)
    if data[j] == STX_V1:
        return V1_OVERHEAD + data[j + 1]
    return 0


def _scan(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], list[tuple[int, bool, bytes]], tuple[int, int] | None]:
    """Split the file into records (``tlog_records``), decode the ``DECODED`` types with pymavlink (CRC checked)."""
    from pymavlink.dialects.v20 import ardupilotmega

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"cannot read {path}: {exc.strerror}") from exc
    records, _ = tlog_records(data)
    if not records:
        raise LogFormatError(f"{path}: no MAVLink frame in this file (is it a .tlog?)")
    wanted = {getattr(ardupilotmega, f"MAVLINK_MSG_ID_{name}") for name in DECODED}
    decoder = ardupilotmega.MAVLink(None)
    messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    vehicle: tuple[int, int] | None = None
    sources = []
    for t_us, frame in records:
        v2 = frame[0] == STX_V2
        sources.append(frame[5] if v2 else frame[3])
        if (int.from_bytes(frame[7:10], "little") if v2 else frame[5]) not in wanted:
            continue
        try:
            msg = decoder.decode(bytearray(frame))
        except ardupilotmega.MAVError:
            continue  # a damaged frame (CRC): skipped, its raw bytes kept
        kind = msg.get_type()
        if (
            vehicle is None
            and kind == "HEARTBEAT"
            and msg.type != MAV_TYPE_GCS
            and msg.autopilot != MAV_AUTOPILOT_INVALID
        ):
            vehicle = (msg.get_srcSystem(), msg.autopilot)
        messages[kind].append((t_us, msg))
    sysid = vehicle[0] if vehicle else None
    return messages, [(t, src == sysid, frame) for (t, frame), src in zip(records, sources, strict=True)], vehicle


def _columns(samples: list[tuple[int, Any]], fields: dict[str, Any]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    t = np.array([s[0] for s in samples], dtype=np.int64)
    columns = {name: np.array([get(m) for _, m in samples], dtype=float) for name, get in fields.items()}
    t, *values = ordered(t, *columns.values())
    return t, dict(zip(columns, values, strict=True))


def _telemetry(log: ForeignLog, mine: dict[str, list[tuple[int, Any]]]) -> None:
    if mine.get("ATTITUDE"):
        t, c = _columns(
            mine["ATTITUDE"],
            {
                "pitch_rad": lambda m: m.pitch,
                "roll_rad": lambda m: m.roll,
                "pitch_rate_rad_s": lambda m: m.pitchspeed,
                "boot": lambda m: m.time_boot_ms,
            },
        )
        log.telemetry.append(TelemetryGroup("ATTITUDE", t, c.pop("boot") * 1000.0, c))
    if mine.get("VFR_HUD"):
        t, c = _columns(
            mine["VFR_HUD"],
            {
                "airspeed_m_s": lambda m: m.airspeed,
                "groundspeed_m_s": lambda m: m.groundspeed,
                "altitude_m": lambda m: m.alt,
                "climb_m_s": lambda m: m.climb,
                "throttle_pct": lambda m: m.throttle,
            },
        )
        log.telemetry.append(TelemetryGroup("VFR_HUD", t, None, c))


def _targets(log: ForeignLog, mine: dict, everyone: dict, *, ardupilot: bool) -> None:
    nav = mine.get("NAV_CONTROLLER_OUTPUT", [])
    pitch = airspeed = None
    if nav:
        t, c = _columns(nav, {"pitch": lambda m: math.radians(m.nav_pitch), "error": lambda m: m.aspd_error})
        pitch = Series(t, c["pitch"], "NAV_CONTROLLER_OUTPUT.nav_pitch")
        measured = log.measurement("airspeed_m_s")
        if measured is not None:
            scale = 0.01 if ardupilot else 1.0
            unit = "cm/s (ArduPilot)" if ardupilot else "m/s"
            airspeed = Series(
                t, measured.at(t) + scale * c["error"], f"VFR_HUD.airspeed + NAV_CONTROLLER_OUTPUT.aspd_error [{unit}]"
            )
    elif mine.get("ATTITUDE_TARGET"):
        t, c = _columns(mine["ATTITUDE_TARGET"], {"pitch": lambda m: _pitch_of(m.q)})
        pitch = Series(t, c["pitch"], "ATTITUDE_TARGET.q")
    if airspeed is None:
        airspeed = _accepted_speed_changes(everyone, mine.get("COMMAND_ACK", []))
    log.add_target(
        "airspeed_m_s", airspeed, "no NAV_CONTROLLER_OUTPUT and no accepted MAV_CMD_DO_CHANGE_SPEED in the log"
    )
    log.add_target("pitch_rad", pitch, "no NAV_CONTROLLER_OUTPUT or ATTITUDE_TARGET from the vehicle in the log")


def _pitch_of(q: Any) -> float:
    w, x, y, z = (float(v) for v in q)
    return math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))


def _accepted_speed_changes(everyone: dict, acks: list[tuple[int, Any]]) -> Series | None:
    """Airspeed targets of DO_CHANGE_SPEED commands, each from the vehicle's ACCEPTED acknowledgement on."""
    asked = [
        (t, m)
        for kind in ("COMMAND_LONG", "COMMAND_INT")
        for t, m in everyone.get(kind, [])
        if m.command == MAV_CMD_DO_CHANGE_SPEED and int(m.param1) in (0, 1) and m.param2 > 0
    ]
    asked.sort(key=lambda s: s[0])
    times, values = [], []
    for t_ack, ack in acks:
        if ack.command != MAV_CMD_DO_CHANGE_SPEED or ack.result != MAV_RESULT_ACCEPTED:
            continue
        before = [m for t, m in asked if t <= t_ack]
        if before:
            times.append(t_ack)
            values.append(float(before[-1].param2))
    if not times:
        return None
    return Series(np.array(times, dtype=np.int64), np.array(values), "MAV_CMD_DO_CHANGE_SPEED acknowledged ACCEPTED")


def _outputs(log: ForeignLog, mine: dict, hil: list[tuple[int, Any]]) -> None:
    if hil:
        t, c = _columns(
            hil, {"e": lambda m: m.controls[HIL_INDEX_ELEVATOR], "t": lambda m: m.controls[HIL_INDEX_THROTTLE]}
        )
        log.add_output("elevator_norm", Series(t, c["e"], "HIL_ACTUATOR_CONTROLS.controls[1]"), "")
        log.add_output("throttle_norm", Series(t, c["t"], "HIL_ACTUATOR_CONTROLS.controls[3]"), "")
        return
    params = {m.param_id: float(m.param_value) for _, m in mine.get("PARAM_VALUE", [])}
    servo = mine.get("SERVO_OUTPUT_RAW", [])
    t = np.array([s[0] for s in servo], dtype=np.int64)
    pwm = {n: np.array([getattr(m, f"servo{n}_raw", 0) for _, m in servo], dtype=float) for n in range(1, 17)}
    servo_outputs(log, t, pwm, params, source="SERVO_OUTPUT_RAW.servo{n}_raw")


def _events(log: ForeignLog, mine: dict, everyone: dict) -> None:
    mode = None
    for t, m in mine.get("HEARTBEAT", []):
        if m.custom_mode != mode:
            mode = m.custom_mode
            log.events.append(Event(t, "mode", f"flight mode {mode} (HEARTBEAT.custom_mode, base_mode {m.base_mode})"))
    for t, m in mine.get("STATUSTEXT", []):
        log.events.append(Event(t, "statustext", f"severity {m.severity}: {m.text}"))
    for kind in ("COMMAND_LONG", "COMMAND_INT"):
        for t, m in everyone.get(kind, []):
            log.events.append(
                Event(
                    t,
                    "command",
                    f"{kind} command {m.command} from system {m.get_srcSystem()} "
                    f"to {m.target_system}: param1 {m.param1:g} param2 {m.param2:g}",
                )
            )
    for t, m in mine.get("COMMAND_ACK", []):
        log.events.append(Event(t, "command_ack", f"COMMAND_ACK command {m.command} result {m.result}"))
    log.events.sort(key=lambda e: e.t_us)
