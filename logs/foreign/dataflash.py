"""Read an ArduPilot DataFlash log (``.bin``) with pymavlink's ``DFReader``.

Times are ``TimeUS`` (microseconds since the autopilot booted); the wall
clock of the first sample is DFReader's (from GPS time when the log has it).
Read:

* ``ATT``: ``Pitch``, ``Roll`` (degrees); ``DesPitch`` is the pitch target;
* ``ARSP.Airspeed`` (else ``CTUN.As``): airspeed; ``GPS``: ground speed,
  altitude (MSL), climb (``-VZ``); ``CTUN.ThO``: throttle percent;
* ``TECS.spdem``: the airspeed demand (TECS runs in the speed/height modes:
  CRUISE, AUTO, FBWB...; in others the log holds no airspeed target);
* ``AETR``: ``Elev`` (-4500..4500, positive nose up: ``elevator_norm =
  -Elev/4500``), ``Thr`` (0..100 percent); without ``AETR``, ``RCOU`` with the
  log's ``PARM`` servo parameters (``logs.foreign.servo``);
* ``MODE`` and ``MSG`` as events.

Of a sensor logged once per instance (``ARSP``, ``GPS``: field ``I``) the
first instance (``I`` = 0) is read.

Not in a DataFlash log: raw MAVLink frames (nothing for ``/mavlink/in``,
and ``log export --tlog`` has nothing to write) and the pitch rate in
``ATT`` (it is not read from the IMU here).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from logs.errors import LogFormatError
from logs.foreign.series import Event, ForeignLog, Series, TelemetryGroup, ordered
from logs.foreign.servo import servo_outputs

#: Message type -> the fields read of it (besides ``TimeUS``); reading only these is twice as fast as ``to_dict``.
WANTED = {
    "ATT": ("Pitch", "Roll", "DesPitch"),
    "ARSP": ("I", "Airspeed"),
    "CTUN": ("As", "ThO"),
    "TECS": ("spdem",),
    "AETR": ("Elev", "Thr"),
    "RCOU": tuple(f"C{n}" for n in range(1, 15)),
    "GPS": ("I", "Spd", "Alt", "VZ"),
    "PARM": ("Name", "Value"),
    "MODE": ("Mode", "Rsn"),
    "MSG": ("Message",),
    "VER": ("FWS",),
}
AETR_FULL_SCALE = 4500.0


def read_dataflash(path: Path) -> ForeignLog:
    """The content of the DataFlash log at ``path`` (see module docstring)."""
    rows, wall_ns0 = _scan(path)
    if not rows.get("ATT"):
        raise LogFormatError(f"{path}: no ATT messages in this DataFlash log (is LOG_BITMASK logging attitude?)")
    version = next((str(m.get("FWS", "")) for m in rows.get("VER", [])), "")
    log = ForeignLog(
        format="dataflash",
        path=path,
        clock="DataFlash TimeUS: microseconds since the autopilot booted",
        vehicle=f"ArduPilot {version}".strip(),
        wall_ns0=wall_ns0,
    )
    _telemetry(log, rows)
    t, c = _columns(rows.get("TECS", []), {"spdem": "spdem"})
    log.add_target(
        "airspeed_m_s",
        Series(t, c["spdem"], "TECS.spdem") if len(t) else None,
        "no TECS messages: the flight was in no mode with a speed demand",
    )
    t, c = _columns(rows["ATT"], {"DesPitch": "DesPitch"})
    log.add_target("pitch_rad", Series(t, np.radians(c["DesPitch"]), "ATT.DesPitch"), "")
    _outputs(log, rows)
    for m in rows.get("MODE", []):
        log.events.append(Event(int(m["TimeUS"]), "mode", f"flight mode {m.get('Mode')} (MODE, reason {m.get('Rsn')})"))
    for m in rows.get("MSG", []):
        log.events.append(Event(int(m["TimeUS"]), "statustext", str(m.get("Message", ""))))
    log.events.sort(key=lambda e: e.t_us)
    log.check_measurements()
    return log


def _scan(path: Path) -> tuple[dict[str, list[dict[str, Any]]], int | None]:
    from pymavlink import DFReader

    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except OSError as exc:
        raise LogFormatError(f"cannot read {path}: {exc.strerror}") from exc
    except Exception as exc:
        raise LogFormatError(f"{path} is not a DataFlash log pymavlink can read: {exc}") from exc
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    first_wall = None
    while (msg := reader.recv_match(type=list(WANTED))) is not None:
        kind = msg.get_type()
        names = msg.fmt.columns
        row = {f: getattr(msg, f) for f in ("TimeUS", *WANTED[kind]) if f in names}
        if row.get("I", 0) == 0:  # the first instance of a sensor logged several times (ARSP, GPS)
            rows[kind].append(row)
        if first_wall is None and msg.get_type() == "ATT":
            # DFReader's wall clock (GPS time when known) at TimeUS 0
            first_wall = round(msg._timestamp * 1e9) - int(msg.TimeUS) * 1000 if msg._timestamp > 1e9 else None
    return rows, first_wall


def _columns(rows: list[dict[str, Any]], fields: dict[str, str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rows = [r for r in rows if all(f in r for f in fields.values())]
    t = np.array([r["TimeUS"] for r in rows], dtype=np.int64)
    t, *values = ordered(t, *(np.array([r[f] for r in rows], dtype=float) for f in fields.values()))
    return t, dict(zip(fields, values, strict=True))


def _telemetry(log: ForeignLog, rows: dict[str, list[dict[str, Any]]]) -> None:
    t, c = _columns(rows["ATT"], {"pitch": "Pitch", "roll": "Roll"})
    log.telemetry.append(
        TelemetryGroup(
            "ATT", t, t.astype(float), {"pitch_rad": np.radians(c["pitch"]), "roll_rad": np.radians(c["roll"])}
        )
    )
    t, c = _columns(rows.get("ARSP", []), {"airspeed_m_s": "Airspeed"})
    if not len(t):
        t, c = _columns(rows.get("CTUN", []), {"airspeed_m_s": "As"})
    if len(t):
        log.telemetry.append(TelemetryGroup("ARSP" if rows.get("ARSP") else "CTUN", t, t.astype(float), c))
    t, c = _columns(rows.get("CTUN", []), {"throttle_pct": "ThO"})
    if len(t):
        log.telemetry.append(TelemetryGroup("CTUN", t, t.astype(float), c))
    t, c = _columns(rows.get("GPS", []), {"groundspeed_m_s": "Spd", "altitude_m": "Alt", "vz": "VZ"})
    if len(t):
        c["climb_m_s"] = -c.pop("vz")
        log.telemetry.append(TelemetryGroup("GPS", t, t.astype(float), c))


def _outputs(log: ForeignLog, rows: dict[str, list[dict[str, Any]]]) -> None:
    t, c = _columns(rows.get("AETR", []), {"elev": "Elev", "thr": "Thr"})
    if len(t):
        log.add_output("elevator_norm", Series(t, -c["elev"] / AETR_FULL_SCALE, "-AETR.Elev/4500"), "")
        log.add_output("throttle_norm", Series(t, c["thr"] / 100.0, "AETR.Thr/100"), "")
        return
    params = {str(r["Name"]): float(r["Value"]) for r in rows.get("PARM", [])}
    servo = rows.get("RCOU", [])
    t = np.array([r["TimeUS"] for r in servo], dtype=np.int64)
    pwm = {n: np.array([r.get(f"C{n}", 0) for r in servo], dtype=float) for n in range(1, 15)}
    servo_outputs(log, t, pwm, params, source="RCOU.C{n}")
