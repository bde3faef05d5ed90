"""Telemetry samples: the freshest value of each measurement and whether to trust it.

A measurement is kept with its vehicle timestamp, its monotonic arrival time
and a *stamp* on the loop's tick clock (the arrival time in real time, the
simulated time of the latest frame in lockstep), from which its age is
computed at each tick. A value that is NaN, infinite or outside the
aircraft file's plausibility envelope ``[min, max]`` is rejected: it is kept
(so the failsafe sees that the freshest measurement is bad) but marked with
the reason. :class:`TickClock` is that tick clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_NS_PER_US = 1000


class TickClock:
    """The loop's tick clock, on which ages are measured: monotonic nanoseconds in real time; in lockstep the
    simulated time of the latest ``HIL_STATE_QUATERNION`` (``sim_time_us``, set by the telemetry reader), 0 before
    the first."""

    __slots__ = ("lockstep", "sim_time_us")

    def __init__(self, *, lockstep: bool) -> None:
        self.lockstep = lockstep
        self.sim_time_us: int | None = None

    def stamp(self, mono_ns: int) -> int:
        """The tick-clock time of monotonic instant ``mono_ns``."""
        if self.lockstep:
            return 0 if self.sim_time_us is None else self.sim_time_us * _NS_PER_US
        return mono_ns


@dataclass(frozen=True, slots=True)
class Sample:
    """One measurement as received."""

    value: float
    vehicle_time_us: int | None
    arrival_mono_ns: int
    stamp_ns: int
    reject_reason: str | None = None

    @property
    def accepted(self) -> bool:
        return self.reject_reason is None


def plausibility(value: float, lo: float, hi: float, name: str) -> str | None:
    """``None`` when ``value`` is finite and within ``[lo, hi]``, else why it is not."""
    if not math.isfinite(value):
        return f"{name} is {value!r}"
    if not lo <= value <= hi:
        return f"{name} {value:.6g} outside the envelope [{lo:.6g}, {hi:.6g}]"
    return None


def pitch_roll_from_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float]:
    """Pitch and roll (rad) of an attitude quaternion ``[w, x, y, z]`` (NED body, as MAVLink).

    Pitch positive nose up, roll positive right wing down. A quaternion with a
    non-finite component gives NaN for both (so the measurement is rejected).
    """
    if not all(math.isfinite(v) for v in q):
        return math.nan, math.nan
    w, x, y, z = q
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    return pitch, roll
