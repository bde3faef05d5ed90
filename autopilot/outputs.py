"""Actuator commands on the wire: HIL_ACTUATOR_CONTROLS and RC_CHANNELS_OVERRIDE.

Pure mappings from engineering-unit commands to what each output path sends
(docs/CONTRACTS.md, "Bridge <-> simulator on the wire"), and the two paths
that send them (:class:`HilOutput`, :class:`RcOverrideOutput`, with the
wing leveller's aileron), one chosen when the bridge is built:

* ``hil``: ``controls[1]`` = elevator normalised linearly over the actuator's
  ``[min, max]`` to ``-1..1`` (sign as the aircraft file: positive trailing
  edge down), ``controls[3]`` = throttle ``0..1`` (PX4 mixer order).
* ``rc-override``: PWM microseconds on configured channels,
  piecewise linear ``-1 -> pwm_min``, ``0 -> pwm_trim``, ``+1 -> pwm_max``
  of the same normalised position, optionally reversed. On channels 1-8,
  0 releases the channel and ``UINT16_MAX`` leaves it alone; on channels
  9-18 (MAVLink 2 extension), ``UINT16_MAX - 1`` releases and 0 leaves it alone.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.config import RcChannel, RcMapping, WingLeveller
from autopilot.encoder import FrameEncoder
from hil.mavlink import codec

HIL_INDEX_ELEVATOR = 1
HIL_INDEX_THROTTLE = 3
HIL_CONTROLS = 16
HIL_FLAG_LOCKSTEP = 1  # bit 0 of HIL_ACTUATOR_CONTROLS.flags (PX4)
UINT16_MAX = 65535
RC_CHANNELS = 18


def normalised(value: float, lo: float, hi: float) -> float:
    """``2 (value - lo) / (hi - lo) - 1``: ``lo -> -1``, ``hi -> +1``."""
    return 2.0 * (value - lo) / (hi - lo) - 1.0


def throttle_normalised(throttle_norm: float) -> float:
    """Throttle ``0..1`` as the ``-1..1`` position the RC mapping takes."""
    return 2.0 * throttle_norm - 1.0


def pwm_us(norm: float, channel: RcChannel) -> int:
    """PWM microseconds for a normalised position ``-1..1`` (clipped) on ``channel``."""
    norm = -norm if channel.reversed else norm
    norm = min(1.0, max(-1.0, norm))
    if norm >= 0.0:
        value = channel.pwm_trim + norm * (channel.pwm_max - channel.pwm_trim)
    else:
        value = channel.pwm_trim + norm * (channel.pwm_trim - channel.pwm_min)
    return int(round(value))


def release_value(channel_number: int) -> int:
    """The RC_CHANNELS_OVERRIDE value that hands ``channel_number`` back to the pilot."""
    return 0 if channel_number <= 8 else UINT16_MAX - 1


def ignore_value(channel_number: int) -> int:
    """The RC_CHANNELS_OVERRIDE value that leaves ``channel_number`` alone."""
    return UINT16_MAX if channel_number <= 8 else 0


def rc_override_channels(values_by_channel: Mapping[int, int]) -> list[int]:
    """The 18 ``chanN_raw`` fields: given channels set, every other channel left alone."""
    return [values_by_channel.get(n, ignore_value(n)) for n in range(1, RC_CHANNELS + 1)]


def hil_controls(elevator_norm: float, throttle_norm: float) -> list[float]:
    """The 16 ``HIL_ACTUATOR_CONTROLS.controls`` for elevator and throttle."""
    controls = [0.0] * HIL_CONTROLS
    controls[HIL_INDEX_ELEVATOR] = elevator_norm
    controls[HIL_INDEX_THROTTLE] = throttle_norm
    return controls


def aileron_pwm(leveller: WingLeveller, channel: RcChannel, engaged: bool, roll: tuple[float, float] | None) -> int:
    """The wing leveller's aileron PWM for ``roll`` = ``(roll_rad, rollspeed_rad_s)``; released when not engaged
    or before any roll came (see :class:`autopilot.config.WingLeveller`)."""
    if not engaged or roll is None:
        return release_value(channel.channel)
    roll_rad, rate = roll
    norm = -(leveller.kp_per_rad * roll_rad + leveller.kd_per_rad_s * rate)
    norm = max(-leveller.limit_norm, min(leveller.limit_norm, norm))
    return pwm_us(norm, channel)


#: What :meth:`HilOutput.command` and :meth:`RcOverrideOutput.command` return: the packet, then what it carried
#: besides the command, for the ``/command`` record: ``(packet, elevator_norm, elevator_pwm_us, throttle_pwm_us)``
#: (a plain tuple: it is built between a measurement and its command).
Sent = tuple[bytes, float, int | None, int | None]

_HIL_ACTUATOR_CONTROLS = codec.layout_of(mavlink.MAVLink_hil_actuator_controls_message)


class HilOutput:
    """``HIL_ACTUATOR_CONTROLS`` to a simulator: armed while the law flies, the lockstep flag in lockstep.

    ``elevator`` gives the elevator's position limits ``min``/``max`` (the
    controller file's output signal) over which it is normalised.
    """

    kind = "hil"
    #: What the vehicle is given when the law is not flying, and at the end of a run (for the events).
    released = "trim"
    stopped = "trim commanded"

    def __init__(self, encoder: FrameEncoder, elevator: Any, *, lockstep: bool) -> None:
        self._encoder = encoder
        self._lo, self._hi = elevator.min, elevator.max
        self._flags = HIL_FLAG_LOCKSTEP if lockstep else 0

    def command(
        self, elevator: float, throttle: float, engaged: bool, sim_time_us: int | None, flight_time_s: float,
        roll: tuple[float, float] | None,
    ) -> Sent:
        """The tick's packet for ``(elevator_rad, throttle_norm)``, stamped with the simulator's time
        (``flight_time_s`` before any frame came); ``roll`` is not used on this path."""
        elevator_norm = normalised(elevator, self._lo, self._hi)
        time_usec = sim_time_us if sim_time_us is not None else int(round(flight_time_s * 1e6))
        packet = self._encoder.pack_fields(
            _HIL_ACTUATOR_CONTROLS,
            time_usec,
            hil_controls(elevator_norm, throttle),
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if engaged else 0,
            self._flags,
        )
        return packet, elevator_norm, None, None

    def stop(self, elevator: float, throttle: float, sim_time_us: int | None) -> bytes:
        """The last packet of a run: ``(elevator_rad, throttle_norm)`` (trim), disarmed."""
        encoder = self._encoder
        controls = hil_controls(normalised(elevator, self._lo, self._hi), throttle)
        time_usec = sim_time_us if sim_time_us is not None else 0
        return encoder.pack(encoder.mav.hil_actuator_controls_encode(time_usec, controls, 0, self._flags))


class RcOverrideOutput:
    """``RC_CHANNELS_OVERRIDE`` to a flight controller: PWM on the mapped channels while the law flies, released
    otherwise; the wing leveller's aileron too when it is enabled."""

    kind = "rc-override"
    released = stopped = "override released"

    def __init__(
        self, encoder: FrameEncoder, elevator: Any, *, rc: RcMapping, wing_leveller: WingLeveller,
        target_system: int, target_component: int,
    ) -> None:
        self._encoder = encoder
        self._lo, self._hi = elevator.min, elevator.max
        self._rc = rc
        self._leveller = wing_leveller if wing_leveller.enabled else None
        self._target = (target_system, target_component)

    def command(
        self, elevator: float, throttle: float, engaged: bool, sim_time_us: int | None, flight_time_s: float,
        roll: tuple[float, float] | None,
    ) -> Sent:
        """The tick's packet for ``(elevator_rad, throttle_norm)``; ``roll`` = ``(roll_rad, rollspeed_rad_s)`` for
        the wing leveller (``None`` before any came); the times are not used on this path."""
        rc = self._rc
        elevator_norm = normalised(elevator, self._lo, self._hi)
        if engaged:
            elevator_pwm = pwm_us(elevator_norm, rc.elevator)
            throttle_pwm = pwm_us(throttle_normalised(throttle), rc.throttle)
            values = {rc.elevator.channel: elevator_pwm, rc.throttle.channel: throttle_pwm}
        else:
            elevator_pwm = throttle_pwm = 0
            values = {rc.elevator.channel: release_value(rc.elevator.channel),
                      rc.throttle.channel: release_value(rc.throttle.channel)}
        if self._leveller is not None:
            values[rc.aileron.channel] = aileron_pwm(self._leveller, rc.aileron, engaged, roll)
        encoder = self._encoder
        packet = encoder.pack(encoder.mav.rc_channels_override_encode(*self._target, *rc_override_channels(values)))
        return packet, elevator_norm, elevator_pwm, throttle_pwm

    def stop(self, elevator: float, throttle: float, sim_time_us: int | None) -> bytes:
        """The last packet of a run: every channel the bridge drove released."""
        rc = self._rc
        channels = [rc.elevator.channel, rc.throttle.channel]
        if self._leveller is not None:
            channels.append(rc.aileron.channel)
        encoder = self._encoder
        values = rc_override_channels({n: release_value(n) for n in channels})
        return encoder.pack(encoder.mav.rc_channels_override_encode(*self._target, *values))
