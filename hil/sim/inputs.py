"""The two actuator paths, each with the convention of the system it stands in for.

``HIL_ACTUATOR_CONTROLS`` (PX4 simulator style): ``controls[1]`` elevator,
normalised linearly over the aircraft file's ``[min, max]`` to ``-1..1``
(``x = min + (norm + 1) (max - min) / 2``, sign as the file: positive trailing
edge down); ``controls[3]`` throttle ``0..1``. ``flags`` bit 0
(``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``) marks a lockstep answer. ``mode``
is ignored. The last accepted values are held.

``RC_CHANNELS_OVERRIDE`` (ArduPlane MANUAL style): ``chan2_raw`` elevator,
``chan3_raw`` throttle, PWM µs; elevator ``norm = (pwm - 1500) / 500`` on the
same ``-1..1`` scale, throttle ``(pwm - 1000) / 1000``. ``0`` releases the
channel, ``UINT16_MAX`` leaves it alone; PWM outside
``[PWM_MIN_US, PWM_MAX_US]`` is rejected (``pwm_out_of_range``); values
between the accepted range and 1000/2000 are clipped to the actuator limits.
An override not refreshed within ``override_timeout_s`` of simulated time
lapses.

Both paths are accepted only from the controller's system id (others count as
``wrong_sysid``), and a message with any non-finite control is rejected whole
(``non_finite``). Per channel the command is the override while one is
active, else the last ``HIL_ACTUATOR_CONTROLS`` value, else trim.
"""

from __future__ import annotations

import math
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

from hil.sim.vehicle import Vehicle

ELEVATOR_INDEX = 1
THROTTLE_INDEX = 3
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
RELEASE = 0
LEAVE_ALONE = 65535
PWM_MIN_US = 800
PWM_MAX_US = 2200


class _Channel:
    __slots__ = ("hil", "name", "override", "override_since_us")

    def __init__(self, name: str) -> None:
        self.name = name
        self.override: float | None = None
        self.override_since_us = 0
        self.hil: float | None = None


class ControlInputs:
    """Turns accepted actuator messages into vehicle commands; counts rejections."""

    def __init__(
        self, vehicle: Vehicle, *, controller_sysid: int, override_timeout_s: float, rejected: Counter[str]
    ) -> None:
        self._vehicle = vehicle
        self._sysid = controller_sysid
        self._timeout_us = int(round(override_timeout_s * 1e6))
        self.rejected = rejected
        self._elevator = _Channel("elevator")
        self._throttle = _Channel("throttle")
        self.accepted = 0
        self.lapses = 0
        self.last_command_time_us: int | None = None

    def hil_actuator_controls(self, msg: mavlink.MAVLink_message, now_us: int) -> bool:
        """Apply one HIL_ACTUATOR_CONTROLS; True when accepted."""
        if msg.get_srcSystem() != self._sysid:
            self.rejected["wrong_sysid"] += 1
            return False
        controls = msg.controls
        if not all(map(math.isfinite, controls)):
            self.rejected["non_finite"] += 1
            return False
        self._elevator.hil = self._elevator_from_norm(controls[ELEVATOR_INDEX])
        self._throttle.hil = float(controls[THROTTLE_INDEX])
        self._apply(now_us)
        return True

    def rc_channels_override(self, msg: mavlink.MAVLink_message, now_us: int) -> bool:
        """Apply one RC_CHANNELS_OVERRIDE addressed to us; True when accepted."""
        if msg.get_srcSystem() != self._sysid:
            self.rejected["wrong_sysid"] += 1
            return False
        values = (msg.chan2_raw, msg.chan3_raw)
        if any(v not in (RELEASE, LEAVE_ALONE) and not PWM_MIN_US <= v <= PWM_MAX_US for v in values):
            self.rejected["pwm_out_of_range"] += 1
            return False
        for channel, pwm, convert in (
            (self._elevator, values[0], lambda p: self._elevator_from_norm((p - 1500.0) / 500.0)),
            (self._throttle, values[1], lambda p: (p - 1000.0) / 1000.0),
        ):
            if pwm == LEAVE_ALONE:
                continue
            if pwm == RELEASE:
                channel.override = None
            else:
                channel.override = convert(pwm)
                channel.override_since_us = now_us
        self._apply(now_us)
        return True

    def next_lapse_us(self) -> int | None:
        """Simulated time at which the earliest active override lapses."""
        times = [c.override_since_us + self._timeout_us for c in (self._elevator, self._throttle) if c.override is not None]
        return min(times) if times else None

    def check_lapse(self, now_us: int) -> list[str]:
        """Lapse overrides older than the timeout; names of the channels that lapsed."""
        lapsed = []
        for channel in (self._elevator, self._throttle):
            if channel.override is not None and now_us - channel.override_since_us >= self._timeout_us:
                channel.override = None
                lapsed.append(channel.name)
        if lapsed:
            self.lapses += len(lapsed)
            self._apply(now_us, counted=False)
        return lapsed

    def _elevator_from_norm(self, norm: float) -> float:
        signal = self._vehicle.elevator.signal
        return signal.min + (float(norm) + 1.0) * 0.5 * (signal.max - signal.min)

    def _apply(self, now_us: int, *, counted: bool = True) -> None:
        commands = {}
        for channel in (self._elevator, self._throttle):
            if channel.override is not None:
                commands[channel.name] = channel.override
            elif channel.hil is not None:
                commands[channel.name] = channel.hil
            else:
                commands[channel.name] = self._vehicle.aircraft.input(channel.name).trim
        self._vehicle.set_commands(**commands)
        if counted:
            self.accepted += 1
        self.last_command_time_us = now_us
