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
* ``HEARTBEAT``: a fixed-wing vehicle that introduces itself as ArduPilot
  (``MAV_AUTOPILOT_ARDUPILOTMEGA``) in ArduPlane's MANUAL mode (custom mode
  0), armed, HIL, as ArduPlane SITL does, so ground stations (MAVProxy,
  MAVSDK, QGroundControl) name its mode. It is not ArduPilot: it answers only
  what :mod:`hil.sim.services` lists.
* ``SYS_STATUS``: the sensors an airborne fixed-wing has (gyro, accelerometer,
  magnetometer, static and differential pressure, GPS, AHRS, pre-arm checks)
  present, enabled and healthy; the geofence bit healthy (not breached) and
  not present; a constant nominal battery (:data:`BATTERY_VOLTAGE_V`, 100 %,
  not simulated); ``errors_comm`` = all rejected inputs, ``errors_count1`` bad CRC,
  ``errors_count2`` garbage + truncated + bad frame, ``errors_count3`` unknown id,
  ``errors_count4`` rejected commands (wrong sysid, non-finite, PWM out of range),
  ``drop_rate_comm`` flood drops in c% of datagrams received; ``load`` the
  real-time loop's busy fraction in ‰ (0 in lockstep).
* ``EXTENDED_SYS_STATE``: in the air, not a VTOL.
* ``GPS_RAW_INT``: a 3D fix with :data:`GPS_SATELLITES` satellites at the true
  position (altitude mm MSL, ground speed cm/s, course over ground cdeg).
* ``HOME_POSITION``: the start point (the aircraft file's ``[simulator]``
  latitude, longitude and altitude).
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
    "EXTENDED_SYS_STATE",
    "GPS_RAW_INT",
    "HOME_POSITION",
    "HIL_STATE_QUATERNION",
)

#: MAVLink message id of each telemetry message.
MESSAGE_IDS: Mapping[str, int] = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in EMISSION_ORDER}

#: REQUEST_DATA_STREAM stream id -> messages it switches (ArduPilot's grouping).
DATA_STREAMS: Mapping[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT"),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("HIL_STATE_QUATERNION",),
    mavlink.MAV_DATA_STREAM_ALL: tuple(n for n in EMISSION_ORDER[1:] if n != "HOME_POSITION"),
}

UINT16_MAX = 65535
INT16_MAX = 32767
#: The constant battery SYS_STATUS reports (a 3-cell pack, full; not simulated).
BATTERY_VOLTAGE_V = 12.6
#: Satellites GPS_RAW_INT reports (a steady 3D fix).
GPS_SATELLITES = 12
#: SYS_STATUS: the sensors present, enabled and healthy.
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
#: ArduPilot-aware tools read a geofence health bit that is clear as "fence breached".
_HEALTH = _SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE
#: ArduPlane's MANUAL mode number.
MANUAL_MODE = 0


class Schedule:
    """Per-message periods in physics steps and the step each is next due."""

    __slots__ = ("_defaults", "_next", "_period", "_physics_rate_hz")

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

    def __init__(self, mav: mavlink.MAVLink, *, elevator: Signal, home: tuple[float, float, float]) -> None:
        """``home``: latitude deg, longitude deg, altitude m MSL of the start point."""
        self._mav = mav
        self._elevator = elevator
        self._home = home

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
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode, MANUAL_MODE,
            mavlink.MAV_STATE_ACTIVE,
        )

    def _sys_status(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return self._mav.sys_status_encode(
            _SENSORS, _SENSORS, _HEALTH,
            min(status["load_permille"], 1000),
            int(round(BATTERY_VOLTAGE_V * 1000.0)), -1,  # mV; current: not measured
            100,  # battery remaining %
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

    def _extended_sys_state(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return self._mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR)

    def _gps_raw_int(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        return self._mav.gps_raw_int_encode(
            state.time_us, mavlink.GPS_FIX_TYPE_3D_FIX,
            int(round(state.latitude_deg * 1e7)), int(round(state.longitude_deg * 1e7)),
            int(round(state.altitude_m * 1000.0)),
            100, 150,  # eph, epv: HDOP 1.0, VDOP 1.5
            _clip_u16(state.groundspeed_m_s * 100.0), int(round(state.course_deg * 100.0)) % 36000,
            GPS_SATELLITES,
        )

    def _home_position(self, state: VehicleState, status: Mapping[str, int]) -> mavlink.MAVLink_message:
        latitude_deg, longitude_deg, altitude_m = self._home
        return self._mav.home_position_encode(
            int(round(latitude_deg * 1e7)), int(round(longitude_deg * 1e7)), int(round(altitude_m * 1000.0)),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, state.time_us,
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
