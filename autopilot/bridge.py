"""The loop's pure core: packets in, one tick's commands and records out.

:class:`Bridge` holds everything the autopilot decides and nothing it does:
no socket, no clock, no randomness, no thread. The real-time and lockstep
runners (:mod:`autopilot.runner`) read the link, stamp each packet with its
monotonic arrival time, hand it to :meth:`Bridge.on_packet`, take the tick's
snapshot instant and call :meth:`Bridge.tick`, then send the packets it
returns and hand its records to the recorder. Replay (``autopilot replay``)
builds the same ``Bridge`` from the controller, scenario and config attached
to a run log, feeds the logged ``/mavlink/in`` packets whose arrival is
``<= tick_mono_ns`` before each logged tick, calls ``tick`` with the logged
``tick_mono_ns`` and ``flight_time_s``, and gets bit-identical commands
(docs/CONTRACTS.md, "Replay rule").

Per tick, in order: heartbeat (every ``heartbeat_interval_s`` on the tick
clock), SET_MESSAGE_INTERVAL requests for the measurements (on the first tick
after the vehicle's heartbeat, repeated each second up to three times until
acknowledged, and asked again while the heartbeat is fresh but the measurements
are not: a rebooted vehicle streams at its own rates), COMMAND_ACKs owed, scheduled impulse disturbances, then the
health check, the law (or the failsafe) and the actuator packet.

Failsafe: the freshest airspeed or pitch older than ``telemetry_timeout_ticks``
periods, the freshest of them rejected, or the vehicle heartbeat older than
``heartbeat_timeout_s`` disengages the law: ``hil`` commands trim,
``rc-override`` releases its channels (0), every tick, until healthy again;
then the law re-engages bumplessly from the last applied command. Ages are on
the tick clock: monotonic nanoseconds in real time; in lockstep, the
simulated time of the latest ``HIL_STATE_QUATERNION`` (a sample's stamp is
the simulated time of the latest frame when it arrived).

Live setpoints: ``MAV_CMD_DO_CHANGE_SPEED`` (COMMAND_LONG or COMMAND_INT,
``param1`` = 0 airspeed, ``param2`` = m/s) addressed to the bridge's system id
from the vehicle or the ground station ``gcs_system`` (commands from any other
system are counted in ``other_system`` and ignored) replaces the base
airspeed setpoint when inside the envelope, and is acknowledged.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.config import FlyConfig, parse_config_toml
from autopilot.errors import ConfigError
from autopilot.law import ControlLaw
from autopilot.outputs import (
    HIL_FLAG_LOCKSTEP,
    hil_controls,
    normalised,
    pwm_us,
    rc_override_channels,
    release_value,
    throttle_normalised,
)
from autopilot.scenario import Scenario, parse_scenario_toml
from autopilot.telemetry import Sample, pitch_roll_from_quaternion, plausibility
from hil.mavlink import codec

LEVEL_DEBUG, LEVEL_INFO, LEVEL_WARNING, LEVEL_ERROR = 1, 2, 3, 4

#: Names the bridge expects for the controller's inputs and outputs, in order.
INPUT_NAMES = ("airspeed", "pitch")
OUTPUT_NAMES = ("elevator", "throttle")

_MSG_VFR_HUD = mavlink.MAVLINK_MSG_ID_VFR_HUD
_MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
_MSG_HIL_STATE = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
#: The messages each ``measurement`` source reads, requested at the loop rate (SET_MESSAGE_INTERVAL).
_MEASURED_BY = {"vfr_hud_attitude": (_MSG_VFR_HUD, _MSG_ATTITUDE), "hil_state": (_MSG_HIL_STATE,)}
_INTERVAL_RETRIES = 3
_INTERVAL_RETRY_NS = 1_000_000_000
_NS_PER_US = 1000
_NS_PER_S = 1_000_000_000
_UINT16_MAX = 65535


def _fields(cls: type, *names: str) -> operator.itemgetter:
    """Picks ``names`` from the wire-order values :func:`hil.mavlink.codec.unpack_datagram` gives for ``cls``."""
    layout = codec.layout_of(cls)
    return operator.itemgetter(*(layout.wire_index(name) for name in names))


_VFR_HUD_FIELDS = _fields(mavlink.MAVLink_vfr_hud_message, "airspeed", "groundspeed", "alt", "climb", "throttle")
_ATTITUDE_FIELDS = _fields(mavlink.MAVLink_attitude_message, "time_boot_ms", "roll", "pitch", "rollspeed", "pitchspeed")
_QUATERNION_AT = codec.layout_of(mavlink.MAVLink_hil_state_quaternion_message).wire_index("attitude_quaternion")
_HIL_STATE_FIELDS = _fields(
    mavlink.MAVLink_hil_state_quaternion_message, "time_usec", "true_airspeed", "ind_airspeed", "pitchspeed",
    "rollspeed", "alt",
)
_HIL_ACTUATOR_CONTROLS = codec.layout_of(mavlink.MAVLink_hil_actuator_controls_message)

_TELEMETRY_FIELDS = ("airspeed_m_s", "groundspeed_m_s", "pitch_rad", "pitch_rate_rad_s", "roll_rad", "altitude_m",
                     "climb_m_s", "throttle_pct")
_VFR_HUD_KEYS = ("airspeed_m_s", "groundspeed_m_s", "altitude_m", "climb_m_s", "throttle_pct")
_ATTITUDE_KEYS = ("pitch_rad", "pitch_rate_rad_s", "roll_rad")
_HIL_STATE_KEYS = ("airspeed_m_s", "pitch_rad", "pitch_rate_rad_s", "roll_rad", "altitude_m")


class _Later:
    """A record payload built when the tick's records are taken, after its command is out (``build(*args)``)."""

    __slots__ = ("build", "args")

    def __init__(self, build: Any, *args: Any) -> None:
        self.build, self.args = build, args


