"""What a foreign log holds, in our names and units, before it becomes a run log.

A :class:`ForeignLog` holds

* ``telemetry``: groups of samples as the log has them (one group per source
  message, e.g. ``ATTITUDE`` or DataFlash ``ATT``), each a time array and
  columns named as ``/telemetry``'s fields (``airspeed_m_s``, ``pitch_rad``,
  ...);
* ``targets``: the autopilot's own setpoints or speed/attitude targets
  (``airspeed_m_s``, ``pitch_rad``), as far as the log has them;
* ``outputs``: the actuator commands it logged, ``elevator_norm`` (-1..1,
  positive trailing edge down, as ours) and ``throttle_norm`` (0..1);
* ``events``: mode changes, text messages, commands;
* ``raw``: for a ``.tlog``, every MAVLink frame with its direction;
* ``sources``: where each value came from, ``missing``: each value it lacks
  and why. Nothing missing is ever filled in.

Times are microseconds on the log's own clock (``clock`` says which).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The measurement and target names every reader fills or declares missing.
MEASUREMENTS = ("airspeed_m_s", "pitch_rad")
TARGETS = ("airspeed_m_s", "pitch_rad")
OUTPUTS = ("elevator_norm", "throttle_norm")


@dataclass(frozen=True)
class Series:
    """One signal: ``t_us`` (increasing) and ``value``, and where it came from (``"ATT.DesPitch"``)."""

    t_us: np.ndarray
    value: np.ndarray
    source: str

    def at(self, t_us: np.ndarray) -> np.ndarray:
        """The latest value at or before each of ``t_us`` (``NaN`` before the first sample)."""
        index = np.searchsorted(self.t_us, t_us, side="right") - 1
        out = np.full(len(t_us), np.nan)
        ok = index >= 0
        out[ok] = self.value[index[ok]]
        return out


@dataclass(frozen=True)
class TelemetryGroup:
    """Samples of one source message: ``columns`` are ``/telemetry`` field names."""

    message: str
    t_us: np.ndarray
    vehicle_time_us: np.ndarray | None
    columns: dict[str, np.ndarray]


@dataclass(frozen=True)
class Event:
    t_us: int
    name: str
    message: str


@dataclass
class ForeignLog:
    """A foreign log's content (see module docstring)."""

    format: str
    path: Path
    clock: str
    vehicle: str
    wall_ns0: int | None  # wall clock (Unix epoch ns) at the log's time 0; None: unknown
    telemetry: list[TelemetryGroup] = field(default_factory=list)
    targets: dict[str, Series] = field(default_factory=dict)
    outputs: dict[str, Series] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    raw: list[tuple[int, bool, bytes]] = field(default_factory=list)  # (t_us, sent by the vehicle, frame)
    sources: dict[str, str] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)

    def measurement(self, name: str) -> Series | None:
        """The group column ``name`` of the first group that has it, as a series."""
        for group in self.telemetry:
            if name in group.columns:
                values = group.columns[name]
                ok = np.isfinite(values)
                if ok.any():
                    return Series(group.t_us[ok], values[ok], f"{group.message}")
        return None

    def add_target(self, name: str, series: Series | None, why_missing: str) -> None:
        """Keep ``series`` as target ``name``, or say it is missing and why."""
        self._add(self.targets, f"target {name}", name, series, why_missing)

    def add_output(self, name: str, series: Series | None, why_missing: str) -> None:
        self._add(self.outputs, f"output {name}", name, series, why_missing)

    def _add(self, where: dict[str, Series], label: str, name: str, series: Series | None, why: str) -> None:
        if series is not None and len(series.t_us):
            where[name] = series
            self.sources[label] = series.source
        else:
            self.missing[label] = why

    def check_measurements(self) -> None:
        """Record in ``sources``/``missing`` where the measurements analyze and replay need come from."""
        for name in MEASUREMENTS:
            series = self.measurement(name)
            if series is None:
                self.missing[f"measurement {name}"] = "no message of the log carries it"
            else:
                self.sources[f"measurement {name}"] = series.source


def ordered(t_us: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """``t_us`` and ``columns`` sorted by time (stable), as float arrays."""
    order = np.argsort(t_us, kind="stable")
    return (np.asarray(t_us, dtype=np.int64)[order], *(np.asarray(c, dtype=float)[order] for c in columns))
