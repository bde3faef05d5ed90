"""Run records to a Rerun recording: the one path used live and from the log.

:class:`RerunConverter` takes the records the loop hands its recorder
(``topic, mono_ns, payload`` with topics and fields of ``logs/channels.py``),
in the order they were recorded, and sends them to a ``rr.RecordingStream``
column-wise in batches (``send_columns``), on the entity paths of
``logs/rerun_layout.py``. The live sink (``logs/rerun_live.py``) feeds it from
its background thread; ``logs/rerun_log.py`` feeds it from an MCAP run log.

Flight time. Tick records (``/setpoint``, ``/command``, ``/controller_state``,
``/loop_timing``) carry ``flight_time_s`` and are drawn at it. Records without
it are placed by a monotonic time ``m`` (``arrival_mono_ns`` of
``/telemetry`` and ``/sim/true_state``; the instant an ``/events`` record or
a ``/mavlink/in`` frame was recorded) relative to the latest tick ``k`` that took its snapshot
at or before ``m``:

.. math:: t = t_k + (m - m_k) \\cdot 10^{-9}

(``t_k = flight_time_s``, ``m_k = tick_mono_ns``); before the first tick the
first tick is the reference, so pre-engage records get negative times. Such a
record waits until a later tick (or the end) shows which tick is its
reference, so the result does not depend on how records were interleaved.

3D pose (frame of ``logs/rerun_layout.py``). From accepted ``/telemetry``:
the latest ``pitch_rad`` and ``altitude_m``, and the distance flown
integrated from the latest ``groundspeed_m_s`` (else ``airspeed_m_s``) over
the vehicle's clock (``vehicle_time_us``, else arrival), rectangle rule
holding the previous speed. A pose is drawn for each message that updates
pitch or altitude, once both are known.

Design prediction. With a ``predictor``, the setpoints flown are run through
the design's sampled closed loop when the run ends (:meth:`finish`) and drawn
as the predicted airspeed and pitch.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import rerun as rr

from logs import channels
from logs import rerun_layout as lay
from logs.errors import LogError
from logs.rerun_design import OutputLimits, Predictor
from logs.rerun_flight import CHANNELS as _TRACKED
from logs.rerun_flight import FlightTrack, SetpointChange

#: foxglove.LogLevel -> Rerun text-log level.
_LEVELS = {
    channels.LEVEL_DEBUG: "DEBUG",
    channels.LEVEL_INFO: "INFO",
    channels.LEVEL_WARNING: "WARN",
    channels.LEVEL_ERROR: "ERROR",
    channels.LEVEL_FATAL: "CRITICAL",
}
#: Records drawn at their own ``flight_time_s``.
TICK_TOPICS = frozenset(
    {channels.SETPOINT.topic, channels.COMMAND.topic, channels.CONTROLLER_STATE.topic, channels.LOOP_TIMING.topic}
)
#: Records placed by a monotonic time relative to the latest tick (module docstring).
MONO_TOPICS = frozenset({channels.TELEMETRY.topic, channels.SIM_TRUE_STATE.topic, channels.EVENTS.topic})
#: Raw reads from the vehicle: only their ``SERVO_OUTPUT_RAW`` frames are drawn.
RAW_IN = channels.MAVLINK_IN.topic
_SERVO = "servo"  # pending kind of a SERVO_OUTPUT_RAW frame

#: MAVLink ``SERVO_OUTPUT_RAW`` message id, and the frame start bytes of MAVLink 2 and 1.
SERVO_OUTPUT_RAW_ID = 36
_MAVLINK2_STX, _MAVLINK1_STX = 0xFD, 0xFE
#: PWM of a centred / full-travel servo: ``pwm = 1500 + 500 norm``.
_PWM_CENTRE_US, _PWM_HALF_TRAVEL_US = 1500.0, 500.0


def servo_output_raw_frame(data: bytes) -> bytes | None:
    """The first frame of a raw read whose header says ``SERVO_OUTPUT_RAW``, or ``None``.

    A read may hold several frames (the simulator packs a lockstep frame's
    messages into one datagram); they are walked by their header lengths, and
    the walk stops at bytes that do not start a frame. The CRC is checked when
    the frame is decoded.
    """
    i, n = 0, len(data)
    while n - i >= 10:
        if data[i] == _MAVLINK2_STX:
            total = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
            if data[i + 7] == SERVO_OUTPUT_RAW_ID and data[i + 8] == 0 and data[i + 9] == 0:
                return bytes(data[i:i + total])
        elif data[i] == _MAVLINK1_STX:
            total = 8 + data[i + 1]
            if data[i + 5] == SERVO_OUTPUT_RAW_ID:
                return bytes(data[i:i + total])
        else:
            return None
        i += total
    return None



class RerunConverter:
    """Turns run records into batched Rerun columns.

    Call :meth:`begin` once, :meth:`add` per record, :meth:`send` whenever a
    batch should go out, and :meth:`finish` at the end. Not thread-safe: one
    thread owns it (the live sink's background thread, or the converter's caller).

    Parameters
    ----------
    limits:
        Actuator limits drawn beside the commands, or ``None`` to draw none.
    predictor:
        Design prediction from the flown setpoints (see :data:`Predictor`), or
        ``None`` to draw none.
    anchor_window:
        How many recent ticks are kept to place records without flight time;
        a record older than all of them is placed relative to the oldest kept.
    """

    def __init__(
        self,
        *,
        limits: OutputLimits | None = None,
        predictor: Predictor | None = None,
        anchor_window: int = 1024,
    ) -> None:
        if anchor_window < 2:
            raise LogError(f"anchor_window must be at least 2 ticks, got {anchor_window}")
        self._limits = limits
        self._predictor = predictor
        self._anchor_window = anchor_window
        self._scalars: dict[str, tuple[list[float], list[float]]] = {}
        #: entity -> (flight times, texts, levels) of text-log rows not sent yet.
        self._texts: dict[str, tuple[list[float], list[str], list[str]]] = {
            lay.EVENTS: ([], [], []),
            lay.SETPOINT_EVENTS: ([], [], []),
        }
        self._pose_t: list[float] = []
        self._pose_xyz: list[tuple[float, float, float]] = []
        self._pose_pitch: list[float] = []
        self._anchor_mono: list[int] = []
        self._anchor_ft: list[float] = []
        self._last_tick = -1
        self._pending: list[tuple[int, str, Any]] = []
        self._cmd_t_min = math.inf
        self._cmd_t_max = -math.inf
        self._setpoints: tuple[list[float], list[float], list[float]] = ([], [], [])
        self._pitch_rad: float | None = None
        self._altitude_m: float | None = None
        self._distance_m = 0.0
        self._speed_m_s: float | None = None
        self._speed_time_s: float | None = None
        self._mavlink: Any = None
        self._track = FlightTrack()
        #: Waiting records found off their schema when placed (skipped).
        self.unplaceable = 0

    # -- input ---------------------------------------------------------------

    def add(self, topic: str, mono_ns: int, payload: Mapping[str, Any] | bytes) -> None:
        """Take one record; raises ``KeyError``/``TypeError``/``ValueError`` for a payload off its schema.

        A record placed later (telemetry, simulator state, events) is checked
        when placed; one off its schema is then skipped and counted in
        :attr:`unplaceable`.

        ``payload`` is the raw read for ``/mavlink/in``: only its ``SERVO_OUTPUT_RAW``
        frame is kept (the elevator the vehicle reports), placed at arrival ``mono_ns``.
        """
        if topic == RAW_IN:
            frame = servo_output_raw_frame(payload) if self._limits is not None else None
            if frame is not None:
                self._pending.append((int(mono_ns), _SERVO, frame))
        elif topic in TICK_TOPICS:
            self._add_tick_record(topic, payload)
        elif topic == channels.EVENTS.topic:
            self._pending.append((int(mono_ns), topic, payload))
        elif topic in MONO_TOPICS:
            self._pending.append((int(payload["arrival_mono_ns"]), topic, payload))

    def _add_tick_record(self, topic: str, p: Mapping[str, Any]) -> None:
        tick = int(p["tick"])
        t = float(p["flight_time_s"])
        if tick > self._last_tick:
            self._last_tick = tick
            mono = int(p["tick_mono_ns"])
            self._anchor_mono.append(mono)
            self._anchor_ft.append(t)
            if len(self._anchor_mono) > 2 * self._anchor_window:
                del self._anchor_mono[: self._anchor_window]
                del self._anchor_ft[: self._anchor_window]
            self._resolve_pending(before_mono_ns=mono)
        if topic == channels.SETPOINT.topic:
            self._scalar(lay.AIRSPEED_SETPOINT, t, p["airspeed_m_s"])
            self._scalar(lay.PITCH_SETPOINT, t, p["pitch_rad"])
            for change in self._track.setpoint(tick, t, float(p["airspeed_m_s"]), float(p["pitch_rad"])):
                self._add_change(change)
            if self._predictor is not None:
                self._setpoints[0].append(t)
                self._setpoints[1].append(float(p["airspeed_m_s"]))
                self._setpoints[2].append(float(p["pitch_rad"]))
        elif topic == channels.COMMAND.topic:
            self._add_command(t, p)
        elif topic == channels.CONTROLLER_STATE.topic:
            airspeed, pitch = p.get("measured_airspeed_m_s"), p.get("measured_pitch_rad")
            self._scalar(lay.AIRSPEED_MEASURED, t, airspeed)
            self._scalar(lay.PITCH_MEASURED, t, pitch)
            error_airspeed, error_pitch = self._track.measured(tick, t, airspeed, pitch)
            self._scalar(lay.AIRSPEED_ERROR_SETPOINT, t, error_airspeed)
            self._scalar(lay.PITCH_ERROR_SETPOINT, t, error_pitch)
        else:
            self._track.timing(p["lateness_us"], p.get("telemetry_to_command_us"))
            self._scalar(lay.TIMING_LATENESS, t, p["lateness_us"])
            self._scalar(lay.TIMING_COMPUTE, t, p["compute_us"])
            self._scalar(lay.TIMING_TELEMETRY_TO_COMMAND, t, p.get("telemetry_to_command_us"))
            self._scalar(lay.TIMING_OVERRUNS, t, p["overruns"])

    def _add_command(self, t: float, p: Mapping[str, Any]) -> None:
        elevator, throttle = p["elevator_rad"], p["throttle_norm"]
        self._scalar(lay.ELEVATOR_COMMANDED, t, elevator)
        self._scalar(lay.THROTTLE_COMMANDED, t, throttle)
        self._scalar(lay.ELEVATOR_REQUESTED, t, p.get("elevator_unlimited_rad"))
        self._scalar(lay.THROTTLE_REQUESTED, t, p.get("throttle_unlimited_norm"))
        if p.get("elevator_saturated"):
            self._scalar(lay.ELEVATOR_SATURATED, t, elevator)
        if p.get("throttle_saturated"):
            self._scalar(lay.THROTTLE_SATURATED, t, throttle)
        self._cmd_t_min = min(self._cmd_t_min, t)
        self._cmd_t_max = max(self._cmd_t_max, t)

    def _resolve_pending(self, *, before_mono_ns: int | None) -> None:
        """Place the waiting records whose reference tick is now known, in arrival order."""
        if not self._pending or not self._anchor_mono:
            return
        keep: list[tuple[int, str, Any]] = []
        for item in self._pending:
            mono = item[0]
            if before_mono_ns is not None and mono >= before_mono_ns:
                keep.append(item)
                continue
            k = max(bisect.bisect_right(self._anchor_mono, mono) - 1, 0)
            t = self._anchor_ft[k] + (mono - self._anchor_mono[k]) * 1e-9
            try:
                self._add_placed(item[1], t, item[2])
            except (KeyError, TypeError, ValueError, AttributeError):
                self.unplaceable += 1  # off its schema: skipped, never retried
        self._pending = keep

    def _add_placed(self, topic: str, t: float, p: Mapping[str, Any]) -> None:
        if topic == channels.TELEMETRY.topic:
            if p.get("accepted", True):
                self._add_telemetry(t, p)
        elif topic == _SERVO:
            self._add_servo(t, p)
        elif topic == channels.SIM_TRUE_STATE.topic:
            self._scalar(lay.AIRSPEED_TRUE, t, p["airspeed_m_s"])
            self._scalar(lay.PITCH_TRUE, t, p["pitch_rad"])
            self._scalar(lay.SIM_PITCH_RATE, t, p.get("pitch_rate_rad_s"))
            self._scalar(lay.SIM_ALTITUDE, t, p.get("altitude_m"))
        else:
            name, message = p.get("name", ""), p.get("message", "")
            self._event(t, f"[{name}] {message}" if name else str(message), int(p.get("level", channels.LEVEL_INFO)))
            measured = self._track.last_measured()
            if name == "disturbance" and measured is not None:
                self._track.disturbances_s.append(t)
                self._scalar(lay.AIRSPEED_MARKS, t, measured[0])
                self._scalar(lay.PITCH_MARKS, t, measured[1])

    def _event(self, t: float, text: str, level: int, *, entity: str = lay.EVENTS) -> None:
        times, texts, levels = self._texts[entity]
        times.append(t)
        texts.append(text)
        levels.append(_LEVELS.get(level, "INFO"))

    def _add_change(self, change: SetpointChange) -> None:
        """A setpoint change: an event at its start and a marker at the new setpoint."""
        self._event(change.t_s, change.text(), channels.LEVEL_INFO, entity=lay.SETPOINT_EVENTS)
        self._scalar(lay.AIRSPEED_MARKS if _TRACKED[change.channel][2] == lay.AIRSPEED else lay.PITCH_MARKS,
                     change.t_s, change.r1)

    def _add_servo(self, t: float, frame: bytes) -> None:
        """Elevator from ``servo2_raw``: ``norm = (pwm - 1500) / 500`` over ``[min, max]`` (docs/CONTRACTS.md).

        A frame that does not decode (bad CRC) or is not of port 0 is skipped;
        so is servo2 at 0 or 65535 (not used).
        """
        if self._mavlink is None:
            from pymavlink.dialects.v20 import common as mavlink

            self._mavlink = mavlink.MAVLink(None)
            self._mavlink.robust_parsing = True
        try:
            message = self._mavlink.decode(bytearray(frame))
        except Exception:  # noqa: BLE001 - pymavlink raises its own and struct errors for damaged frames
            return
        pwm = int(message.servo2_raw)
        if message.port != 0 or pwm in (0, 0xFFFF) or self._limits is None:
            return
        norm = (pwm - _PWM_CENTRE_US) / _PWM_HALF_TRAVEL_US
        low, high = self._limits.elevator_min_rad, self._limits.elevator_max_rad
        self._scalar(lay.ELEVATOR_ACTUAL, t, low + 0.5 * (norm + 1.0) * (high - low))

    def _add_telemetry(self, t: float, p: Mapping[str, Any]) -> None:
        throttle_pct = p.get("throttle_pct")
        if throttle_pct is not None:
            self._scalar(lay.THROTTLE_ACTUAL, t, float(throttle_pct) / 100.0)
        speed = p.get("groundspeed_m_s")
        if speed is None:
            speed = p.get("airspeed_m_s")
        if speed is not None:
            vehicle_us = p.get("vehicle_time_us")
            now_s = float(vehicle_us) * 1e-6 if vehicle_us is not None else float(p["arrival_mono_ns"]) * 1e-9
            if self._speed_m_s is not None and self._speed_time_s is not None and now_s > self._speed_time_s:
                self._distance_m += self._speed_m_s * (now_s - self._speed_time_s)
            self._speed_m_s, self._speed_time_s = float(speed), now_s
        pitch, altitude = p.get("pitch_rad"), p.get("altitude_m")
        if pitch is not None:
            self._pitch_rad = float(pitch)
        if altitude is not None:
            self._altitude_m = float(altitude)
        if (pitch is not None or altitude is not None) and self._pitch_rad is not None and self._altitude_m is not None:
            self._pose_t.append(t)
            self._pose_xyz.append((self._distance_m, 0.0, self._altitude_m))
            self._pose_pitch.append(self._pitch_rad)

    def _scalar(self, path: str, t: float, value: Any) -> None:
        if value is None:
            return
        column = self._scalars.get(path)
        if column is None:
            column = self._scalars[path] = ([], [])
        column[0].append(t)
        column[1].append(float(value))

    # -- output --------------------------------------------------------------

    def begin(self, recording: rr.RecordingStream) -> None:
        """Log the static parts: series names and colours, the 3D frame and body."""
        for path, style in lay.SERIES.items():
            recording.log(path, rr.SeriesLines(names=style.name, colors=style.color, widths=style.width), static=True)
        for path, style in lay.MARKERS.items():
            marker = "cross" if path in (lay.ELEVATOR_SATURATED, lay.THROTTLE_SATURATED) else "diamond"
            recording.log(
                path,
                rr.SeriesPoints(names=style.name, colors=style.color, markers=marker, marker_sizes=style.width),
                static=True,
            )
        recording.log(lay.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        recording.log(
            lay.AIRCRAFT,
            rr.Boxes3D(half_sizes=[lay.AIRCRAFT_HALF_SIZES_M], colors=[(31, 119, 180, 255)], fill_mode="solid"),
            static=True,
        )

    def send(self, recording: rr.RecordingStream, *, pause: Callable[[], object] | None = None) -> int:
        """Send everything placed so far as columns; returns the number of rows sent.

        ``pause`` (default none) is called after each ``send_columns``, e.g. to
        let other threads run.
        """
        if self._limits is not None and self._cmd_t_min <= self._cmd_t_max:
            span = (self._cmd_t_min, self._cmd_t_max)
            for path, value in (
                (lay.ELEVATOR_MIN, self._limits.elevator_min_rad),
                (lay.ELEVATOR_MAX, self._limits.elevator_max_rad),
                (lay.THROTTLE_MIN, self._limits.throttle_min_norm),
                (lay.THROTTLE_MAX, self._limits.throttle_max_norm),
            ):
                for t in span:
                    self._scalar(path, t, value)
            if self._track.period_s is not None:
                for t in span:
                    self._scalar(lay.TIMING_DEADLINE, t, self._track.period_s * 1e6)
        self._cmd_t_min, self._cmd_t_max = math.inf, -math.inf
        rows = 0
        for path, (times, values) in self._scalars.items():
            if times:
                column = np.asarray(values, dtype=np.float64)
                self._track.extend(path, column)
                recording.send_columns(
                    path, indexes=[_time_column(times)], columns=rr.Scalars.columns(scalars=column)
                )
                rows += len(times)
                times.clear()
                values.clear()
                if pause is not None:
                    pause()
        for entity, (times, texts, levels) in self._texts.items():
            if times:
                recording.send_columns(
                    entity, indexes=[_time_column(times)], columns=rr.TextLog.columns(text=texts, level=levels)
                )
                rows += len(times)
                self._texts[entity] = ([], [], [])
        if self._pose_t:
            xyz = np.asarray(self._pose_xyz, dtype=np.float64)
            half = 0.5 * np.asarray(self._pose_pitch, dtype=np.float64)
            # Nose up about -y (x towards +z): quaternion (x, y, z, w) = (0, -sin(θ/2), 0, cos(θ/2)).
            quaternion = np.column_stack([np.zeros_like(half), -np.sin(half), np.zeros_like(half), np.cos(half)])
            index = [_time_column(self._pose_t)]
            recording.send_columns(
                lay.AIRCRAFT, indexes=index, columns=rr.Transform3D.columns(translation=xyz, quaternion=quaternion)
            )
            recording.send_columns(lay.PATH, indexes=index, columns=rr.Points3D.columns(positions=xyz))
            rows += len(self._pose_t)
            self._pose_t, self._pose_xyz, self._pose_pitch = [], [], []
        return rows

    def finish(self, recording: rr.RecordingStream) -> int:
        """Place every waiting record, close open setpoint changes, add the design prediction,
        the tracking error against it and the step metrics; send; returns rows sent."""
        self._resolve_pending(before_mono_ns=None)
        for change in self._track.end():
            self._add_change(change)
        times, airspeed, pitch = self._setpoints
        predicted = None
        rows = 0
        if self._predictor is not None and times:
            t = np.asarray(times)
            outputs = self._predictor(t, np.asarray(airspeed), np.asarray(pitch))
            predicted = tuple(np.asarray(v, dtype=np.float64) for v in outputs)
            error_t, errors = self._track.flown_minus_predicted(predicted)
            for path, at, values in (
                (lay.AIRSPEED_PREDICTED, t, predicted[0]),
                (lay.PITCH_PREDICTED, t, predicted[1]),
                (lay.AIRSPEED_ERROR_PREDICTED, error_t, errors[0]),
                (lay.PITCH_ERROR_PREDICTED, error_t, errors[1]),
            ):
                self._track.extend(path, values)
                recording.send_columns(path, indexes=[_time_column(at)], columns=rr.Scalars.columns(scalars=values))
                rows += len(values)
        if self._last_tick >= 0:
            summary = self._track.summary_markdown(predicted)  # type: ignore[arg-type]
            recording.log(lay.SUMMARY, rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)
        return rows + self.send(recording)

    def finished_flight(self) -> lay.FinishedFlight:
        """The scales and notes the layout of the finished flight opens on (after :meth:`finish`)."""
        return self._track.finished(self._limits)

    def send_layout(self, recording: rr.RecordingStream) -> None:
        """Send the finished flight's layout (whole flight, scaled panels) as the default and active one."""
        blueprint = lay.default_blueprint(finished=self.finished_flight())
        recording.send_blueprint(blueprint, make_active=True, make_default=True)


def _time_column(times_s: Iterable[float] | np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(lay.TIMELINE, duration=np.asarray(times_s, dtype=np.float64))