def _built(records: list[tuple[str, int, Any]]) -> list[tuple[str, int, dict[str, Any]]]:
    """``records`` with every :class:`_Later` payload built, in place."""
    for i, (topic, mono_ns, payload) in enumerate(records):
        if type(payload) is _Later:
            records[i] = (topic, mono_ns, payload.build(*payload.args))
    return records


def _telemetry_payload(
    arrival_mono_ns: int, message: str, vehicle_time_us: int | None, reason: str | None,
    keys: tuple[str, ...], values: tuple[float, ...],
) -> dict[str, Any]:
    payload: dict[str, Any] = {"arrival_mono_ns": arrival_mono_ns, "message": message, "vehicle_time_us": vehicle_time_us}
    payload.update(dict.fromkeys(_TELEMETRY_FIELDS))
    payload["accepted"] = reason is None
    payload["reject_reason"] = reason
    for key, value in zip(keys, values):
        payload[key] = value if math.isfinite(value) else None
    return payload


def _true_state_payload(
    arrival_mono_ns: int, vehicle_time_us: int, airspeed_m_s: float, pitch_rad: float, pitch_rate_rad_s: float,
    altitude_m: float,
) -> dict[str, Any]:
    return {
        "arrival_mono_ns": arrival_mono_ns,
        "vehicle_time_us": vehicle_time_us,
        "airspeed_m_s": airspeed_m_s,
        "pitch_rad": pitch_rad,
        "pitch_rate_rad_s": pitch_rate_rad_s,
        "altitude_m": altitude_m,
        "distance_m": None,
    }


def _bad_data_kind(reason: str) -> str:
    """Rejection kind of a pymavlink ``BAD_DATA`` by its reason (the simulator's names, ``hil/mavlink/frames.py``)."""
    if reason.startswith("Bad prefix"):
        return "garbage"
    if "CRC" in reason:
        return "bad_crc"
    return "bad_frame"


def _no_change_speed(value: float) -> bool:
    return value in (-1.0, -2.0)


@dataclass(frozen=True, slots=True)
class TickOutput:
    """What one tick decided.

    Attributes
    ----------
    tick:
        Tick index since the bridge was built, 0-based.
    tick_mono_ns, flight_time_s:
        As passed to :meth:`Bridge.tick`.
    packets:
        MAVLink 2 frames to send, in order (heartbeat, requests, acks,
        disturbance, then the actuator packet last).
    records:
        ``(topic, mono_ns, payload)`` for the recorder: the telemetry,
        true-state and event records since the previous tick, then this
        tick's ``/setpoint``, ``/command`` and ``/controller_state``.
    engaged:
        Whether the law flew this tick (``False`` before engage and in failsafe).
    command:
        ``(elevator_rad, throttle_norm)`` sent (trim when not engaged).
    setpoint:
        ``(airspeed_m_s, pitch_rad)``.
    measured:
        ``(airspeed_m_s, pitch_rad)`` the law used, ``None`` when not engaged.
    telemetry_arrival_mono_ns:
        Arrival of the freshest measurement the tick used (``None`` if none).
    unlimited, saturated:
        The law's output before the position/rate limits, and whether a limit
        was active, per actuator.
    messages:
        Human-readable events of this tick (engage, failsafe, ...), for a status line.
    """

    tick: int
    tick_mono_ns: int
    flight_time_s: float
    packets: tuple[bytes, ...]
    records: list[tuple[str, int, dict[str, Any]]]
    engaged: bool
    command: tuple[float, float]
    setpoint: tuple[float, float]
    measured: tuple[float, float] | None
    telemetry_arrival_mono_ns: int | None
    unlimited: tuple[float, float] = (math.nan, math.nan)
    saturated: tuple[bool, bool] = (False, False)
    messages: tuple[str, ...] = ()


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


