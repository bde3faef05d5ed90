"""A foreign log as our run log: :func:`write_run_log`, and :func:`open_any` for the commands.

The run log of an imported log (channels of ``logs/channels.py``):

* ``/telemetry``: every sample of every source message, as the log has it
  (``message`` names it: ``ATTITUDE``, ``ATT``, ``vehicle_attitude``...),
  ``arrival_mono_ns`` = the sample's time on the log's clock;
* one *tick* per sample of the pitch measurement (from the first time both
  airspeed and pitch are known): ``/setpoint`` holds the log's targets
  (``null`` where the log has none: ``channels.IMPORTED_SETPOINT``), ``/controller_state`` the latest
  measurements (``error_model`` and ``x`` are empty: no controller of ours
  flew), ``/command`` the latest logged outputs (``elevator_norm``,
  ``throttle_norm``; ``elevator_rad`` is ``null``: the log does not give the
  surface angle; ``channels.IMPORTED_COMMAND``; ``engaged`` = an output was logged by then; ``output`` =
  ``imported``), all at the latest value at or before the tick;
* ``/events``: mode changes, text messages, commands;
* ``/mavlink/in``, ``/mavlink/out``: a ``.tlog``'s frames (vehicle's in, the others' out);
* ``run`` metadata: ``import_format``, ``import_source``, ``import_clock``,
  ``import_sources`` and ``import_missing`` (JSON: each value, where it came
  from or why it is missing). No ``/loop_timing``, no controller attachment.

Log times: the run clock is anchored at the wall-clock time of the log's
first tick when the log says it (``.tlog``: always; DataFlash: from GPS
time; ULog: from ``time_utc_usec``), else at its boot-relative time.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shlex
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from logs import channels
from logs.errors import LogError, LogFormatError
from logs.foreign import foreign_format
from logs.foreign.series import MEASUREMENTS, ForeignLog, Series
from logs.reader import Run, open_run

#: The setpoint, measurement and output fields of an imported tick, and their series name.
_SETPOINT_FIELDS = {"airspeed_m_s": "airspeed_m_s", "pitch_rad": "pitch_rad"}
_STATE_FIELDS = {"measured_airspeed_m_s": "airspeed_m_s", "measured_pitch_rad": "pitch_rad"}
OUTPUT_IMPORTED = "imported"


def read_foreign(path: str | Path) -> ForeignLog:
    """Read ``path`` with the reader of its format (by suffix: ``.tlog``, ``.bin``, ``.ulg``)."""
    path = Path(path)
    kind = foreign_format(path)
    if not path.is_file():
        raise LogError(f"no such log file: {path}")
    if kind == "tlog":
        from logs.foreign.tlog import read_tlog as reader
    elif kind == "dataflash":
        from logs.foreign.dataflash import read_dataflash as reader
    elif kind == "ulog":
        from logs.foreign.ulog import read_ulog as reader
    else:
        raise LogError(f"{path}: not a log format that can be imported (allowed suffixes: .tlog, .bin, .ulg)")
    return reader(path)


def _ticks(log: ForeignLog) -> np.ndarray:
    series = {name: log.measurement(name) for name in MEASUREMENTS}
    missing = [name for name, s in series.items() if s is None]
    if missing:
        raise LogFormatError(
            f"{log.path}: the log has no {' and no '.join(missing)} measurement; "
            f"a run log needs both (found: {', '.join(log.sources) or 'nothing'})"
        )
    start = max(s.t_us[0] for s in series.values())
    t = series["pitch_rad"].t_us
    return t[t >= start]


def _null(values: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in values]


def _tick_columns(log: ForeignLog, t: np.ndarray) -> dict[str, dict[str, list[Any]]]:
    """Per tick channel, field -> values at the ticks ``t`` (latest at or before)."""
    nan = np.full(len(t), np.nan)

    def at(series: Series | None) -> np.ndarray:
        return nan if series is None else series.at(t)

    setpoint = {f: _null(at(log.targets.get(name))) for f, name in _SETPOINT_FIELDS.items()}
    state = {f: _null(at(log.measurement(name))) for f, name in _STATE_FIELDS.items()}
    elevator, throttle = at(log.outputs.get("elevator_norm")), at(log.outputs.get("throttle_norm"))
    command = {
        "engaged": list(np.isfinite(elevator) | np.isfinite(throttle)),
        "elevator_norm": _null(elevator),
        "throttle_norm": _null(throttle),
        "elevator_rad": [None] * len(t),
    }
    return {channels.SETPOINT.topic: setpoint, channels.CONTROLLER_STATE.topic: state, channels.COMMAND.topic: command}


def _metadata(log: ForeignLog, command_line: str | None) -> dict[str, str]:
    digest = hashlib.sha256(log.path.read_bytes()).hexdigest()
    return {
        "import_format": log.format,
        "import_source": log.path.name,
        "import_source_sha256": digest,
        "import_clock": log.clock
        + ("" if log.wall_ns0 is not None else "; wall clock unknown: log times are boot times"),
        "import_sources": json.dumps(log.sources, sort_keys=True),
        "import_missing": json.dumps(log.missing, sort_keys=True),
        "command_line": command_line if command_line is not None else shlex.join(sys.argv),
    }


def write_run_log(log: ForeignLog, out: str | Path, *, command_line: str | None = None) -> Path:
    """Write ``log`` as a new run log at ``out`` (never overwritten); returns its path."""
    from logs.recorder import McapRecorder

    t = _ticks(log)
    records = _records(log, t)
    wall0 = log.wall_ns0 if log.wall_ns0 is not None else 0
    t0_ns = int(t[0]) * 1000
    recorder = McapRecorder.create(
        Path(out),
        aircraft_name=log.vehicle or log.format,
        metadata=_metadata(log, command_line),
        queue_size=len(records) + 16,
        fsync=False,
        run_clock=(wall0 + t0_ns, t0_ns),
        channels=channels.IMPORTED_CHANNELS,
    )
    with recorder:
        for topic, mono_ns, payload in records:
            if isinstance(payload, bytes):
                recorder.record_raw(topic, mono_ns, payload)
            else:
                recorder.record(topic, mono_ns, payload)
        recorder.set_run_end(imported_ticks=len(t))
    if recorder.dropped or recorder.failed:
        raise LogError(f"writing {recorder.path}: {recorder.dropped} records dropped, {recorder.failed} failed")
    return recorder.path


def _records(log: ForeignLog, t: np.ndarray) -> list[tuple[str, int, Any]]:
    """Every record of the run log, ``(topic, time on the log's clock in ns, payload or raw bytes)``, in time order."""
    out: list[tuple[str, int, Any]] = []
    flight = (t - t[0]) / 1e6
    for topic, columns in _tick_columns(log, t).items():
        extra = {"output": OUTPUT_IMPORTED} if topic == channels.COMMAND.topic else {}
        extra.update({"error_model": [], "x": []} if topic == channels.CONTROLLER_STATE.topic else {})
        names = list(columns)
        for k, (t_us, f) in enumerate(zip(t.tolist(), flight.tolist(), strict=True)):
            payload = {"tick": k, "tick_mono_ns": t_us * 1000, "flight_time_s": f, **extra}
            payload.update({name: columns[name][k] for name in names})
            out.append((topic, t_us * 1000, payload))
    for group in log.telemetry:
        names = list(group.columns)
        vt = group.vehicle_time_us
        for k, t_us in enumerate(group.t_us.tolist()):
            payload = {
                "arrival_mono_ns": t_us * 1000,
                "message": group.message,
                "vehicle_time_us": None if vt is None else float(vt[k]),
                "accepted": True,
                "reject_reason": None,
            }
            payload.update({name: _null(group.columns[name][k : k + 1])[0] for name in names})
            out.append((channels.TELEMETRY.topic, t_us * 1000, payload))
    wall0 = log.wall_ns0 or 0
    for e in log.events:
        wall = wall0 + e.t_us * 1000
        out.append(
            (
                channels.EVENTS.topic,
                e.t_us * 1000,
                {
                    "timestamp": {"sec": wall // 1_000_000_000, "nsec": wall % 1_000_000_000},
                    "level": channels.LEVEL_INFO,
                    "message": e.message,
                    "name": e.name,
                    "file": log.path.name,
                    "line": 0,
                },
            )
        )
    for t_us, from_vehicle, frame in log.raw:
        out.append((channels.MAVLINK_IN.topic if from_vehicle else channels.MAVLINK_OUT.topic, t_us * 1000, frame))
    out.sort(key=lambda r: r[1])
    return out


@contextlib.contextmanager
def open_any(path: str | Path) -> Iterator[Run]:
    """Open a run log, or import a foreign log (``.tlog``, ``.bin``, ``.ulg``) into a temporary one and open that."""
    if foreign_format(path) is None:
        yield open_run(path)
        return
    log = read_foreign(path)
    with tempfile.TemporaryDirectory(prefix="autopilot-import-") as tmp:
        yield open_run(write_run_log(log, Path(tmp) / f"{Path(path).name}.mcap"))
