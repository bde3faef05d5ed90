"""What the Rerun converter keeps of a flight beyond its rows: setpoint changes, tracking errors, scales.

:class:`FlightTrack` is fed the tick records' values by
``logs/rerun_convert.py``. It finds the setpoint changes (a *change* of a
channel starts at a tick whose setpoint differs from the previous tick's by
more than ``step_tolerance`` and lasts while it keeps changing, so a ramp is
one change, as ``logs/analysis.py`` counts transitions), gives flown −
setpoint per tick and, at the end, flown − design-predicted, the step
metrics measured | predicted (``logs.analysis.step_metrics``) as markdown,
and the scales a finished recording's layout opens on
(:class:`logs.rerun_layout.FinishedFlight`). Nothing here imports ``rerun``.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from logs import rerun_layout as lay
from logs.analysis import step_metrics
from logs.rerun_design import OutputLimits

#: (name, unit, tracking panel) of the two channels, in setpoint order.
CHANNELS = (("airspeed", "m/s", lay.AIRSPEED), ("pitch", "rad", lay.PITCH))
#: Smallest y span a panel opens on, so coupling of 1e-5 rad is not blown up to a full panel.
MIN_SPAN = {
    lay.AIRSPEED: 0.2,
    lay.PITCH: 0.005,
    lay.AIRSPEED_ERROR: 0.02,
    lay.PITCH_ERROR: 0.0005,
    lay.ELEVATOR: 0.005,
    lay.THROTTLE: 0.02,
}
#: Members of each panel whose data set its y range (limits are left out: they would flatten the data).
RANGE_MEMBERS = {
    lay.AIRSPEED: (lay.AIRSPEED_MEASURED, lay.AIRSPEED_PREDICTED, lay.AIRSPEED_SETPOINT),
    lay.PITCH: (lay.PITCH_MEASURED, lay.PITCH_PREDICTED, lay.PITCH_SETPOINT),
    lay.AIRSPEED_ERROR: (lay.AIRSPEED_ERROR_PREDICTED, lay.AIRSPEED_ERROR_SETPOINT),
    lay.PITCH_ERROR: (lay.PITCH_ERROR_PREDICTED, lay.PITCH_ERROR_SETPOINT),
    lay.ELEVATOR: (lay.ELEVATOR_COMMANDED, lay.ELEVATOR_REQUESTED, lay.ELEVATOR_ACTUAL),
    lay.THROTTLE: (lay.THROTTLE_COMMANDED, lay.THROTTLE_REQUESTED, lay.THROTTLE_ACTUAL),
}
#: The step metrics shown (``logs.analysis.step_metrics`` keys, format) and the summary's row labels.
_SUMMARY_METRICS = (
    ("rise_time_s", ".2f"),
    ("overshoot_pct", ".1f"),
    ("settling_time_s", ".2f"),
    ("steady_state_error", ".2e"),
)
_SUMMARY_ROWS = ("step", "rise s", "overshoot %", "settle 2% s", "ss error")
#: Share of a panel's height kept free above the data for the legend (top left).
LEGEND_HEADROOM = 0.1


@dataclass(frozen=True)
class SetpointChange:
    """A setpoint change of ``channel`` starting at ``t_s``, from ``r0`` to ``r1``, over ``duration_s`` (0: a step)."""

    channel: int
    t_s: float
    r0: float
    r1: float
    duration_s: float

    def text(self) -> str:
        name, unit, _ = CHANNELS[self.channel]
        kind = "step" if self.duration_s == 0.0 else f"ramp over {self.duration_s:.2f} s"
        degrees = f" ({math.degrees(self.r0):.2f}° → {math.degrees(self.r1):.2f}°)" if unit == "rad" else ""
        return f"[setpoint] {name} {self.r0:.4f} → {self.r1:.4f} {unit}{degrees}, {kind}"


class FlightTrack:
    """Per-tick setpoints and measurements, value ranges per entity, timing samples; one thread owns it."""

    def __init__(self, *, step_tolerance: float = 1e-9) -> None:
        self._tolerance = step_tolerance
        self._previous: list[float | None] = [None, None]
        self._open: list[tuple[float, float, float] | None] = [None, None]  # (start t, r0, last change t)
        self._tick_setpoint: tuple[int, float, float] | None = None
        self.changes: list[SetpointChange] = []
        self.disturbances_s: list[float] = []
        self._sp_t, self._sp = array("d"), (array("d"), array("d"))
        self._meas_tick, self._sp_tick = array("q"), array("q")
        self._meas = (array("d"), array("d"))
        self._late, self._t2c = array("d"), array("d")
        self._ranges: dict[str, tuple[float, float]] = {}
        self._first_tick: tuple[int, float] | None = None
        self._period_s: float | None = None
        self.end_s = 0.0

    def setpoint(self, tick: int, t: float, airspeed: float, pitch: float) -> list[SetpointChange]:
        """Take a tick's setpoint; returns the changes that ended at this tick."""
        self._tick(tick, t)
        self._tick_setpoint = (tick, airspeed, pitch)
        self._sp_tick.append(tick)
        self._sp_t.append(t)
        ended = []
        for j, value in enumerate((airspeed, pitch)):
            self._sp[j].append(value)
            previous, current = self._previous[j], self._open[j]
            if previous is not None and abs(value - previous) > self._tolerance:
                self._open[j] = (t, previous, t) if current is None else (current[0], current[1], t)
            elif current is not None:
                ended.append(self._close(j, previous))
            self._previous[j] = value
        return ended

    def _close(self, j: int, r1: float | None) -> SetpointChange:
        start, r0, last = self._open[j]  # type: ignore[misc]
        self._open[j] = None
        change = SetpointChange(j, start, r0, float(r1 if r1 is not None else r0), last - start)
        self.changes.append(change)
        return change

    def end(self) -> list[SetpointChange]:
        """The changes still open at the end of the flight."""
        return [self._close(j, self._previous[j]) for j in range(2) if self._open[j] is not None]

    def measured(self, tick: int, t: float, airspeed: float | None, pitch: float | None) -> tuple[float | None, ...]:
        """Take a tick's measurement; returns flown − setpoint per channel (``None`` where unknown)."""
        self._tick(tick, t)
        values = (airspeed, pitch)
        for j, value in enumerate(values):
            self._meas[j].append(math.nan if value is None else float(value))
        self._meas_tick.append(tick)
        sp = self._tick_setpoint
        if sp is None or sp[0] != tick:
            return (None, None)
        return tuple(None if v is None else float(v) - s for v, s in zip(values, sp[1:], strict=True))

    def last_measured(self) -> tuple[float, float] | None:
        if not self._meas_tick:
            return None
        return self._meas[0][-1], self._meas[1][-1]

    def timing(self, lateness_us: float, telemetry_to_command_us: float | None) -> None:
        self._late.append(float(lateness_us))
        if telemetry_to_command_us is not None:
            self._t2c.append(float(telemetry_to_command_us))

    def _tick(self, tick: int, t: float) -> None:
        self.end_s = max(self.end_s, t)
        if self._first_tick is None:
            self._first_tick = (tick, t)
        elif self._period_s is None and tick > self._first_tick[0]:
            self._period_s = (t - self._first_tick[1]) / (tick - self._first_tick[0])

    @property
    def period_s(self) -> float | None:
        """The tick period, from the first two ticks seen (``None`` before)."""
        return self._period_s

    def extend(self, path: str, values: np.ndarray) -> None:
        """Widen ``path``'s known value range by ``values`` (NaN ignored)."""
        finite = values[np.isfinite(values)]
        if finite.size:
            low, high = float(finite.min()), float(finite.max())
            old = self._ranges.get(path)
            self._ranges[path] = (low, high) if old is None else (min(old[0], low), max(old[1], high))

    def flown_minus_predicted(self, predicted: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(flight_time_s, [airspeed, pitch] flown − predicted)`` at the setpoint ticks that were measured."""
        sp_tick, meas_tick = np.asarray(self._sp_tick), np.asarray(self._meas_tick)
        k = np.clip(np.searchsorted(meas_tick, sp_tick), 0, max(len(meas_tick) - 1, 0))
        found = (len(meas_tick) > 0) & (meas_tick[k] == sp_tick) if len(meas_tick) else np.zeros(len(sp_tick), bool)
        errors = [np.asarray(self._meas[j])[k][found] - np.asarray(predicted[j])[found] for j in range(2)]
        return np.asarray(self._sp_t)[found], errors

    def summary_markdown(self, predicted: tuple[np.ndarray, np.ndarray] | None) -> str:
        """The step metrics of every setpoint change, measured | predicted, as a markdown table.

        One column per change (they are few, the metrics many), so the table fits a narrow panel.
        """
        changes = sorted(self.changes, key=lambda c: (c.t_s, c.channel))
        if not changes:
            return "No setpoint changes in this flight."
        columns = [self._step_column(change, predicted) for change in changes]
        header = ["| |", *(f" {CHANNELS[c.channel][0]} {c.t_s:.2f} s |" for c in changes)]
        rows = ["".join(header), "| --- |" + " ---: |" * len(changes)]
        for i, label in enumerate(_SUMMARY_ROWS):
            rows.append(f"| {label} |" + "".join(f" {column[i]} |" for column in columns))
        rows.append("")
        rows.append("measured \\| predicted (design: no lags, no limits)")
        return "\n".join(rows)

    def _step_column(self, change: SetpointChange, predicted: tuple[np.ndarray, np.ndarray] | None) -> list[str]:
        t = np.asarray(self._sp_t)
        sp_tick, meas_tick = np.asarray(self._sp_tick), np.asarray(self._meas_tick)
        k = np.clip(np.searchsorted(meas_tick, sp_tick), 0, max(len(meas_tick) - 1, 0))
        later = [c for c in sorted({c.t_s for c in self.changes} | set(self.disturbances_s)) if c > change.t_s]
        window = (t >= change.t_s) & (t < (later[0] if later else math.inf))
        measured = step_metrics(t[window], np.asarray(self._meas[change.channel])[k][window], change.r0, change.r1)
        pred = {}
        if predicted is not None:
            pred = step_metrics(t[window], np.asarray(predicted[change.channel])[window], change.r0, change.r1)
        unit = CHANNELS[change.channel][1]
        cells = [f"{change.r0:.4g}→{change.r1:.4g} {unit}"]
        for key, spec in _SUMMARY_METRICS:
            cells.append(f"{_num(measured[key], spec)} \\| {_num(pred.get(key), spec)}")
        return cells

    def finished(self, limits: OutputLimits | None) -> lay.FinishedFlight:
        """The y ranges and title notes a finished recording opens on."""
        ranges, notes = {}, {}
        for origin, members in RANGE_MEMBERS.items():
            spans = [self._ranges[m] for m in members if m in self._ranges]
            if spans:
                low, high = min(s[0] for s in spans), max(s[1] for s in spans)
                ranges[origin] = _padded(low, high, MIN_SPAN[origin])
        for origin in (lay.PITCH, lay.ELEVATOR):
            if origin in ranges:
                low, high = self._data_span(RANGE_MEMBERS[origin])
                notes[origin] = f"{low:.4f}…{high:.4f} rad = {math.degrees(low):.2f}…{math.degrees(high):.2f}°"
        if limits is not None:
            notes[lay.ELEVATOR] = _limit_note(
                notes.get(lay.ELEVATOR),
                limits.elevator_min_rad,
                limits.elevator_max_rad,
                limits.elevator_rate_per_s,
                "rad",
            )
            notes[lay.THROTTLE] = _limit_note(
                None, limits.throttle_min_norm, limits.throttle_max_norm, limits.throttle_rate_per_s, ""
            )
        timing = self._timing_range()
        if timing is not None:
            ranges[lay.TIMING], notes[lay.TIMING] = timing
        return lay.FinishedFlight(end_s=self.end_s, ranges=ranges, notes=notes)

    def _data_span(self, members: tuple[str, ...]) -> tuple[float, float]:
        spans = [self._ranges[m] for m in members if m in self._ranges]
        return min(s[0] for s in spans), max(s[1] for s in spans)

    def _timing_range(self) -> tuple[tuple[float, float], str] | None:
        """0 to above the tick period and the 99th percentile, so one stop spike does not flatten the rest."""
        samples = np.concatenate([np.asarray(self._late), np.asarray(self._t2c)])
        if samples.size == 0 or self._period_s is None:
            return None
        period_us = self._period_s * 1e6
        p99, peak = float(np.percentile(samples, 99.0)), float(samples.max())
        top = max(1.3 * period_us, p99) * (1.0 + LEGEND_HEADROOM)
        clipped = f"; max {peak:.0f} µs off scale" if peak > top else ""
        return (0.0, top), f"tick period {period_us:.0f} µs (red); p99 {p99:.0f} µs{clipped}"


def _padded(low: float, high: float, min_span: float) -> tuple[float, float]:
    span = max(high - low, min_span)
    middle = 0.5 * (low + high)
    low, high = middle - 0.5 * span, middle + 0.5 * span
    return low - 0.08 * span, high + LEGEND_HEADROOM * span


def _limit_note(before: str | None, low: float, high: float, rate: float | None, unit: str) -> str:
    per_s = f"{unit}/s" if unit else "/s"
    rate_text = f", rate {rate:g} {per_s}" if rate is not None else ""
    limits = f"limits {low:g}…{high:g} {unit}".rstrip() + rate_text + "; × held"
    return f"{before}; {limits}" if before else limits


def _num(value: float | None, spec: str) -> str:
    return "–" if value is None else format(value, spec)
