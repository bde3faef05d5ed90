"""The vehicle protocol: what the bridge says to the vehicle and answers, besides the actuator command.

Per tick, before the command (:meth:`VehicleProtocol.packets`): a HEARTBEAT
every ``heartbeat_interval_s`` on the tick clock; SET_MESSAGE_INTERVAL requests
for the measurement's streams at the loop rate (on the first tick after the
vehicle's heartbeat, repeated each second up to three times until
acknowledged, and asked again while the heartbeat is fresh but the
measurements are not: a rebooted vehicle streams at its own rates,
:meth:`VehicleProtocol.ask_again`); the COMMAND_ACKs owed. Then the scenario's
impulse disturbances that are due (:meth:`VehicleProtocol.disturbances`).

Heard (:meth:`VehicleProtocol.on_message`): the vehicle's HEARTBEAT (from
``target_system``/``target_component``), the ACK of SET_MESSAGE_INTERVAL,
STATUSTEXT (an event), and commands addressed to the bridge from the vehicle
or the ground station ``gcs_system`` (from any other system they are counted
in ``other_system`` and ignored): ``MAV_CMD_DO_CHANGE_SPEED`` (COMMAND_LONG or
COMMAND_INT, ``param1`` = 0 airspeed, ``param2`` = m/s) moves the base
airspeed setpoint when inside the envelope and is acknowledged; any other
command is acknowledged ``UNSUPPORTED``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.encoder import FrameEncoder
from autopilot.setpoints import Setpoints
from autopilot.telemetry import TickClock, plausibility
from autopilot.tick_records import LEVEL_INFO, LEVEL_WARNING, BridgeCounters, Records

_INTERVAL_RETRIES = 3
_INTERVAL_RETRY_NS = 1_000_000_000
_NS_PER_US = 1000
_NS_PER_S = 1_000_000_000
_COMMANDS = (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT)
_USER_1_PARAMS = 7


def _no_change_speed(value: float) -> bool:
    return value in (-1.0, -2.0)


class VehicleProtocol:
    """Heartbeats, message intervals, acks, commands and disturbances with the vehicle (see the module docstring).

    Parameters
    ----------
    encoder, clock, records, counters:
        Shared with the rest of the bridge.
    setpoints, airspeed:
        What ``DO_CHANGE_SPEED`` moves, and the airspeed signal whose envelope bounds it.
    target_system, target_component, gcs_system:
        The vehicle, and the ground station whose commands are heard too.
    streams, period_ns:
        The message ids the measurement reads, and the loop period they are asked for at.
    heartbeat_interval_s:
        Between the bridge's heartbeats, on the tick clock.
    disturbances, send_disturbances:
        The scenario's impulse disturbances (``at_s``, ``e0``), and whether to
        send them (``MAV_CMD_USER_1`` to the built-in simulator) or only say they were skipped.
    """

    def __init__(
        self, *, encoder: FrameEncoder, clock: TickClock, records: Records, counters: BridgeCounters,
        setpoints: Setpoints, airspeed: Any, target_system: int, target_component: int, gcs_system: int,
        streams: Sequence[int], period_ns: int, heartbeat_interval_s: float, disturbances: Sequence[Any],
        send_disturbances: bool,
    ) -> None:
        self._encoder, self._clock, self._records, self._counters = encoder, clock, records, counters
        self._setpoints, self._airspeed = setpoints, airspeed
        self._target = (target_system, target_component)
        self._heard_from = (target_system, gcs_system)
        self._streams = tuple(streams)
        self._interval_us = float(round(period_ns / _NS_PER_US))
        self._heartbeat_interval_ns = round(heartbeat_interval_s * _NS_PER_S)
        self._disturbances = tuple(disturbances)
        self._send_disturbances = send_disturbances
        self._next_disturbance = 0
        self._next_heartbeat_ns: int | None = None
        self._interval_attempts = 0
        self._interval_acked = False
        self._next_interval_ns: int | None = None
        self._pending_acks: list[tuple[int, int, int, int]] = []
        #: Tick-clock time of the vehicle's latest heartbeat, ``None`` until one came.
        self.heartbeat_stamp_ns: int | None = None

    @property
    def vehicle_seen(self) -> bool:
        """Whether a heartbeat from the vehicle's autopilot has arrived."""
        return self.heartbeat_stamp_ns is not None

    # ------------------------------------------------------------------ heard

    def on_message(self, msg: Any, msg_id: int, arrival_mono_ns: int) -> None:
        """A valid message that is not a measurement, arrived at ``arrival_mono_ns``."""
        target_system, target_component = self._target
        source = msg.get_srcSystem()
        if msg_id in _COMMANDS:
            if source not in self._heard_from:
                self._counters.other_system += 1
            elif msg.target_system == self._encoder.system_id and msg.target_component in (
                0, self._encoder.component_id,
            ):
                self._on_command(msg, arrival_mono_ns)
            return
        if source != target_system:
            self._counters.other_system += 1
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.get_srcComponent() == target_component:
                self._counters.vehicle_heartbeats += 1
                if self.heartbeat_stamp_ns is None:
                    self._records.event(arrival_mono_ns, LEVEL_INFO, "vehicle", f"vehicle {target_system} heartbeat")
                self.heartbeat_stamp_ns = self._clock.stamp(arrival_mono_ns)
        elif msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self._interval_acked = True
        elif msg_id == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            self._records.event(arrival_mono_ns, LEVEL_INFO, "statustext", f"vehicle: {msg.text}")

    def _on_command(self, msg: Any, arrival_mono_ns: int) -> None:
        reply_to = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.command != mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self._pending_acks.append((msg.command, mavlink.MAV_RESULT_UNSUPPORTED, *reply_to))
            return
        speed_type, speed = float(msg.param1), float(msg.param2)
        signal = self._airspeed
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
            self._setpoints.set_base_airspeed(speed)
            self._counters.speed_changes += 1
            text = f"airspeed setpoint base set to {speed:g} m/s by system {reply_to[0]}"
        level = LEVEL_INFO if result == mavlink.MAV_RESULT_ACCEPTED else LEVEL_WARNING
        self._records.event(arrival_mono_ns, level, "setpoint", text)
        self._pending_acks.append((msg.command, result, *reply_to))

    # ------------------------------------------------------------------- said

    def packets(self, tick_mono_ns: int, out: list[bytes]) -> None:
        """Append the tick's heartbeat, message-interval requests and acks that are due to ``out``."""
        encoder = self._encoder
        if self._next_heartbeat_ns is None or tick_mono_ns >= self._next_heartbeat_ns:
            out.append(encoder.pack(encoder.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )))
            self._next_heartbeat_ns = tick_mono_ns + self._heartbeat_interval_ns
        if self.heartbeat_stamp_ns is not None and not self._interval_acked:
            self._interval_requests(tick_mono_ns, out)
        for command, result, system, component in self._pending_acks:
            out.append(encoder.pack(encoder.mav.command_ack_encode(command, result, 0, 0, system, component)))
        self._pending_acks.clear()

    def _interval_requests(self, tick_mono_ns: int, out: list[bytes]) -> None:
        due = self._next_interval_ns is None or tick_mono_ns >= self._next_interval_ns
        attempts = self._interval_attempts
        if not due or attempts >= _INTERVAL_RETRIES:
            return
        encoder = self._encoder
        for msg_id in self._streams:
            out.append(encoder.pack(encoder.mav.command_long_encode(
                *self._target, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, attempts, float(msg_id), self._interval_us,
                0.0, 0.0, 0.0, 0.0, 0.0,
            )))
        self._interval_attempts = attempts + 1
        self._next_interval_ns = tick_mono_ns + _INTERVAL_RETRY_NS

    def ask_again(self) -> None:
        """The vehicle is there but its measurements are not (a reboot resets the stream rates): once the requests
        were acknowledged or all sent, start them over."""
        if self._interval_acked or self._interval_attempts >= _INTERVAL_RETRIES:
            self._interval_acked = False
            self._interval_attempts = 0

    def disturbances(self, tick_mono_ns: int, flight_time_s: float, out: list[bytes]) -> None:
        """Append the scenario's impulse disturbances due by ``flight_time_s`` to ``out`` (or say they were skipped)."""
        events = self._disturbances
        while self._next_disturbance < len(events) and events[self._next_disturbance].at_s <= flight_time_s:
            e0 = list(events[self._next_disturbance].e0)
            self._next_disturbance += 1
            if self._send_disturbances:
                params = [float(v) for v in (e0 + [0.0] * _USER_1_PARAMS)[:_USER_1_PARAMS]]
                encoder = self._encoder
                impulse = encoder.mav.command_long_encode(*self._target, mavlink.MAV_CMD_USER_1, 0, *params)
                out.append(encoder.pack(impulse))
                self._records.event(tick_mono_ns, LEVEL_INFO, "disturbance", f"impulse disturbance e0 = {e0} sent")
            else:
                self._records.event(
                    tick_mono_ns, LEVEL_WARNING, "disturbance",
                    f"impulse disturbance e0 = {e0} skipped (sim_disturbances is off)",
                )
