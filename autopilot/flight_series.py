"""What a flight did, tick by tick: :class:`FlightSeries` (bounded, preallocated) and :class:`FlightResult`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.bridge import TickOutput

#: Per-tick fields of :class:`FlightSeries` and their dtypes.
SERIES_FIELDS: dict[str, str] = {
    "flight_time_s": "f8",
    "tick_mono_ns": "i8",
    "setpoint_airspeed_m_s": "f8",
    "setpoint_pitch_rad": "f8",
    "measured_airspeed_m_s": "f8",
    "measured_pitch_rad": "f8",
    "elevator_rad": "f8",
    "throttle_norm": "f8",
    "elevator_unlimited_rad": "f8",
    "throttle_unlimited_norm": "f8",
    "elevator_saturated": "?",
    "throttle_saturated": "?",
    "engaged": "?",
    "lateness_us": "f8",
    "compute_us": "f8",
    "telemetry_to_command_us": "f8",
    "overruns": "i8",
    "early": "?",
}
#: Default bound of a flight's series: one hour at 100 Hz (about 47 MB).
DEFAULT_MAX_SERIES_TICKS = 360_000


class FlightSeries:
    """Per-tick values of a flight for the summary, in preallocated arrays (a ring).

    Memory is bounded and taken up front: ``capacity`` rows of every field
    in :data:`SERIES_FIELDS` are allocated *and touched* at construction, so
    the loop never allocates for them and the process does not grow while
    it flies. A flight longer than ``capacity`` ticks keeps the most recent
    ``capacity`` (``wrapped`` is then true and the summary covers only them).
    Each field reads as a numpy array in time order, e.g. ``series.engaged``.
    ``events`` holds ``(mono_ns, name, level, message)`` of every event.
    """

    __slots__ = ("_arrays", "capacity", "events", "ticks")

    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        self.ticks = 0
        self._arrays = {name: np.zeros(self.capacity, dtype=dtype) for name, dtype in SERIES_FIELDS.items()}
        for array_ in self._arrays.values():
            array_.fill(0)
        self.events: list[tuple[int, str, int, str]] = []

    @property
    def wrapped(self) -> bool:
        return self.ticks > self.capacity

    def __len__(self) -> int:
        return min(self.ticks, self.capacity)

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            array_ = object.__getattribute__(self, "_arrays")[name]
        except KeyError:
            raise AttributeError(name) from None
        if self.ticks <= self.capacity:
            return array_[: self.ticks]
        split = self.ticks % self.capacity
        return np.concatenate((array_[split:], array_[:split]))

    def add(
        self, out: TickOutput, lateness_us: float, compute_us: float, t2c_us: float, overruns: int, early: bool = False
    ) -> None:
        i = self.ticks % self.capacity
        a = self._arrays
        measured = out.measured if out.measured is not None else (math.nan, math.nan)
        a["flight_time_s"][i] = out.flight_time_s
        a["tick_mono_ns"][i] = out.tick_mono_ns
        a["setpoint_airspeed_m_s"][i], a["setpoint_pitch_rad"][i] = out.setpoint
        a["measured_airspeed_m_s"][i], a["measured_pitch_rad"][i] = measured
        a["elevator_rad"][i], a["throttle_norm"][i] = out.command
        a["elevator_unlimited_rad"][i], a["throttle_unlimited_norm"][i] = out.unlimited
        a["elevator_saturated"][i], a["throttle_saturated"][i] = out.saturated
        a["engaged"][i] = out.engaged
        a["lateness_us"][i] = lateness_us
        a["compute_us"][i] = compute_us
        a["telemetry_to_command_us"][i] = t2c_us
        a["overruns"][i] = overruns
        a["early"][i] = early
        self.ticks += 1
        self.add_events(out)

    def add_events(self, out: TickOutput) -> None:
        for topic, mono_ns, payload in out.records:
            if topic == "/events":
                self.events.append((mono_ns, payload["name"], payload["level"], payload["message"]))


@dataclass
class FlightResult:
    """What a flight did: ticks, timing, why it ended, the series.

    ``achieved_rate_hz`` is ticks per second of the monotonic clock between
    the first and last tick (in lockstep, frames flown per wall-clock second);
    in real time with ``align_to_telemetry``, from ``aligned_at_tick`` (the
    first tick on the delayed grid, see :class:`~autopilot.timing.PhaseAligner`)
    to the last, since the delay is a deliberate phase step, not drift.
    ``alignments`` counts them (more than one when the telemetry's phase
    moved in flight; ``aligned_at_tick`` is then the latest).
    """

    ticks: int
    overruns: int
    wall_s: float
    flight_time_s: float
    achieved_rate_hz: float
    ended: str
    series: FlightSeries
    lockstep: bool
    aligned_at_tick: int | None = None
    alignments: int = 0
