"""Actuators as an airframe has them: position limits, first-order lag, rate limit.

Units are the aircraft file's engineering units of the input (elevator rad,
positive trailing edge down; throttle 0 idle .. 1 full). Per physics step of
``dt_s`` seconds, with command ``c`` (already clipped to ``[min, max]``)::

    target = c + (p - c) exp(-dt / tau)                 # exact first-order lag
    p     <- clip(p + clip(target - p, +-rate dt), min, max)

With the lag switched off the position *is* the clipped command, at once and
without rate limit. The plant sees the position held over the step.
"""

from __future__ import annotations

import math

from design.aircraft_file import Signal


class Actuator:
    """One actuator channel; counts the commands it had to clip."""

    __slots__ = ("_lag_factor", "_max_step", "_power_cache", "clipped_commands", "command", "position", "signal")

    def __init__(self, signal: Signal, *, time_constant_s: float, dt_s: float, lagged: bool) -> None:
        if signal.rate_limit_per_s is None:
            raise ValueError(f"actuator {signal.name!r} has no rate limit")
        self.signal = signal
        self._lag_factor = math.exp(-dt_s / time_constant_s) if lagged else None
        self._max_step = signal.rate_limit_per_s * dt_s
        self._power_cache: list[float] = []
        self.command = signal.trim
        self.position = signal.trim
        self.clipped_commands = 0

    def set_command(self, value: float) -> float:
        """Command a position (engineering units); returns the clipped command.

        The caller guarantees ``value`` is finite.
        """
        lo, hi = self.signal.min, self.signal.max
        if value < lo or value > hi:
            self.clipped_commands += 1
            value = lo if value < lo else hi
        self.command = value
        if self._lag_factor is None:
            self.position = value
        return value

    @property
    def deviation(self) -> float:
        """Position as a model-unit deviation from trim (the plant's input)."""
        return (self.position - self.signal.trim) / self.signal.per_model_unit

    def advance(self, count: int) -> list[float]:
        """Advance ``count`` physics steps; the deviation held over each step, in order.

        While the rate limit does not bind the lag has the closed form
        ``p_k = c + (p_0 - c) f^k`` (the error only shrinks, so if the first
        step is within the limit every later one is too).
        """
        trim, per_unit = self.signal.trim, self.signal.per_model_unit
        c, p = self.command, self.position
        f = self._lag_factor
        if f is None or p == c:
            return [(p - trim) / per_unit] * count
        limit = self._max_step
        error = p - c
        if abs(error) * (1.0 - f) <= limit:
            powers = self._powers(count + 1)
            self.position = c + error * powers[count]
            base, scale = (c - trim) / per_unit, error / per_unit
            return [base + scale * fk for fk in powers[:count]]
        lo, hi = self.signal.min, self.signal.max
        held = []
        for _ in range(count):
            held.append((p - trim) / per_unit)
            delta = (c - p) * (1.0 - f)
            if delta > limit:
                delta = limit
            elif delta < -limit:
                delta = -limit
            p += delta
            p = lo if p < lo else hi if p > hi else p
        self.position = p
        return held

    def _powers(self, count: int) -> list[float]:
        """``[f^0, f^1, ..., f^(count-1)]`` of the lag factor, cached."""
        if len(self._power_cache) < count:
            f = self._lag_factor
            self._power_cache = [f**k for k in range(max(count, 2 * len(self._power_cache)))]
        return self._power_cache
