"""Where each signal of a run lives in a Rerun recording, how it is drawn, and the default layout.

The live sink (``logs/rerun_live.py``) and the log converter
(``logs/rerun_log.py``) both write through ``logs/rerun_convert.py``, so a
run looks the same whether it is watched as it flies or opened afterwards
from its MCAP file. The entity paths below are that shared vocabulary; their
values are in the units their names carry (the units of ``logs/channels.py``).

Every time-varying value is on one timeline, :data:`TIMELINE`
(``flight_time``, a duration in seconds since engage on the tick clock).

Drawing order. Rerun draws (and lists in the legend) the series of a view in
the order of their entity paths, so the leaf names below are chosen for that
order and the widths shrink along it (:data:`SERIES`): a series drawn later
is thinner than the ones under it, so where two coincide (measured and true
with noise off, commanded and requested off the limits) both stay visible.
Colours are of middle lightness (they read on the viewer's dark and light
themes): measured blue, design-predicted orange, setpoint grey, simulator
truth a thin green on top.

3D frame (:data:`WORLD`): right-handed, x forward along the distance flown
(m), y to the left, z up (altitude above mean sea level, m). The aircraft body
is pitched about the y axis, positive nose up (the x axis turns towards +z).
The 3D view is on the layout's second tab, not in the default one.

This module imports ``rerun`` only inside the blueprint functions, so the
paths can be used without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

#: The one timeline: seconds since engage, from the tick records' ``flight_time_s``.
TIMELINE = "flight_time"
#: Application id the viewer groups recordings under.
APPLICATION_ID = "hil-autopilot"

# Tracking: what the loop measured, what the design predicts, what it was asked
# for, and (built-in simulator only) the truth; markers at setpoint changes and
# disturbances. Leaf names in drawing order (see the module docstring).
AIRSPEED = "tracking/airspeed_m_s"
AIRSPEED_MEASURED = f"{AIRSPEED}/measured"
AIRSPEED_MARKS = f"{AIRSPEED}/marks"
AIRSPEED_PREDICTED = f"{AIRSPEED}/predicted"
AIRSPEED_SETPOINT = f"{AIRSPEED}/setpoint"
AIRSPEED_TRUE = f"{AIRSPEED}/true"

PITCH = "tracking/pitch_rad"
PITCH_MEASURED = f"{PITCH}/measured"
PITCH_MARKS = f"{PITCH}/marks"
PITCH_PREDICTED = f"{PITCH}/predicted"
PITCH_SETPOINT = f"{PITCH}/setpoint"
PITCH_TRUE = f"{PITCH}/true"

# Tracking error per channel: flown - design-predicted, flown - setpoint.
AIRSPEED_ERROR = "error/airspeed_m_s"
AIRSPEED_ERROR_PREDICTED = f"{AIRSPEED_ERROR}/flown_minus_predicted"
AIRSPEED_ERROR_SETPOINT = f"{AIRSPEED_ERROR}/flown_minus_setpoint"
PITCH_ERROR = "error/pitch_rad"
PITCH_ERROR_PREDICTED = f"{PITCH_ERROR}/flown_minus_predicted"
PITCH_ERROR_SETPOINT = f"{PITCH_ERROR}/flown_minus_setpoint"

# Actuators: the command sent, the limits, the controller's request before
# limits, the ticks where a position or rate limit held the command (markers
# at the command), and what the vehicle reports back where it does (throttle:
# VFR_HUD; elevator: SERVO_OUTPUT_RAW servo2 read as 1500 + 500 norm over the
# limits, the built-in simulator's convention, docs/CONTRACTS.md).
ELEVATOR = "actuators/elevator_rad"
ELEVATOR_COMMANDED = f"{ELEVATOR}/commanded"
ELEVATOR_MAX = f"{ELEVATOR}/max"
ELEVATOR_MIN = f"{ELEVATOR}/min"
ELEVATOR_REQUESTED = f"{ELEVATOR}/requested"
ELEVATOR_SATURATED = f"{ELEVATOR}/saturated"
ELEVATOR_ACTUAL = f"{ELEVATOR}/vehicle"

THROTTLE = "actuators/throttle_norm"
THROTTLE_COMMANDED = f"{THROTTLE}/commanded"
THROTTLE_MAX = f"{THROTTLE}/max"
THROTTLE_MIN = f"{THROTTLE}/min"
THROTTLE_REQUESTED = f"{THROTTLE}/requested"
THROTTLE_SATURATED = f"{THROTTLE}/saturated"
THROTTLE_ACTUAL = f"{THROTTLE}/vehicle"

# Loop timing, microseconds: the tick period (the deadline lateness is judged
# against), wake lateness, telemetry to command, compute; and the running
# count of missed ticks.
TIMING = "timing/us"
TIMING_COMPUTE = f"{TIMING}/compute"
TIMING_DEADLINE = f"{TIMING}/deadline"
TIMING_LATENESS = f"{TIMING}/lateness"
TIMING_TELEMETRY_TO_COMMAND = f"{TIMING}/telemetry_to_command"
TIMING_OVERRUNS = "timing/overruns"

#: Engage, setpoint changes, disturbances, failsafe, rejected input, errors:
#: a text log on the flight-time axis.
EVENTS = "events"
#: Setpoint changes, in the same table (a child of :data:`EVENTS`), apart from the logged events.
SETPOINT_EVENTS = f"{EVENTS}/setpoint"
#: The step metrics, measured | design-predicted, as a markdown document (finished runs).
SUMMARY = "summary"

# The built-in simulator's true state, beyond airspeed and pitch.
SIM_ALTITUDE = "sim/altitude_m"
SIM_PITCH_RATE = "sim/pitch_rate_rad_s"

# 3D: the aircraft body posed by its reported attitude and position, and the path flown.
WORLD = "world"
AIRCRAFT = f"{WORLD}/aircraft"
PATH = f"{WORLD}/path"

_MEASURED = (30, 136, 229, 255)
_PREDICTED = (255, 145, 0, 255)
_SETPOINT = (158, 158, 158, 255)
_TRUE = (76, 175, 80, 255)
_REQUESTED = (171, 71, 188, 255)
_LIMIT = (229, 57, 53, 255)
_MARK = (253, 216, 53, 255)


@dataclass(frozen=True)
class Style:
    """How one series is drawn: legend ``name``, RGBA ``color``, line ``width`` (or marker size) in points."""

    name: str
    color: tuple[int, int, int, int]
    width: float


#: Every line series, in drawing order within its view (entity path order).
SERIES: dict[str, Style] = {
    AIRSPEED_MEASURED: Style("measured", _MEASURED, 3.5),
    AIRSPEED_PREDICTED: Style("predicted", _PREDICTED, 2.5),
    AIRSPEED_SETPOINT: Style("setpoint", _SETPOINT, 1.5),
    AIRSPEED_TRUE: Style("true (sim)", _TRUE, 1.0),
    PITCH_MEASURED: Style("measured", _MEASURED, 3.5),
    PITCH_PREDICTED: Style("predicted", _PREDICTED, 2.5),
    PITCH_SETPOINT: Style("setpoint", _SETPOINT, 1.5),
    PITCH_TRUE: Style("true (sim)", _TRUE, 1.0),
    AIRSPEED_ERROR_PREDICTED: Style("flown − predicted", _PREDICTED, 2.5),
    AIRSPEED_ERROR_SETPOINT: Style("flown − setpoint", _SETPOINT, 1.5),
    PITCH_ERROR_PREDICTED: Style("flown − predicted", _PREDICTED, 2.5),
    PITCH_ERROR_SETPOINT: Style("flown − setpoint", _SETPOINT, 1.5),
    ELEVATOR_COMMANDED: Style("commanded", _MEASURED, 3.5),
    ELEVATOR_MAX: Style("max", _LIMIT, 1.0),
    ELEVATOR_MIN: Style("min", _LIMIT, 1.0),
    ELEVATOR_REQUESTED: Style("requested", _REQUESTED, 1.5),
    ELEVATOR_ACTUAL: Style("vehicle (servo2)", _TRUE, 1.0),
    THROTTLE_COMMANDED: Style("commanded", _MEASURED, 3.5),
    THROTTLE_MAX: Style("max", _LIMIT, 1.0),
    THROTTLE_MIN: Style("min", _LIMIT, 1.0),
    THROTTLE_REQUESTED: Style("requested", _REQUESTED, 1.5),
    THROTTLE_ACTUAL: Style("vehicle (HUD)", _TRUE, 1.0),
    TIMING_COMPUTE: Style("compute", _PREDICTED, 3.5),
    TIMING_DEADLINE: Style("tick period", _LIMIT, 1.0),
    TIMING_LATENESS: Style("wake lateness", _MEASURED, 2.5),
    TIMING_TELEMETRY_TO_COMMAND: Style("telemetry→command", _REQUESTED, 1.0),
    TIMING_OVERRUNS: Style("ticks missed", _LIMIT, 1.5),
    SIM_ALTITUDE: Style("altitude (sim)", _TRUE, 1.5),
    SIM_PITCH_RATE: Style("pitch rate (sim)", _TRUE, 1.5),
}

#: Series drawn as markers rather than lines (marker size in points).
MARKERS: dict[str, Style] = {
    AIRSPEED_MARKS: Style("step / disturbance", _MARK, 6.0),
    PITCH_MARKS: Style("step / disturbance", _MARK, 6.0),
    ELEVATOR_SATURATED: Style("held by a limit", _LIMIT, 4.0),
    THROTTLE_SATURATED: Style("held by a limit", _LIMIT, 4.0),
}

#: Legend names and colours, kept for readers of the older names.
SERIES_NAMES: dict[str, str] = {path: style.name for path, style in SERIES.items()}
MARKER_NAMES: dict[str, str] = {path: style.name for path, style in MARKERS.items()}
COLORS: dict[str, tuple[int, int, int, int]] = {
    path: style.color for path, style in (*SERIES.items(), *MARKERS.items())
}

#: Aircraft body drawn in 3D: half length, half span, half height (m).
AIRCRAFT_HALF_SIZES_M = (20.0, 15.0, 2.5)

#: Seconds of flight a live view shows, ending at the newest tick.
LIVE_WINDOW_S = 60.0

#: The time-series panels of the default tab: origin -> title (units).
PANELS: dict[str, str] = {
    AIRSPEED: "Airspeed (m/s)",
    PITCH: "Pitch (rad, + nose up)",
    AIRSPEED_ERROR: "Airspeed error (m/s)",
    PITCH_ERROR: "Pitch error (rad)",
    ELEVATOR: "Elevator (rad, + t.e. down)",
    THROTTLE: "Throttle (0..1)",
    TIMING: "Loop timing (µs)",
}
#: Degrees beside radians in a live view's titles (a finished one gives the flown range in both).
LIVE_NOTES: dict[str, str] = {
    PITCH: "0.01 rad = 0.573°",
    PITCH_ERROR: "0.001 rad = 0.057°",
    ELEVATOR: "0.01 rad = 0.573°",
}
#: Share of the flight added before engage on a finished view's time axis: the legends
#: (top left) sit there, over no data.
LEGEND_MARGIN = 0.2


@dataclass(frozen=True)
class FinishedFlight:
    """What a finished recording's layout is scaled to.

    ``end_s``: the last tick's flight time; ``ranges``: panel origin ->
    ``(low, high)`` of its y axis (a panel absent keeps the viewer's
    autoscale); ``notes``: panel origin -> text added to its title (limits,
    degrees).
    """

    end_s: float
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not math.isfinite(self.end_s):
            raise ValueError(f"end_s must be finite, got {self.end_s!r}")
        for origin, (low, high) in self.ranges.items():
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"range of {origin} must be finite with low < high, got ({low!r}, {high!r})")


def default_blueprint(*, finished: FinishedFlight | None = None) -> Any:
    """The layout a run opens in.

    Default tab, plots large: airspeed and pitch (measured, predicted,
    setpoint, truth, markers at setpoint changes and disturbances) over
    their tracking errors; elevator and throttle (commanded, limits,
    requested, markers where a limit held the command, what the vehicle
    reports) over loop timing against the tick period, the events and, for a
    finished run, the step metrics. Second tab: the 3D aircraft over its
    path, missed ticks, the simulator's altitude and pitch rate. Side panels
    folded.

    Live (``finished=None``) the time axis follows the newest tick over
    :data:`LIVE_WINDOW_S`; a finished flight opens on the whole flight,
    ``0 .. end_s`` (with :data:`LEGEND_MARGIN` before engage, where the
    legends are), each panel scaled to ``finished.ranges``.
    """
    import rerun.blueprint as rrb

    def series(origin: str) -> Any:
        return _time_series_view(rrb, origin, finished)

    events = _events_view(rrb)
    bottom_right: Any = events
    if finished is not None:
        summary = rrb.TextDocumentView(origin=SUMMARY, name="Steps: measured | predicted")
        bottom_right = rrb.Horizontal(events, summary, column_shares=[1.0, 1.0])
    main = rrb.Grid(
        series(AIRSPEED),
        series(PITCH),
        series(AIRSPEED_ERROR),
        series(PITCH_ERROR),
        series(ELEVATOR),
        series(THROTTLE),
        series(TIMING),
        bottom_right,
        grid_columns=2,
        name="Did it fly as designed",
    )
    return rrb.Blueprint(
        rrb.Tabs(main, _second_tab(rrb), active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        collapse_panels=False,
    )


def _events_view(rrb: Any) -> Any:
    """The event table: flight time, level and the whole body (the entity path column is hidden)."""
    from rerun.blueprint.encodings import TextLogColumn

    columns = [
        TextLogColumn("LogLevel", visible=True),
        TextLogColumn("EntityPath", visible=False),
        TextLogColumn("Body", visible=True),
    ]
    return rrb.TextLogView(origin=EVENTS, name="Events", columns=rrb.TextLogColumns(text_log_columns=columns))


def _second_tab(rrb: Any) -> Any:
    """What is not in the default tab: the 3D aircraft, missed ticks, the simulator's altitude and pitch rate."""
    return rrb.Horizontal(
        rrb.Spatial3DView(origin=WORLD, name="Aircraft", eye_controls=rrb.EyeControls3D(tracking_entity=AIRCRAFT)),
        rrb.Vertical(
            rrb.TimeSeriesView(origin=TIMING_OVERRUNS, name="Ticks missed"),
            rrb.TimeSeriesView(origin=SIM_ALTITUDE, name="Altitude, simulator (m)"),
            rrb.TimeSeriesView(origin=SIM_PITCH_RATE, name="Pitch rate, simulator (rad/s)"),
        ),
        name="Aircraft and simulator",
    )


