"""What a ground station asks of the vehicle: commands, parameters, stream rates.

* ``COMMAND_LONG`` -> ``COMMAND_ACK`` for every command addressed to system 1
  (or broadcast). Only the controller's system id may change the vehicle; a
  command from any other system is answered ``MAV_RESULT_DENIED`` (and counted
  as ``wrong_sysid``), except the read-only ones (:data:`READ_ONLY_COMMANDS`),
  which any system may ask: ``MAV_CMD_SET_MESSAGE_INTERVAL`` (param1 message id, param2
  interval µs; -1 stops, 0 restores the configured rate),
  ``MAV_CMD_GET_MESSAGE_INTERVAL`` (answers ``MESSAGE_INTERVAL``),
  ``MAV_CMD_REQUEST_MESSAGE`` (sends it once; also ``AUTOPILOT_VERSION``,
  as does ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES``), ``MAV_CMD_USER_1`` = the
  impulse disturbance (param1 airspeed ``e0``, param2 pitch ``e0``, model
  units·s); anything else is ``MAV_RESULT_UNSUPPORTED``.
* ``REQUEST_DATA_STREAM``: stream groups as ArduPilot's (see
  :data:`hil.sim.telemetry.DATA_STREAMS`), ``start_stop`` 0 stops.
* ``PARAM_REQUEST_LIST`` / ``PARAM_REQUEST_READ`` (from any system): the
  simulator's own read-only parameters (:func:`parameters`); ``PARAM_SET``
  from the controller is answered with the unchanged value.
* ``REQUEST_DATA_STREAM``, ``PARAM_SET`` and ``COMMAND_INT`` from any other
  system are refused without an answer (the messages have none) and counted.

In lockstep ``HIL_STATE_QUATERNION`` closes every frame; its rate cannot be
changed there (``MAV_RESULT_DENIED``). Nor can ``HEARTBEAT``'s, ever: it is
the vehicle's liveness signal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from hil.sim.config import SimConfig
from hil.sim.settings import TURBULENCE_LEVELS, VehicleSettings
from hil.sim.telemetry import DATA_STREAMS, MESSAGE_IDS, Schedule

IMPULSE_COMMAND = mavlink.MAV_CMD_USER_1
SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
_NAMES_BY_ID = {v: k for k, v in MESSAGE_IDS.items()}
#: Commands that change nothing: answered whichever system asks.
READ_ONLY_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    }
)
#: The simulator's own version in AUTOPILOT_VERSION's ``flight_sw_version`` (major, minor, patch, type 255 = release).
SOFTWARE_VERSION = (0, 1, 0, 255)


def parameters(config: SimConfig, settings: VehicleSettings, trim_airspeed_m_s: float) -> list[tuple[str, float]]:
    """The simulator's parameters (read-only), all ``MAV_PARAM_TYPE_REAL32``."""
    return [
        ("SIM_LOCKSTEP", float(config.lockstep)),
        ("SIM_SEED", float(config.seed % 2**24)),
        ("SIM_TURB", float(TURBULENCE_LEVELS.index(config.turbulence))),
        ("SIM_NOISE", float(config.sensor_noise)),
        ("SIM_LAGS", float(config.actuator_lags)),
        ("SIM_SPEEDUP", float(config.speedup)),
        ("SIM_PHYS_HZ", float(config.physics_rate_hz)),
        ("SIM_CTRL_HZ", float(config.control_rate_hz)),
        ("SIM_CTRL_SYSID", float(config.controller_sysid)),
        ("RC_OVERRIDE_TIME", float(config.override_timeout_s)),
        ("SIM_ELEV_TAU", settings.elevator_time_constant_s),
        ("SIM_THR_TAU", settings.throttle_time_constant_s),
        ("SIM_V0", trim_airspeed_m_s),
    ]


@dataclass
class Reply:
    """Messages to send in answer, telemetry to send once now, and whether the request was refused."""

    messages: list[mavlink.MAVLink_message]
    send_once: list[str]
    refused: bool = False


#: What a ground station may ask of the vehicle.
_REQUESTS = frozenset(
    {"COMMAND_LONG", "COMMAND_INT", "REQUEST_DATA_STREAM", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"}
)


def _read_only(msg: mavlink.MAVLink_message) -> bool:
    """Whether ``msg`` only asks (parameters, intervals, a message once) and changes nothing."""
    kind = msg.get_type()
    return kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ") or (
        kind == "COMMAND_LONG" and msg.command in READ_ONLY_COMMANDS
    )


