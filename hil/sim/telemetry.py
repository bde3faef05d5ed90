"""What the vehicle tells the world: the telemetry schedule and the message builders.

Rates are kept per message as a period in physics steps; a message is due at
the first physics step at or after its due time, so every sample falls on a
physics step and is stamped with that step's simulated time. Messages due at
the same step are built in :data:`EMISSION_ORDER`; ``VFR_HUD`` has no time
field of its own, its sample instant is that of the stamped messages sent with
it. Units and frames (MAVLink's):

* ``ATTITUDE``: ``time_boot_ms`` simulated ms; ``pitch`` measured rad, positive
  nose up (sensor noise/bias/delay); ``yaw`` = course rad; ``pitchspeed`` true q rad/s.
* ``VFR_HUD``: ``airspeed`` measured indicated airspeed m/s; ``groundspeed`` m/s;
  ``heading`` deg; ``throttle`` percent of the throttle *position*; ``alt`` m MSL;
  ``climb`` m/s up.
* ``GLOBAL_POSITION_INT``: lat/lon degE7, ``alt`` mm MSL, ``relative_alt`` mm
  above the start, ``vx/vy/vz`` cm/s north/east/down, ``hdg`` cdeg.
* ``HIL_STATE_QUATERNION``: true state; ``time_usec`` simulated µs; attitude
  quaternion (w, x, y, z) of roll 0, true pitch, yaw = course; speeds cm/s;
  accelerations mG (wind-axis approximation, ``gamma'`` taken as ``q``).
* ``SERVO_OUTPUT_RAW``: actuator *positions* as PWM µs, ArduPlane order
  (servo2 elevator ``1500 + 500 norm``, servo3 throttle ``1000 + 1000 t``),
  so clipping and lag are visible.
* ``SYS_STATUS``: ``errors_comm`` = all rejected inputs, ``errors_count1`` bad CRC,
  ``errors_count2`` garbage + truncated + bad frame, ``errors_count3`` unknown id,
  ``errors_count4`` rejected commands (wrong sysid, non-finite, PWM out of range),
  ``drop_rate_comm`` flood drops in c% of datagrams received; ``load`` the
  real-time loop's busy fraction in ‰ (0 in lockstep).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from design.aircraft_file import Signal
from hil.sim.vehicle import GRAVITY_M_S2, VehicleState

#: Build order of messages due at the same physics step.
EMISSION_ORDER = (
    "HEARTBEAT",
    "SYS_STATUS",
    "ATTITUDE",
    "VFR_HUD",
    "GLOBAL_POSITION_INT",
    "SERVO_OUTPUT_RAW",
    "HIL_STATE_QUATERNION",
)

#: MAVLink message id of each telemetry message.
MESSAGE_IDS: Mapping[str, int] = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in EMISSION_ORDER}

#: REQUEST_DATA_STREAM stream id -> messages it switches (ArduPilot's grouping).
DATA_STREAMS: Mapping[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS",),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("HIL_STATE_QUATERNION",),
    mavlink.MAV_DATA_STREAM_ALL: EMISSION_ORDER[1:],
}

UINT16_MAX = 65535
INT16_MAX = 32767


class Schedule:
    """Per-message periods in physics steps and the step each is next due."""

    __slots__ = ("_physics_rate_hz", "_defaults", "_period", "_next")

    def __init__(self, rates_hz: Mapping[str, float], *, physics_rate_hz: float) -> None:
        self._physics_rate_hz = physics_rate_hz
        self._defaults = dict(rates_hz)
        self._period: dict[str, float | None] = {}
        self._next: dict[str, float] = {}
        for name in EMISSION_ORDER:
            self.set_rate(name, self._defaults[name], now_step=0)

    def set_rate(self, name: str, rate_hz: float, *, now_step: int) -> None:
        """Send ``name`` at ``rate_hz`` (0 = stop), starting at ``now_step``."""
        rate_hz = min(rate_hz, self._physics_rate_hz)
        self._period[name] = self._physics_rate_hz / rate_hz if rate_hz > 0.0 else None
        self._next[name] = float(now_step)

    def reset_rate(self, name: str, *, now_step: int) -> None:
        """Back to the configured rate."""
        self.set_rate(name, self._defaults[name], now_step=now_step)

    def rate_hz(self, name: str) -> float:
        """Current rate of ``name`` in Hz (0 = off)."""
        period = self._period[name]
        return 0.0 if period is None else self._physics_rate_hz / period

    def next_due_step(self) -> int | None:
        """The earliest physics step at which something is due (None: nothing scheduled)."""
        due = [math.ceil(self._next[n] - 1e-9) for n, p in self._period.items() if p is not None]
        return min(due) if due else None

    def take_due(self, step: int, *, exclude: str | None = None) -> list[str]:
        """Messages due at ``step`` in emission order; each is rescheduled."""
        out = []
        for name in EMISSION_ORDER:
            period = self._period[name]
            if period is None or name == exclude or self._next[name] > step + 1e-9:
                continue
            out.append(name)
            following = self._next[name] + period
            self._next[name] = following if following > step + 1e-9 else float(step) + period
        return out


def elevator_norm(signal: Signal, value: float) -> float:
    """Elevator position -> ``-1..1`` over the aircraft file's ``[min, max]``."""
    return 2.0 * (value - signal.min) / (signal.max - signal.min) - 1.0


