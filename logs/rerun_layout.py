"""Where each signal of a run lives in a Rerun recording, and the default layout.

The live sink (``logs/rerun_live.py``) and the log converter
(``logs/rerun_log.py``) both write through ``logs/rerun_convert.py``, so a
run looks the same whether it is watched as it flies or opened afterwards
from its MCAP file. The entity paths below are that shared vocabulary; their
values are in the units their names carry (the units of ``logs/channels.py``).

Every time-varying value is on one timeline, :data:`TIMELINE`
(``flight_time``, a duration in seconds since engage on the tick clock).

3D frame (:data:`WORLD`): right-handed, x forward along the distance flown
(m), y to the left, z up (altitude above mean sea level, m). The aircraft body
is pitched about the y axis, positive nose up (the x axis turns towards +z).

This module imports ``rerun`` only inside :func:`default_blueprint`, so the
paths can be used without it.
"""

from __future__ import annotations

from typing import Any

#: The one timeline: seconds since engage, from the tick records' ``flight_time_s``.
TIMELINE = "flight_time"
#: Application id the viewer groups recordings under.
APPLICATION_ID = "hil-autopilot"

# Tracking: what the loop measured, what it was asked for, what the design predicts,
# and (built-in simulator only) the truth.
AIRSPEED = "tracking/airspeed_m_s"
AIRSPEED_MEASURED = f"{AIRSPEED}/measured"
AIRSPEED_SETPOINT = f"{AIRSPEED}/setpoint"
AIRSPEED_PREDICTED = f"{AIRSPEED}/predicted"
AIRSPEED_TRUE = f"{AIRSPEED}/true"

PITCH = "tracking/pitch_rad"
PITCH_MEASURED = f"{PITCH}/measured"
PITCH_SETPOINT = f"{PITCH}/setpoint"
PITCH_PREDICTED = f"{PITCH}/predicted"
PITCH_TRUE = f"{PITCH}/true"

# Actuators: the command sent, the controller's request before limits, the ticks
# where a limit was active (drawn as markers at the command), the limits, and
# what the vehicle reports back where it does (throttle: VFR_HUD; elevator:
# SERVO_OUTPUT_RAW servo2 read as 1500 + 500 norm over the limits, the
# built-in simulator's convention, docs/CONTRACTS.md).
ELEVATOR = "actuators/elevator_rad"
ELEVATOR_COMMANDED = f"{ELEVATOR}/commanded"
ELEVATOR_REQUESTED = f"{ELEVATOR}/requested"
ELEVATOR_SATURATED = f"{ELEVATOR}/saturated"
ELEVATOR_ACTUAL = f"{ELEVATOR}/actual"
ELEVATOR_MIN = f"{ELEVATOR}/min"
ELEVATOR_MAX = f"{ELEVATOR}/max"

THROTTLE = "actuators/throttle_norm"
THROTTLE_COMMANDED = f"{THROTTLE}/commanded"
THROTTLE_REQUESTED = f"{THROTTLE}/requested"
THROTTLE_SATURATED = f"{THROTTLE}/saturated"
THROTTLE_ACTUAL = f"{THROTTLE}/actual"
THROTTLE_MIN = f"{THROTTLE}/min"
THROTTLE_MAX = f"{THROTTLE}/max"

# Loop timing, microseconds, and the running count of missed ticks.
TIMING = "timing/us"
TIMING_LATENESS = f"{TIMING}/lateness"
TIMING_COMPUTE = f"{TIMING}/compute"
TIMING_TELEMETRY_TO_COMMAND = f"{TIMING}/telemetry_to_command"
TIMING_OVERRUNS = "timing/overruns"

#: Engage, failsafe, rejected input, errors: a text log on the flight-time axis.
EVENTS = "events"

# The built-in simulator's true state, beyond airspeed and pitch.
SIM_ALTITUDE = "sim/altitude_m"
SIM_PITCH_RATE = "sim/pitch_rate_rad_s"

# 3D: the aircraft body posed by its reported attitude and position, and the path flown.
WORLD = "world"
AIRCRAFT = f"{WORLD}/aircraft"
PATH = f"{WORLD}/path"