class Services:
    """Answers ground-station requests; changes the telemetry schedule."""

    def __init__(
        self,
        mav: mavlink.MAVLink,
        schedule: Schedule,
        params: list[tuple[str, float]],
        *,
        lockstep: bool,
        apply_impulse: Callable[[float, float], str | None],
    ) -> None:
        self._mav = mav
        self._schedule = schedule
        self._params = params
        self._lockstep = lockstep
        self._apply_impulse = apply_impulse

    def handle(self, msg: mavlink.MAVLink_message, now_step: int, *, from_controller: bool) -> Reply | None:
        """The reply to ``msg``, or None when it asks nothing of us.

        ``from_controller``: ``msg`` comes from the controller's system id, the
        only one that may change the vehicle.
        """
        kind = msg.get_type()
        if kind not in _REQUESTS:
            return None
        ours = msg.target_system in (0, SYSTEM_ID)
        if not from_controller and not _read_only(msg):
            denied = [self._ack(msg, mavlink.MAV_RESULT_DENIED)] if kind == "COMMAND_LONG" and ours else []
            return Reply(denied, [], refused=True)
        if not ours:
            return None
        if kind == "COMMAND_LONG":
            return self._command(msg, now_step)
        if kind == "PARAM_REQUEST_LIST":
            return Reply([self._param_value(i) for i in range(len(self._params))], [])
        if kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            index = self._param_index(msg)
            return None if index is None else Reply([self._param_value(index)], [])
        if kind == "REQUEST_DATA_STREAM":
            for name in DATA_STREAMS.get(msg.req_stream_id, ()):
                if self._lockstep and name == "HIL_STATE_QUATERNION":
                    continue
                rate = float(msg.req_message_rate) if msg.start_stop else 0.0
                self._schedule.set_rate(name, rate, now_step=now_step)
        return None

    def _param_index(self, msg: mavlink.MAVLink_message) -> int | None:
        if msg.get_type() == "PARAM_REQUEST_READ" and 0 <= msg.param_index < len(self._params):
            return int(msg.param_index)
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        for i, (pname, _) in enumerate(self._params):
            if pname == name.rstrip("\x00"):
                return i
        return None

    def _param_value(self, index: int) -> mavlink.MAVLink_message:
        name, value = self._params[index]
        return self._mav.param_value_encode(
            name.encode("ascii"), value, mavlink.MAV_PARAM_TYPE_REAL32, len(self._params), index
        )

    def _autopilot_version(self) -> mavlink.MAVLink_message:
        """What this vehicle is: MAVLink 2, float parameters, message intervals; the simulator's version."""
        capabilities = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        major, minor, patch, kind = SOFTWARE_VERSION
        version = (major << 24) | (minor << 16) | (patch << 8) | kind
        return self._mav.autopilot_version_encode(
            capabilities, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, SYSTEM_ID
        )

    def _ack(self, msg: mavlink.MAVLink_message, result: int) -> mavlink.MAVLink_message:
        return self._mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _command(self, msg: mavlink.MAVLink_message, now_step: int) -> Reply:
        command = msg.command
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if command == IMPULSE_COMMAND:
            if not (math.isfinite(msg.param1) and math.isfinite(msg.param2)):
                return Reply([self._ack(msg, mavlink.MAV_RESULT_DENIED)], [])
            problem = self._apply_impulse(float(msg.param1), float(msg.param2))
            result = mavlink.MAV_RESULT_ACCEPTED if problem is None else mavlink.MAV_RESULT_DENIED
            return Reply([self._ack(msg, result)], [])
        wants_version = command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
            command == mavlink.MAV_CMD_REQUEST_MESSAGE and params[0] == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        )
        if wants_version:
            return Reply([self._ack(msg, mavlink.MAV_RESULT_ACCEPTED), self._autopilot_version()], [])
        if command in (
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
        ):
            if not all(math.isfinite(p) for p in params[:2]):
                return Reply([self._ack(msg, mavlink.MAV_RESULT_DENIED)], [])
            name = _NAMES_BY_ID.get(int(params[0]))
            if name is None:
                return Reply([self._ack(msg, mavlink.MAV_RESULT_DENIED)], [])
            if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                return Reply([self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)], [name])
            if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
                rate = self._schedule.rate_hz(name)
                interval = int(round(min(1e6 / rate, 2**31 - 1))) if rate > 0 else -1  # MESSAGE_INTERVAL is int32
                return Reply(
                    [self._ack(msg, mavlink.MAV_RESULT_ACCEPTED), self._mav.message_interval_encode(MESSAGE_IDS[name], interval)],
                    [],
                )
            if (self._lockstep and name == "HIL_STATE_QUATERNION") or name == "HEARTBEAT":  # liveness stays 1 Hz
                return Reply([self._ack(msg, mavlink.MAV_RESULT_DENIED)], [])
            interval_us = params[1]
            if interval_us == 0:
                self._schedule.reset_rate(name, now_step=now_step)
            elif interval_us < 0:
                self._schedule.set_rate(name, 0.0, now_step=now_step)
            else:
                self._schedule.set_rate(name, 1e6 / interval_us, now_step=now_step)
            return Reply([self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)], [])
        return Reply([self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)], [])