class Bridge:
    """Deterministic per-tick core of the autopilot (see the module docstring).

    Parameters
    ----------
    controller:
        A :class:`design.controller_file.ControllerFile` (uses the discrete
        ``A, B, C, D``, ``dt_s``, ``rate_hz``, ``inputs``, ``outputs``).
    scenario:
        The setpoint scenario (:func:`autopilot.scenario.parse_scenario_toml`).
    config:
        The effective :class:`~autopilot.config.FlyConfig` (after the CLI merge).

    Replay constructs it with :meth:`from_texts` from the run log's attachments
    ``controller.json``, ``scenario.toml`` and ``config.toml``.
    """

    def __init__(self, controller: Any, scenario: Scenario, config: FlyConfig) -> None:
        if abs(float(controller.rate_hz) - config.timing.rate_hz) > 1e-9 * config.timing.rate_hz:
            raise ConfigError(
                f"rate_hz: got {config.timing.rate_hz!r}, but the controller file is discretized for "
                f"{controller.rate_hz!r} Hz; allowed: the controller's rate (redesign with --rate-hz)"
            )
        names_in = tuple(s.name for s in controller.inputs)
        names_out = tuple(s.name for s in controller.outputs)
        if names_in != INPUT_NAMES or names_out != OUTPUT_NAMES:
            raise ConfigError(
                f"controller: inputs {names_in} and outputs {names_out}, allowed: inputs {INPUT_NAMES} "
                f"and outputs {OUTPUT_NAMES} (the longitudinal airspeed/pitch loop)"
            )
        self.config = config
        self.scenario = scenario
        self.controller = controller
        self._inputs = tuple(controller.inputs)
        self._outputs = tuple(controller.outputs)
        self.law = ControlLaw(
            A=np.asarray(controller.A, dtype=float),
            B=np.asarray(controller.B, dtype=float),
            C=np.asarray(controller.C, dtype=float),
            D=np.asarray(controller.D, dtype=float),
            dt_s=float(controller.dt_s),
            input_per_model_unit=[s.per_model_unit for s in self._inputs],
            output_trim=[s.trim for s in self._outputs],
            output_per_model_unit=[s.per_model_unit for s in self._outputs],
            output_min=[s.min for s in self._outputs],
            output_max=[s.max for s in self._outputs],
            output_rate_limit_per_s=[s.rate_limit_per_s for s in self._outputs],
            anti_windup=config.law.anti_windup,
            anti_windup_gain=config.law.anti_windup_gain,
        )
        self._trim_command = tuple(float(s.trim) for s in self._outputs)
        base = [
            s.trim if b is None else b for s, b in zip(self._inputs, scenario.base)
        ]
        self._base_setpoint = base
        for signal, value in zip(self._inputs, base):
            if reason := plausibility(value, signal.min, signal.max, f"base setpoint {signal.name}"):
                raise ConfigError(f"scenario {scenario.name}: {reason}")
        self._encoder = mavlink.MAVLink(None, srcSystem=config.link.source_system, srcComponent=config.link.source_component)
        self._seq = 0
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._datagrams = config.link.connect is None or config.link.connect.startswith(("udpin:", "udpout:", "udp:"))
        self._period_ns = config.timing.period_ns
        self._timeout_ns = config.link.telemetry_timeout_ticks * self._period_ns
        self._heartbeat_timeout_ns = round(config.link.heartbeat_timeout_s * _NS_PER_S)
        self._heartbeat_interval_ns = round(config.link.heartbeat_interval_s * _NS_PER_S)
        self.counters = BridgeCounters()
        self._airspeed: Sample | None = None
        self._pitch: Sample | None = None
        self._roll: tuple[float, float] | None = None
        self._sim_time_us: int | None = None
        self._frame_arrival_ns: int | None = None
        self._vehicle_heartbeat_stamp_ns: int | None = None
        self._next_heartbeat_ns: int | None = None
        self._interval_attempts = 0
        self._interval_acked = False
        self._next_interval_ns: int | None = None
        self._pending_acks: list[tuple[int, int, int, int]] = []
        self._pending: list[tuple[str, int, Any]] = []  # payloads built in finish_tick (_Later) or now
        self._offsets_at: tuple[float, tuple[float, ...]] = (math.nan, ())
        self._field_readers = {
            _MSG_VFR_HUD: self._read_vfr_hud, _MSG_ATTITUDE: self._read_attitude, _MSG_HIL_STATE: self._read_hil_state,
        }
        self._messages: list[str] = []
        self._next_disturbance = 0
        self._tick = 0
        self._engaged = False
        self._health_reason: str | None = "not yet engaged"
        self._unfinished: tuple[TickOutput, Any, float, int | None, int | None] | None = None

    @classmethod
    def from_texts(
        cls, controller_json: str, scenario_toml: str, config_toml: str, *, source: str = "run log"
    ) -> Bridge:
        """Build from the texts of the controller, scenario and config files (replay's entry)."""
        from design.controller_file import parse_controller_document

        controller = parse_controller_document(controller_json, source=f"{source}: controller.json")
        scenario = parse_scenario_toml(scenario_toml, source=f"{source}: scenario.toml")
        config = parse_config_toml(config_toml, source=f"{source}: config.toml", legacy=True)
        return cls(controller, scenario, config)

    @classmethod
    def from_files(cls, controller_path: str | Path, scenario_path: str | Path, config_path: str | Path) -> Bridge:
        """Build from a controller file, a scenario file and a config file on disk."""
        texts = []
        for path in (controller_path, scenario_path, config_path):
            try:
                texts.append(Path(path).read_text(encoding="utf-8"))
            except OSError as exc:
                raise ConfigError(f"cannot read {str(path)!r}: {exc.strerror}") from exc
        return cls.from_texts(*texts, source=str(controller_path))

    # ------------------------------------------------------------------ state

    @property
    def vehicle_seen(self) -> bool:
        """Whether a heartbeat from the vehicle's autopilot has arrived."""
        return self._vehicle_heartbeat_stamp_ns is not None

    @property
    def frames(self) -> int:
        """``HIL_STATE_QUATERNION`` frames received (lockstep ticks on each)."""
        return self.counters.frames

    @property
    def sim_time_us(self) -> int | None:
        """``time_usec`` of the latest ``HIL_STATE_QUATERNION``, if any."""
        return self._sim_time_us

    @property
    def frame_arrival_mono_ns(self) -> int | None:
        """Arrival of the latest ``HIL_STATE_QUATERNION`` (a lockstep tick's deadline)."""
        return self._frame_arrival_ns

    @property
    def engaged(self) -> bool:
        return self._engaged

    # --------------------------------------------------------------- packets in

    def fresh_telemetry_arrival(self, after_ns: int | None) -> int | None:
        """The arrival of the later of the latest airspeed and pitch when both came after ``after_ns``, else ``None``.

        ``after_ns`` ``None``: whenever both have arrived at all.
        """
        airspeed, pitch = self._airspeed, self._pitch
        if airspeed is None or pitch is None:
            return None
        if after_ns is not None and min(airspeed.arrival_mono_ns, pitch.arrival_mono_ns) <= after_ns:
            return None
        return max(airspeed.arrival_mono_ns, pitch.arrival_mono_ns)

    def on_packet(self, data: bytes, arrival_mono_ns: int) -> None:
        """Parse one read from the link (a datagram, or a stream read) and update the freshest telemetry.

        On a UDP link a datagram is whole: an unfinished frame at its end is
        counted ``truncated`` and dropped, so it cannot swallow the next datagram.
        """
        self.counters.chunks += 1
        if self._datagrams:
            # whole valid MAVLink 2 frames (the usual datagram) take the compiled codec; anything else pymavlink's parser.
            # A datagram of measurements only (what a tick waits for) is read from their fields, without message objects.
            frames = codec.unpack_datagram(data)
            readers = self._field_readers
            if frames is not None and all(frame[0].msg_id in readers for frame in frames):
                target, counters = self.config.link.target_system, self.counters
                for layout, system_id, _, values, _, _ in frames:
                    counters.messages += 1
                    if system_id != target:
                        counters.other_system += 1
                    else:
                        readers[layout.msg_id](values, arrival_mono_ns)
                return
            messages = None if frames is None else codec.decode_datagram(data, frames)
            if messages is not None:
                for msg in messages:
                    self._on_message(msg, arrival_mono_ns)
                return
        messages = self._parser.parse_buffer(data)
        parser = self._parser
        if self._datagrams and parser.buf_len() > 0:
            self.counters.bad_data += 1
            self._count_reject("truncated")
            parser.buf, parser.buf_index, parser.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
        if not messages:
            return
        for msg in messages:
            self._on_message(msg, arrival_mono_ns)

    def _stamp(self, arrival_mono_ns: int) -> int:
        if self.config.timing.lockstep:
            return 0 if self._sim_time_us is None else self._sim_time_us * _NS_PER_US
        return arrival_mono_ns

    def _count_reject(self, kind: str) -> None:
        self.counters.rejected[kind] = self.counters.rejected.get(kind, 0) + 1

    def _on_message(self, msg: Any, arrival_mono_ns: int) -> None:
        msg_id = msg.get_msgId()
        if msg_id < 0 or isinstance(msg, mavlink.MAVLink_unknown):
            self.counters.bad_data += 1
            unknown = isinstance(msg, mavlink.MAVLink_unknown)
            self._count_reject("unknown_id" if unknown else _bad_data_kind(str(getattr(msg, "reason", ""))))
            return
        self.counters.messages += 1
        if msg_id in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
            if msg.get_srcSystem() not in (self.config.link.target_system, self.config.link.gcs_system):
                self.counters.other_system += 1
                return
            if msg.target_system == self.config.link.source_system and msg.target_component in (
                0,
                self.config.link.source_component,
            ):
                self._on_command(msg, arrival_mono_ns)
            return
        if msg.get_srcSystem() != self.config.link.target_system:
            self.counters.other_system += 1
            return
        if msg_id == _MSG_HIL_STATE:
            self._hil_state(
                msg.time_usec, tuple(msg.attitude_quaternion), msg.true_airspeed, msg.ind_airspeed, msg.pitchspeed,
                msg.rollspeed, msg.alt, arrival_mono_ns,
            )
        elif msg_id == _MSG_VFR_HUD:
            self._vfr_hud(msg.airspeed, msg.groundspeed, msg.alt, msg.climb, msg.throttle, arrival_mono_ns)
        elif msg_id == _MSG_ATTITUDE:
            self._attitude(msg.time_boot_ms, msg.roll, msg.pitch, msg.rollspeed, msg.pitchspeed, arrival_mono_ns)
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.get_srcComponent() == self.config.link.target_component:
                self.counters.vehicle_heartbeats += 1
                if self._vehicle_heartbeat_stamp_ns is None:
                    self._event(arrival_mono_ns, LEVEL_INFO, "vehicle", f"vehicle {self.config.link.target_system} heartbeat")
                self._vehicle_heartbeat_stamp_ns = self._stamp(arrival_mono_ns)
        elif msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self._interval_acked = True
        elif msg_id == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            self._event(arrival_mono_ns, LEVEL_INFO, "statustext", f"vehicle: {msg.text}")

    def _measure(
        self, which: str, value: float, vehicle_time_us: int | None, arrival_mono_ns: int
    ) -> tuple[Sample, str | None]:
        signal = self._inputs[0] if which == "airspeed" else self._inputs[1]
        reason = plausibility(value, signal.min, signal.max, which)
        if reason is not None:
            self._count_reject(which)
            self._event(arrival_mono_ns, LEVEL_WARNING, "reject", f"rejected {reason}")
        sample = Sample(value, vehicle_time_us, arrival_mono_ns, self._stamp(arrival_mono_ns), reason)
        if which == "airspeed":
            self._airspeed = sample
        else:
            self._pitch = sample
        return sample, reason

    def _read_vfr_hud(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        self._vfr_hud(*_VFR_HUD_FIELDS(values), arrival_mono_ns)

    def _read_attitude(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        self._attitude(*_ATTITUDE_FIELDS(values), arrival_mono_ns)

    def _read_hil_state(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        time_usec, true_airspeed, ind_airspeed, pitchspeed, rollspeed, alt = _HIL_STATE_FIELDS(values)
        quaternion = values[_QUATERNION_AT:_QUATERNION_AT + 4]
        self._hil_state(time_usec, quaternion, true_airspeed, ind_airspeed, pitchspeed, rollspeed, alt, arrival_mono_ns)

    def _vfr_hud(
        self, airspeed: float, groundspeed: float, alt: float, climb: float, throttle: int, arrival_mono_ns: int
    ) -> None:
        reason = None
        airspeed = float(airspeed)
        if self.config.link.measurement == "vfr_hud_attitude":
            _, reason = self._measure("airspeed", airspeed, None, arrival_mono_ns)
        self._telemetry(
            arrival_mono_ns, "VFR_HUD", None, reason, _VFR_HUD_KEYS,
            (airspeed, float(groundspeed), float(alt), float(climb), float(throttle)),
        )

    def _attitude(
        self, time_boot_ms: int, roll: float, pitch: float, rollspeed: float, pitchspeed: float, arrival_mono_ns: int
    ) -> None:
        vehicle_time_us = int(time_boot_ms) * 1000
        reason = None
        pitch, roll = float(pitch), float(roll)
        if self.config.link.measurement == "vfr_hud_attitude":
            _, reason = self._measure("pitch", pitch, vehicle_time_us, arrival_mono_ns)
            self._roll = (roll, float(rollspeed))
        self._telemetry(
            arrival_mono_ns, "ATTITUDE", vehicle_time_us, reason, _ATTITUDE_KEYS, (pitch, float(pitchspeed), roll)
        )

    def _hil_state(
        self,
        time_usec: int,
        quaternion: tuple[float, ...],
        true_airspeed: int,
        ind_airspeed: int,
        pitchspeed: float,
        rollspeed: float,
        alt: int,
        arrival_mono_ns: int,
    ) -> None:
        self.counters.frames += 1
        self._sim_time_us = vehicle_time_us = int(time_usec)
        self._frame_arrival_ns = arrival_mono_ns
        pitch, roll = pitch_roll_from_quaternion(tuple(float(v) for v in quaternion))
        pitchspeed = float(pitchspeed)
        altitude_m = alt / 1000.0
        self._pending.append((
            "/sim/true_state", arrival_mono_ns,
            _Later(_true_state_payload, arrival_mono_ns, vehicle_time_us, true_airspeed / 100.0, pitch, pitchspeed,
                   altitude_m),
        ))
        if self.config.link.measurement == "hil_state":
            airspeed = ind_airspeed / 100.0
            _, reason_a = self._measure("airspeed", airspeed, vehicle_time_us, arrival_mono_ns)
            _, reason_p = self._measure("pitch", pitch, vehicle_time_us, arrival_mono_ns)
            self._roll = (roll, float(rollspeed))
            self._telemetry(
                arrival_mono_ns, "HIL_STATE_QUATERNION", vehicle_time_us, reason_a or reason_p, _HIL_STATE_KEYS,
                (airspeed, pitch, pitchspeed, roll, altitude_m),
            )

    def _on_command(self, msg: Any, arrival_mono_ns: int) -> None:
        if msg.command != mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self._pending_acks.append(
                (msg.command, mavlink.MAV_RESULT_UNSUPPORTED, msg.get_srcSystem(), msg.get_srcComponent())
            )
            return
        speed_type, speed = float(msg.param1), float(msg.param2)
        signal = self._inputs[0]
        result = mavlink.MAV_RESULT_ACCEPTED
        if not math.isfinite(speed_type) or int(speed_type) != mavlink.SPEED_TYPE_AIRSPEED:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            text = f"DO_CHANGE_SPEED type {speed_type:g} refused: only 0 (airspeed) is flown"
        elif _no_change_speed(speed):
            text = "DO_CHANGE_SPEED: no change requested"
        elif reason := plausibility(speed, signal.min, signal.max, "DO_CHANGE_SPEED airspeed"):
            result = mavlink.MAV_RESULT_DENIED
            text = f"refused {reason}"
        else:
            self._base_setpoint[0] = speed
            self.counters.speed_changes += 1
            text = f"airspeed setpoint base set to {speed:g} m/s by system {msg.get_srcSystem()}"
        level = LEVEL_INFO if result == mavlink.MAV_RESULT_ACCEPTED else LEVEL_WARNING
        self._event(arrival_mono_ns, level, "setpoint", text)
        self._pending_acks.append((msg.command, result, msg.get_srcSystem(), msg.get_srcComponent()))

    # ---------------------------------------------------------------- records

    def _telemetry(
        self,
        arrival_mono_ns: int,
        message: str,
        vehicle_time_us: int | None,
        reason: str | None,
        keys: tuple[str, ...],
        values: tuple[float, ...],
    ) -> None:
        """A ``/telemetry`` record (``keys`` of ``values``; the other fields ``None``), built after the tick's command."""
        self._pending.append((
            "/telemetry", arrival_mono_ns,
            _Later(_telemetry_payload, arrival_mono_ns, message, vehicle_time_us, reason, keys, values),
        ))

    def _event(self, mono_ns: int, level: int, name: str, message: str) -> None:
        self._messages.append(message)
        self._pending.append(
            (
                "/events",
                mono_ns,
                {
                    "timestamp": {"sec": mono_ns // _NS_PER_S, "nsec": mono_ns % _NS_PER_S},
                    "level": level,
                    "message": message,
                    "name": name,
                    "file": "autopilot/bridge.py",
                    "line": 0,
                },
            )
        )

    # ------------------------------------------------------------------- tick

    def _health(self, now_ns: int) -> str | None:
        if self._vehicle_heartbeat_stamp_ns is None:
            return "no vehicle heartbeat yet"
        if now_ns - self._vehicle_heartbeat_stamp_ns > self._heartbeat_timeout_ns:
            return f"vehicle heartbeat lost (none for more than {self.config.link.heartbeat_timeout_s:g} s)"
        for name, sample in (("airspeed", self._airspeed), ("pitch", self._pitch)):
            if sample is None:
                return f"no {name} telemetry yet"
            if sample.reject_reason is not None:
                return f"freshest {name} rejected: {sample.reject_reason}"
            if now_ns - sample.stamp_ns > self._timeout_ns:
                return (
                    f"{name} telemetry stale (older than {self.config.link.telemetry_timeout_ticks} ticks, "
                    f"{self._timeout_ns / 1e6:g} ms)"
                )
        return None

    def _encode(self, msg: Any) -> bytes:
        """``msg`` as a MAVLink 2 frame from our system/component, with the next sequence number."""
        encoder = self._encoder
        data = codec.pack(msg, seq=self._seq, system_id=encoder.srcSystem, component_id=encoder.srcComponent)
        self._seq = (self._seq + 1) % 256
        return data

    def _encode_fields(self, layout: codec.Layout, *fields: Any) -> bytes:
        """:meth:`_encode` of the message whose fields (``<name>_encode`` order) are ``fields``, without the object."""
        encoder = self._encoder
        payload = layout.payload_of(*fields)
        data = layout.frame(payload, seq=self._seq, system_id=encoder.srcSystem, component_id=encoder.srcComponent)
        self._seq = (self._seq + 1) % 256
        return data

    def _link_packets(self, tick_mono_ns: int, out: list[bytes]) -> None:
        cfg = self.config
        if self._next_heartbeat_ns is None or tick_mono_ns >= self._next_heartbeat_ns:
            out.append(
                self._encode(
                    self._encoder.heartbeat_encode(
                        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                    )
                )
            )
            self._next_heartbeat_ns = tick_mono_ns + self._heartbeat_interval_ns
        if self.vehicle_seen and not self._interval_acked:
            due = self._next_interval_ns is None or tick_mono_ns >= self._next_interval_ns
            attempts = self._interval_attempts
            if due and attempts < _INTERVAL_RETRIES:
                interval_us = float(round(self._period_ns / _NS_PER_US))
                for msg_id in _MEASURED_BY[cfg.link.measurement]:
                    out.append(
                        self._encode(
                            self._encoder.command_long_encode(
                                cfg.link.target_system,
                                cfg.link.target_component,
                                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                attempts,
                                float(msg_id),
                                interval_us,
                                0.0,
                                0.0,
                                0.0,
                                0.0,
                                0.0,
                            )
                        )
                    )
                self._interval_attempts = attempts + 1
                self._next_interval_ns = tick_mono_ns + _INTERVAL_RETRY_NS
        for command, result, system, component in self._pending_acks:
            out.append(self._encode(self._encoder.command_ack_encode(command, result, 0, 0, system, component)))
        self._pending_acks.clear()

    def _disturbances(self, tick_mono_ns: int, flight_time_s: float, out: list[bytes]) -> None:
        events = self.scenario.disturbances
        while self._next_disturbance < len(events) and events[self._next_disturbance].at_s <= flight_time_s:
            disturbance = events[self._next_disturbance]
            self._next_disturbance += 1
            e0 = list(disturbance.e0) + [0.0] * (7 - len(disturbance.e0))
            if self.config.simulator.disturbances:
                out.append(
                    self._encode(
                        self._encoder.command_long_encode(
                            self.config.link.target_system,
                            self.config.link.target_component,
                            mavlink.MAV_CMD_USER_1,
                            0,
                            *[float(v) for v in e0[:7]],
                        )
                    )
                )
                self._event(tick_mono_ns, LEVEL_INFO, "disturbance", f"impulse disturbance e0 = {list(disturbance.e0)} sent")
            else:
                self._event(
                    tick_mono_ns,
                    LEVEL_WARNING,
                    "disturbance",
                    f"impulse disturbance e0 = {list(disturbance.e0)} skipped (sim_disturbances is off)",
                )

    def prepare_tick(self, flight_time_s: float) -> None:
        """Work out what the tick at ``flight_time_s`` needs that no packet changes (the scenario's offsets).

        A runner calls it before waiting for the tick, to take it out of the
        time from the measurement to the command; the tick is the same without it.
        """
        self._offsets_at = (flight_time_s, self.scenario.offsets(flight_time_s))

    def setpoint(self, flight_time_s: float) -> tuple[float, float]:
        """The setpoint ``(airspeed_m_s, pitch_rad)`` at ``flight_time_s``: base + scenario."""
        at, offsets = self._offsets_at
        if at != flight_time_s:
            offsets = self.scenario.offsets(flight_time_s)
        return (self._base_setpoint[0] + offsets[0], self._base_setpoint[1] + offsets[1])

    def tick(self, tick_mono_ns: int, flight_time_s: float) -> TickOutput:
        """Run one tick at snapshot instant ``tick_mono_ns`` and flight time ``flight_time_s``.

        The same as :meth:`tick_command` followed by :meth:`finish_tick`.
        """
        out = self.tick_command(tick_mono_ns, flight_time_s)
        self.finish_tick(out)
        return out

    def tick_command(self, tick_mono_ns: int, flight_time_s: float) -> TickOutput:
        """The first half of a tick: everything up to the packets, the command last.

        The law's state update and this tick's ``/setpoint``, ``/command`` and
        ``/controller_state`` records wait for :meth:`finish_tick`, which
        must be called before the next tick: a runner sends the packets in
        between, so the time from the measurement to the command holds only
        what the command needs (the law's ``D e``, limits and the encoding).
        Until then ``records`` holds the telemetry and event records only, the telemetry payloads not yet built.
        """
        if self._unfinished is not None:
            raise RuntimeError("Bridge.tick_command() before finish_tick() of the previous tick")
        cfg = self.config
        packets: list[bytes] = []
        self._link_packets(tick_mono_ns, packets)
        self._disturbances(tick_mono_ns, flight_time_s, packets)
        setpoint = self.setpoint(flight_time_s)
        now_ns = self._stamp(tick_mono_ns)
        reason = self._health(now_ns)
        tick = self._tick
        measured: tuple[float, float] | None = None
        arrival: int | None = None
        error = None
        if reason is None:
            assert self._airspeed is not None and self._pitch is not None
            measured = (self._airspeed.value, self._pitch.value)
            arrival = max(self._airspeed.arrival_mono_ns, self._pitch.arrival_mono_ns)
            error = self.law.error_model(setpoint, measured)
            if not self._engaged:
                self.law.engage(error, self.law.last_command)
                self._engaged = True
                self.counters.engages += 1
                self._event(tick_mono_ns, LEVEL_INFO, "engage", f"engaged at t = {flight_time_s:.3f} s")
            step = self.law.output(error)
            command, unlimited, saturated = step.command, step.unlimited, step.saturated
        else:
            if self._engaged:
                self._engaged = False
                self.counters.failsafes += 1
                action = "trim" if cfg.output.kind == "hil" else "override released"
                self._event(tick_mono_ns, LEVEL_ERROR, "failsafe", f"failsafe at t = {flight_time_s:.3f} s: {reason}; {action}")
            elif reason != self._health_reason:
                self._event(tick_mono_ns, LEVEL_DEBUG, "waiting", f"not engaged: {reason}")
            heartbeat = self._vehicle_heartbeat_stamp_ns
            asked = self._interval_acked or self._interval_attempts >= _INTERVAL_RETRIES
            if asked and heartbeat is not None and now_ns - heartbeat <= self._heartbeat_timeout_ns:
                # the vehicle is there but its measurements are not (a reboot resets the stream rates): ask again
                self._interval_acked = False
                self._interval_attempts = 0
            command = unlimited = self._trim_command
            saturated = (False, False)
            self.law.hold(self._trim_command)
        self._health_reason = reason
        engaged = reason is None
        elevator, throttle = command
        elevator_signal = self._outputs[0]
        elevator_norm = normalised(elevator, elevator_signal.min, elevator_signal.max)
        elevator_pwm: int | None = None
        throttle_pwm: int | None = None
        if cfg.output.kind == "hil":
            time_usec = self._sim_time_us if self._sim_time_us is not None else int(round(flight_time_s * 1e6))
            packets.append(
                self._encode_fields(
                    _HIL_ACTUATOR_CONTROLS,
                    time_usec,
                    hil_controls(elevator_norm, throttle),
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if engaged else 0,
                    HIL_FLAG_LOCKSTEP if cfg.timing.lockstep else 0,
                )
            )
        else:
            rc = cfg.output.rc
            if engaged:
                elevator_pwm = pwm_us(elevator_norm, rc.elevator)
                throttle_pwm = pwm_us(throttle_normalised(throttle), rc.throttle)
                values = {rc.elevator.channel: elevator_pwm, rc.throttle.channel: throttle_pwm}
            else:
                elevator_pwm = throttle_pwm = 0
                values = {rc.elevator.channel: release_value(rc.elevator.channel), rc.throttle.channel: release_value(rc.throttle.channel)}
            if cfg.output.wing_leveller.enabled:
                values[rc.aileron.channel] = self._aileron_pwm(engaged)
            packets.append(
                self._encode(
                    self._encoder.rc_channels_override_encode(
                        cfg.link.target_system, cfg.link.target_component, *rc_override_channels(values)
                    )
                )
            )
        records = self._pending
        self._pending = []
        messages = tuple(self._messages)
        self._messages.clear()
        self._tick += 1
        out = TickOutput(
            tick=tick,
            tick_mono_ns=tick_mono_ns,
            flight_time_s=flight_time_s,
            packets=tuple(packets),
            records=records,
            engaged=engaged,
            command=(elevator, throttle),
            setpoint=setpoint,
            measured=measured,
            telemetry_arrival_mono_ns=arrival,
            unlimited=(unlimited[0], unlimited[1]),
            saturated=(saturated[0], saturated[1]),
            messages=messages,
        )
        self._unfinished = (out, error, elevator_norm, elevator_pwm, throttle_pwm)
        return out

    def finish_tick(self, out: TickOutput) -> None:
        """The second half of the tick :meth:`tick_command` returned: the law's state update, the tick's records."""
        if self._unfinished is None or self._unfinished[0] is not out:
            raise RuntimeError("Bridge.finish_tick() for a tick that is not the one in progress")
        _, error, elevator_norm, elevator_pwm, throttle_pwm = self._unfinished
        self._unfinished = None
        cfg = self.config
        engaged = out.engaged
        if engaged:
            self.law.update()
        tick, tick_mono_ns, flight_time_s = out.tick, out.tick_mono_ns, out.flight_time_s
        setpoint, measured = out.setpoint, out.measured
        (elevator, throttle), unlimited, saturated = out.command, out.unlimited, out.saturated
        records = _built(out.records)
        tick_fields = {"tick": tick, "tick_mono_ns": tick_mono_ns, "flight_time_s": flight_time_s}
        records.append(("/setpoint", tick_mono_ns, {**tick_fields, "airspeed_m_s": setpoint[0], "pitch_rad": setpoint[1]}))
        records.append(
            (
                "/command",
                tick_mono_ns,
                {
                    **tick_fields,
                    "engaged": engaged,
                    "output": cfg.output.kind,
                    "elevator_rad": elevator,
                    "throttle_norm": throttle,
                    "elevator_norm": elevator_norm,
                    "elevator_pwm_us": elevator_pwm,
                    "throttle_pwm_us": throttle_pwm,
                    "elevator_unlimited_rad": unlimited[0],
                    "throttle_unlimited_norm": unlimited[1],
                    "elevator_saturated": saturated[0],
                    "throttle_saturated": saturated[1],
                },
            )
        )
        records.append(
            (
                "/controller_state",
                tick_mono_ns,
                {
                    **tick_fields,
                    "error_model": [] if error is None else list(error),
                    "x": self.law.state.tolist(),
                    "measured_airspeed_m_s": None if measured is None else measured[0],
                    "measured_pitch_rad": None if measured is None else measured[1],
                },
            )
        )

    def _aileron_pwm(self, engaged: bool) -> int:
        channel = self.config.output.rc.aileron
        if not engaged or self._roll is None:
            return release_value(channel.channel)
        leveller = self.config.output.wing_leveller
        roll, rate = self._roll
        norm = -(leveller.kp_per_rad * roll + leveller.kd_per_rad_s * rate)
        norm = max(-leveller.limit_norm, min(leveller.limit_norm, norm))
        return pwm_us(norm, channel)

    def stop(self, mono_ns: int, reason: str) -> TickOutput:
        """The last packets of a run: trim (``hil``) or release (``rc-override``), and a ``stop`` event."""
        self._engaged = False
        self._health_reason = reason
        cfg = self.config
        packets: list[bytes] = []
        elevator, throttle = self._trim_command
        if cfg.output.kind == "hil":
            signal = self._outputs[0]
            time_usec = self._sim_time_us if self._sim_time_us is not None else 0
            packets.append(
                self._encode(
                    self._encoder.hil_actuator_controls_encode(
                        time_usec,
                        hil_controls(normalised(elevator, signal.min, signal.max), throttle),
                        0,
                        HIL_FLAG_LOCKSTEP if cfg.timing.lockstep else 0,
                    )
                )
            )
        else:
            rc = cfg.output.rc
            channels = [rc.elevator.channel, rc.throttle.channel]
            if cfg.output.wing_leveller.enabled:
                channels.append(rc.aileron.channel)
            packets.append(
                self._encode(
                    self._encoder.rc_channels_override_encode(
                        cfg.link.target_system,
                        cfg.link.target_component,
                        *rc_override_channels({n: release_value(n) for n in channels}),
                    )
                )
            )
        action = "trim commanded" if cfg.output.kind == "hil" else "override released"
        self._event(mono_ns, LEVEL_INFO, "stop", f"stopped ({reason}); {action}")
        records = _built(self._pending)
        self._pending = []
        messages = tuple(self._messages)
        self._messages.clear()
        return TickOutput(
            tick=self._tick,
            tick_mono_ns=mono_ns,
            flight_time_s=float("nan"),
            packets=tuple(packets),
            records=records,
            engaged=False,
            command=self._trim_command,
            setpoint=self.setpoint(0.0),
            measured=None,
            telemetry_arrival_mono_ns=None,
            messages=messages,
        )

    def take_records(self) -> list[tuple[str, int, dict[str, Any]]]:
        """Records accumulated by :meth:`on_packet` since the last tick (e.g. while waiting to start)."""
        records = _built(self._pending)
        self._pending = []
        self._messages.clear()
        return records

