"""Read a PX4 ULog (``.ulg``) with ``pyulog``.

Times are the log's ``timestamp`` (microseconds since boot); the wall clock
comes from ``vehicle_gps_position``/``sensor_gps`` ``time_utc_usec`` when the
log has it. Read (the first instance, ``multi_id`` 0, of each topic):

* ``vehicle_attitude.q``: pitch and roll; ``vehicle_angular_velocity.xyz[1]``:
  pitch rate; ``airspeed_validated``: ``calibrated_airspeed_m_s`` (else
  ``indicated_airspeed_m_s``); ``vehicle_local_position``: ground speed and
  climb (``-vz``); ``vehicle_global_position.alt``: altitude;
* targets: ``tecs_status`` (``equivalent_airspeed_sp``, else
  ``true_airspeed_sp``, else ``airspeed_sp`` of older PX4);
  ``vehicle_attitude_setpoint.q_d``: pitch target;
* outputs: ``vehicle_torque_setpoint.xyz[1]`` (PX4 1.14 on: positive nose up,
  so ``elevator_norm = -xyz[1]``) and ``vehicle_thrust_setpoint.xyz[0]``;
  else ``actuator_controls_0`` ``control[1]``/``control[3]`` (older PX4);
* events: the logged text messages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from logs.errors import LogFormatError
from logs.foreign.series import Event, ForeignLog, Series, TelemetryGroup, ordered

TOPICS = (
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "airspeed_validated",
    "vehicle_local_position",
    "vehicle_global_position",
    "tecs_status",
    "vehicle_attitude_setpoint",
    "vehicle_torque_setpoint",
    "vehicle_thrust_setpoint",
    "actuator_controls_0",
    "vehicle_gps_position",
    "sensor_gps",
)


def read_ulog(path: Path) -> ForeignLog:
    """The content of the ULog at ``path`` (see module docstring)."""
    from pyulog import ULog

    try:
        ulog = ULog(str(path), list(TOPICS))
    except OSError as exc:
        raise LogFormatError(f"cannot read {path}: {exc.strerror}") from exc
    except Exception as exc:
        raise LogFormatError(f"{path} is not a ULog pyulog can read: {exc}") from exc
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "vehicle_attitude" not in topics:
        raise LogFormatError(f"{path}: no vehicle_attitude topic in this ULog")
    info = ulog.msg_info_dict
    log = ForeignLog(
        format="ulog",
        path=path,
        clock="ULog timestamp: microseconds since the autopilot booted",
        vehicle=f"{info.get('sys_name', 'PX4')} {info.get('ver_sw', '')}".strip(),
        wall_ns0=_wall(topics),
    )
    _telemetry(log, topics)
    _targets(log, topics)
    _outputs(log, topics)
    for m in ulog.logged_messages:
        log.events.append(Event(int(m.timestamp), "statustext", f"{m.log_level_str()}: {m.message}"))
    log.events.sort(key=lambda e: e.t_us)
    log.check_measurements()
    return log


def _wall(topics: dict[str, dict[str, np.ndarray]]) -> int | None:
    for name in ("vehicle_gps_position", "sensor_gps"):
        d = topics.get(name)
        if d is not None and "time_utc_usec" in d:
            ok = np.flatnonzero(d["time_utc_usec"] > 0)
            if len(ok):
                i = ok[0]
                return int(d["time_utc_usec"][i] - d["timestamp"][i]) * 1000  # at boot (timestamp 0)
    return None


def _pitch_roll(d: dict[str, np.ndarray], key: str) -> tuple[np.ndarray, np.ndarray]:
    w, x, y, z = (d[f"{key}[{i}]"].astype(float) for i in range(4))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    return pitch, roll


def _group(log: ForeignLog, name: str, d: dict[str, np.ndarray] | None, columns: dict[str, Any]) -> None:
    if d is None:
        return
    t, *values = ordered(d["timestamp"], *columns.values())
    log.telemetry.append(TelemetryGroup(name, t, t.astype(float), dict(zip(columns, values, strict=True))))


def _telemetry(log: ForeignLog, topics: dict[str, dict[str, np.ndarray]]) -> None:
    att = topics["vehicle_attitude"]
    pitch, roll = _pitch_roll(att, "q")
    _group(log, "vehicle_attitude", att, {"pitch_rad": pitch, "roll_rad": roll})
    rates = topics.get("vehicle_angular_velocity")
    if rates is not None:
        _group(log, "vehicle_angular_velocity", rates, {"pitch_rate_rad_s": rates["xyz[1]"]})
    air = topics.get("airspeed_validated")
    if air is not None:
        key = "calibrated_airspeed_m_s" if "calibrated_airspeed_m_s" in air else "indicated_airspeed_m_s"
        _group(log, "airspeed_validated", air, {"airspeed_m_s": air[key]})
    pos = topics.get("vehicle_local_position")
    if pos is not None and {"vx", "vy", "vz"} <= set(pos):
        _group(
            log,
            "vehicle_local_position",
            pos,
            {"groundspeed_m_s": np.hypot(pos["vx"], pos["vy"]), "climb_m_s": -pos["vz"]},
        )
    glob = topics.get("vehicle_global_position")
    if glob is not None and "alt" in glob:
        _group(log, "vehicle_global_position", glob, {"altitude_m": glob["alt"]})


def _series(d: dict[str, np.ndarray] | None, key: str, source: str, scale: float = 1.0) -> Series | None:
    if d is None or key not in d:
        return None
    t, v = ordered(d["timestamp"], d[key])
    return Series(t, scale * v, source)


def _targets(log: ForeignLog, topics: dict[str, dict[str, np.ndarray]]) -> None:
    tecs = topics.get("tecs_status")
    speed = None
    for key in ("equivalent_airspeed_sp", "true_airspeed_sp", "airspeed_sp"):
        speed = speed or _series(tecs, key, f"tecs_status.{key}")
    log.add_target("airspeed_m_s", speed, "no tecs_status airspeed setpoint in the log (TECS not running)")
    sp = topics.get("vehicle_attitude_setpoint")
    pitch = None
    if sp is not None and "q_d[0]" in sp:
        t, v = ordered(sp["timestamp"], _pitch_roll(sp, "q_d")[0])
        pitch = Series(t, v, "vehicle_attitude_setpoint.q_d")
    log.add_target("pitch_rad", pitch, "no vehicle_attitude_setpoint in the log")


def _outputs(log: ForeignLog, topics: dict[str, dict[str, np.ndarray]]) -> None:
    torque, thrust = topics.get("vehicle_torque_setpoint"), topics.get("vehicle_thrust_setpoint")
    if torque is not None or thrust is not None:
        log.add_output(
            "elevator_norm",
            _series(torque, "xyz[1]", "-vehicle_torque_setpoint.xyz[1]", -1.0),
            "no vehicle_torque_setpoint in the log",
        )
        log.add_output(
            "throttle_norm",
            _series(thrust, "xyz[0]", "vehicle_thrust_setpoint.xyz[0]"),
            "no vehicle_thrust_setpoint in the log",
        )
        return
    controls = topics.get("actuator_controls_0")
    log.add_output(
        "elevator_norm",
        _series(controls, "control[1]", "-actuator_controls_0.control[1]", -1.0),
        "no vehicle_torque_setpoint or actuator_controls_0 in the log",
    )
    log.add_output(
        "throttle_norm",
        _series(controls, "control[3]", "actuator_controls_0.control[3]"),
        "no vehicle_thrust_setpoint or actuator_controls_0 in the log",
    )