def _time_series_view(rrb: Any, origin: str, finished: FinishedFlight | None) -> Any:
    """One panel: legend top left (the ranges leave room above the data), time axis live or whole flight."""
    title = PANELS[origin]
    axis_y = None
    if finished is None and origin in LIVE_NOTES:
        title = f"{title} · {LIVE_NOTES[origin]}"
    if finished is None:
        view_range = (-LIVE_WINDOW_S, 0.0)
        time_range = rrb.TimeRange(
            start=rrb.TimeRangeBoundary.cursor_relative(seconds=view_range[0]),
            end=rrb.TimeRangeBoundary.cursor_relative(seconds=view_range[1]),
        )
    else:
        time_range = rrb.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=-LEGEND_MARGIN * max(finished.end_s, 1e-3)),
            end=rrb.TimeRangeBoundary.absolute(seconds=max(finished.end_s, 1e-3)),
        )
        if origin in finished.ranges:
            axis_y = rrb.ScalarAxis(range=finished.ranges[origin], zoom_lock=False)
        if origin in finished.notes:
            title = f"{title} · {finished.notes[origin]}"
    return rrb.TimeSeriesView(
        origin=origin,
        name=title,
        axis_x=rrb.TimeAxis(view_range=time_range, zoom_lock=False),
        axis_y=axis_y,
        plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True),
    )