class TelemetryBuilder:
    """Builds each telemetry message from a :class:`~hil.sim.vehicle.VehicleState`."""

    def __init__(self, mav: mavlink.MAVLink, *, elevator: Signal) -> None:
        self._mav = mav
        self._elevator = elevator

    def build(self, name: str, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return getattr(self, f"_{name.lower()}")(state, status)

    def _heartbeat(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        base_mode = (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | mavlink.MAV_MODE_FLAG_HIL_ENABLED
            | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        )
        return self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, base_mode, 0, mavlink.MAV_STATE_ACTIVE
        )

    def _sys_status(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS
        )
        return self._mav.sys_status_encode(
            sensors, sensors, sensors,
            min(status["load_permille"], 1000),
            UINT16_MAX, -1,  # voltage, current: not simulated
            -1,  # battery remaining: not simulated
            min(status["drop_rate_cpercent"], 10000),
            min(status["errors_comm"], UINT16_MAX),
            min(status["errors_count1"], UINT16_MAX),
            min(status["errors_count2"], UINT16_MAX),
            min(status["errors_count3"], UINT16_MAX),
            min(status["errors_count4"], UINT16_MAX),
        )

    def _attitude(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return self._mav.attitude_encode(
            state.time_us // 1000, 0.0, state.measured_pitch_rad, _yaw_rad(state.course_deg),
            0.0, state.pitch_rate_rad_s, 0.0,
        )

    def _vfr_hud(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return self._mav.vfr_hud_encode(
            state.measured_airspeed_m_s, state.groundspeed_m_s, int(round(state.course_deg)) % 360,
            int(round(100.0 * state.throttle_norm)), state.altitude_m, state.climb_m_s,
        )

    def _global_position_int(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        vx, vy, vz = _velocity_cm_s(state)
        return self._mav.global_position_int_encode(
            state.time_us // 1000, int(round(state.latitude_deg * 1e7)), int(round(state.longitude_deg * 1e7)),
            int(round(state.altitude_m * 1000.0)), int(round(state.height_above_start_m * 1000.0)),
            vx, vy, vz, int(round(state.course_deg * 100.0)) % 36000,
        )

    def _servo_output_raw(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        elevator_pwm = int(round(1500.0 + 500.0 * elevator_norm(self._elevator, state.elevator_rad)))
        throttle_pwm = int(round(1000.0 + 1000.0 * state.throttle_norm))
        return self._mav.servo_output_raw_encode(
            state.time_us % 2**32, 0, 1500, elevator_pwm, throttle_pwm, 1500, 0, 0, 0, 0
        )

    def _hil_state_quaternion(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        half_pitch, half_yaw = 0.5 * state.pitch_rad, 0.5 * _yaw_rad(state.course_deg)
        cp, sp, cy, sy = math.cos(half_pitch), math.sin(half_pitch), math.cos(half_yaw), math.sin(half_yaw)
        quaternion = [cp * cy, -sp * sy, sp * cy, cp * sy]
        vx, vy, vz = _velocity_cm_s(state)
        g = GRAVITY_M_S2
        tangential = state.acceleration_m_s2 + g * math.sin(state.gamma_rad)
        normal = g * math.cos(state.gamma_rad) + state.airspeed_m_s * state.pitch_rate_rad_s
        return self._mav.hil_state_quaternion_encode(
            state.time_us, quaternion, 0.0, state.pitch_rate_rad_s, 0.0,
            int(round(state.latitude_deg * 1e7)), int(round(state.longitude_deg * 1e7)),
            int(round(state.altitude_m * 1000.0)), vx, vy, vz,
            _clip_u16(state.indicated_airspeed_m_s * 100.0), _clip_u16(state.airspeed_m_s * 100.0),
            _clip_i16(1000.0 * tangential / g), 0, _clip_i16(-1000.0 * normal / g),
        )


def _yaw_rad(course_deg: float) -> float:
    return math.remainder(math.radians(course_deg), 2.0 * math.pi)


def _velocity_cm_s(state: VehicleState) -> tuple[int, int, int]:
    course = math.radians(state.course_deg)
    return (
        _clip_i16(100.0 * state.groundspeed_m_s * math.cos(course)),
        _clip_i16(100.0 * state.groundspeed_m_s * math.sin(course)),
        _clip_i16(-100.0 * state.climb_m_s),
    )


def _clip_u16(value: float) -> int:
    return int(min(max(round(value), 0), UINT16_MAX))


def _clip_i16(value: float) -> int:
    return int(min(max(round(value), -INT16_MAX), INT16_MAX))
