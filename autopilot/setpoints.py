"""The setpoint the law flies: a base ``(airspeed_m_s, pitch_rad)`` plus the scenario's offsets at the flight time.

The base is the scenario's (the controller's trim where it gives none) until
a ``DO_CHANGE_SPEED`` moves the airspeed (:mod:`autopilot.vehicle_protocol`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from autopilot.errors import ConfigError
from autopilot.scenario import Scenario
from autopilot.telemetry import plausibility


class Setpoints:
    """Base + scenario offsets for the controller inputs ``inputs`` (airspeed, pitch: ``name``, ``trim``,
    ``min``, ``max``); a base outside their envelope is refused."""

    __slots__ = ("_base", "_offsets_at", "scenario")

    def __init__(self, scenario: Scenario, inputs: Sequence[Any]) -> None:
        base = [s.trim if b is None else b for s, b in zip(inputs, scenario.base, strict=True)]
        for signal, value in zip(inputs, base, strict=True):
            if reason := plausibility(value, signal.min, signal.max, f"base setpoint {signal.name}"):
                raise ConfigError(f"scenario {scenario.name}: {reason}")
        self.scenario = scenario
        self._base = base
        self._offsets_at: tuple[float, tuple[float, ...]] = (math.nan, ())

    def prepare(self, flight_time_s: float) -> None:
        """Work out the scenario's offsets at ``flight_time_s`` ahead of :meth:`at` (the result is the same without)."""
        self._offsets_at = (flight_time_s, self.scenario.offsets(flight_time_s))

    def at(self, flight_time_s: float) -> tuple[float, float]:
        """The setpoint ``(airspeed_m_s, pitch_rad)`` at ``flight_time_s``."""
        at, offsets = self._offsets_at
        if at != flight_time_s:
            offsets = self.scenario.offsets(flight_time_s)
        return (self._base[0] + offsets[0], self._base[1] + offsets[1])

    def set_base_airspeed(self, airspeed_m_s: float) -> None:
        """Move the base airspeed (checked by the caller against the envelope)."""
        self._base[0] = airspeed_m_s