#: Every time series and its legend name, in drawing order.
SERIES_NAMES: dict[str, str] = {
    AIRSPEED_MEASURED: "measured",
    AIRSPEED_SETPOINT: "setpoint",
    AIRSPEED_PREDICTED: "design-predicted",
    AIRSPEED_TRUE: "true (simulator)",
    PITCH_MEASURED: "measured",
    PITCH_SETPOINT: "setpoint",
    PITCH_PREDICTED: "design-predicted",
    PITCH_TRUE: "true (simulator)",
    ELEVATOR_COMMANDED: "commanded",
    ELEVATOR_REQUESTED: "requested (before limits)",
    ELEVATOR_ACTUAL: "reported by vehicle (SERVO_OUTPUT_RAW servo2)",
    ELEVATOR_MIN: "min",
    ELEVATOR_MAX: "max",
    THROTTLE_COMMANDED: "commanded",
    THROTTLE_REQUESTED: "requested (before limits)",
    THROTTLE_ACTUAL: "reported by vehicle",
    THROTTLE_MIN: "min",
    THROTTLE_MAX: "max",
    TIMING_LATENESS: "wake lateness",
    TIMING_COMPUTE: "compute",
    TIMING_TELEMETRY_TO_COMMAND: "telemetry to command",
    TIMING_OVERRUNS: "ticks missed",
    SIM_ALTITUDE: "altitude (simulator)",
    SIM_PITCH_RATE: "pitch rate (simulator)",
}

#: Series drawn as markers rather than lines.
MARKER_NAMES: dict[str, str] = {
    ELEVATOR_SATURATED: "limit active",
    THROTTLE_SATURATED: "limit active",
}

_MEASURED, _SETPOINT, _PREDICTED, _TRUE = (
    (31, 119, 180, 255),
    (40, 40, 40, 255),
    (255, 127, 14, 255),
    (44, 160, 44, 255),
)
_LIMIT, _REQUESTED, _SATURATED = (150, 150, 150, 255), (148, 103, 189, 255), (214, 39, 40, 255)

#: RGBA colour of each series and marker.
COLORS: dict[str, tuple[int, int, int, int]] = {
    AIRSPEED_MEASURED: _MEASURED,
    AIRSPEED_SETPOINT: _SETPOINT,
    AIRSPEED_PREDICTED: _PREDICTED,
    AIRSPEED_TRUE: _TRUE,
    PITCH_MEASURED: _MEASURED,
    PITCH_SETPOINT: _SETPOINT,
    PITCH_PREDICTED: _PREDICTED,
    PITCH_TRUE: _TRUE,
    ELEVATOR_COMMANDED: _MEASURED,
    ELEVATOR_REQUESTED: _REQUESTED,
    ELEVATOR_SATURATED: _SATURATED,
    ELEVATOR_ACTUAL: _TRUE,
    ELEVATOR_MIN: _LIMIT,
    ELEVATOR_MAX: _LIMIT,
    THROTTLE_COMMANDED: _MEASURED,
    THROTTLE_REQUESTED: _REQUESTED,
    THROTTLE_SATURATED: _SATURATED,
    THROTTLE_ACTUAL: _TRUE,
    THROTTLE_MIN: _LIMIT,
    THROTTLE_MAX: _LIMIT,
    TIMING_LATENESS: _MEASURED,
    TIMING_COMPUTE: _PREDICTED,
    TIMING_TELEMETRY_TO_COMMAND: _REQUESTED,
    TIMING_OVERRUNS: _SATURATED,
    SIM_ALTITUDE: _TRUE,
    SIM_PITCH_RATE: _TRUE,
}

#: Aircraft body drawn in 3D: half length, half span, half height (m).
AIRCRAFT_HALF_SIZES_M = (20.0, 15.0, 2.5)


def default_blueprint() -> Any:
    """The layout a run opens in: tracking, actuators and timing first.

    Left, three rows on the shared flight-time axis: airspeed and pitch
    (measured, setpoint, design-predicted, simulator truth): did it track;
    elevator and throttle (commanded, requested before limits, limits, markers
    where a limit was active, throttle reported back): did it saturate; loop
    lateness and compute time beside the event log: did the loop keep time.
    Right: the 3D aircraft over its path, missed ticks, and the simulator's
    true altitude and pitch rate.
    """
    import rerun.blueprint as rrb

    def series(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name)

    past = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
    )
    left = rrb.Vertical(
        rrb.Horizontal(series(AIRSPEED, "Airspeed (m/s)"), series(PITCH, "Pitch (rad, + nose up)")),
        rrb.Horizontal(
            series(ELEVATOR, "Elevator (rad, + trailing edge down)"), series(THROTTLE, "Throttle (0..1)")
        ),
        rrb.Horizontal(
            series(TIMING, "Loop timing (µs)"),
            rrb.TextLogView(origin=EVENTS, name="Events"),
        ),
        name="Did it track, saturate, keep time",
    )
    right = rrb.Vertical(
        rrb.Spatial3DView(
            origin=WORLD,
            name="Aircraft",
            time_ranges=past,
            eye_controls=rrb.EyeControls3D(tracking_entity=AIRCRAFT),
        ),
        series(TIMING_OVERRUNS, "Ticks missed"),
        series(SIM_ALTITUDE, "Altitude, simulator (m)"),
        series(SIM_PITCH_RATE, "Pitch rate, simulator (rad/s)"),
        row_shares=[3.0, 1.0, 1.0, 1.0],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3.0, 1.0]),
        collapse_panels=False,
    )
