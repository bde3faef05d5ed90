"""What a person sees first: the default layout and the series styles, read back from the .rrd files.

The synthetic run (``synthetic_run.py``) steps airspeed at 1 s and pitch at
2 s and saturates both actuators. Its live .rrd (``--rerun save``) and the
one ``autopilot view --save`` builds from its MCAP are read with rerun's own
reader; no viewer is opened.
"""

from __future__ import annotations

import itertools
from collections import defaultdict

import numpy as np
import pytest
from numpy.testing import assert_allclose
from rrd_contents import blueprint_properties, rrd_columns, scalars, static_components

from autopilot.cli import main as autopilot_main
from logs import rerun_layout as lay
from logs.reader import open_run

TIME_ATOL_S = 2e-9
TRACKING_ORDER = ["measured", "predicted", "setpoint", "true"]


@pytest.fixture(scope="module")
def converted_rrd(recorded_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer-layout") / "view.rrd"
    assert autopilot_main(["view", str(recorded_run.mcap), "--save", str(out)]) == 0
    return out


@pytest.fixture(scope="module", params=["live", "converted"])
def rrd(request, recorded_run, converted_rrd):
    return recorded_run.live_rrd if request.param == "live" else converted_rrd


def _luminance(rgba_u32: int) -> float:
    r, g, b = (rgba_u32 >> 24) & 0xFF, (rgba_u32 >> 16) & 0xFF, (rgba_u32 >> 8) & 0xFF
    return (0.2126 * r + 0.7152 * g + 0.0722 * b) / 255.0


def test_tracking_series_are_drawn_measured_first_and_each_thinner_than_the_ones_under_it(rrd):
    for origin in (lay.AIRSPEED, lay.PITCH):
        paths = sorted(p for p in lay.SERIES if p.startswith(origin + "/"))  # Rerun draws in entity path order
        assert [p.rsplit("/", 1)[1] for p in paths] == TRACKING_ORDER
        widths = [static_components(rrd, p)["SeriesLines:widths"][0] for p in paths]
        assert widths == sorted(widths, reverse=True) and len(set(widths)) == len(widths), (origin, widths)
        colors = {static_components(rrd, p)["SeriesLines:colors"][0] for p in paths}
        assert len(colors) == len(paths), "measured, predicted, setpoint and truth each have their own colour"


@pytest.mark.parametrize(
    "origin", [lay.AIRSPEED, lay.PITCH, lay.ELEVATOR, lay.THROTTLE, lay.TIMING, lay.AIRSPEED_ERROR]
)
def test_where_two_series_of_a_panel_coincide_the_later_one_is_thinner(rrd, origin):
    constants = ("/min", "/max", "/deadline")  # limits and the tick period: lines that data cross, never hide
    paths = sorted(p for p in lay.SERIES if p.startswith(origin + "/") and not p.endswith(constants))
    widths = [static_components(rrd, p)["SeriesLines:widths"][0] for p in paths]
    assert all(a > b for a, b in itertools.pairwise(widths)), dict(zip(paths, widths, strict=True))


def test_every_series_reads_on_the_dark_and_the_light_theme(rrd):
    for path in (*lay.SERIES, *lay.MARKERS):
        components = static_components(rrd, path)
        color = (components.get("SeriesLines:colors") or components["SeriesPoints:colors"])[0]
        # the dark theme's plot background is near black, the light one's near white
        assert 0.2 < _luminance(color) < 0.9, f"{path} colour {color:#010x} fades into one of the themes"


def test_a_finished_recording_opens_on_the_whole_flight(rrd, recorded_run):
    end_s = float(open_run(recorded_run.mcap).arrays("/setpoint")["flight_time_s"].max())
    props = blueprint_properties(rrd)
    for origin in lay.PANELS:
        view_range = props[f"view/{origin}/TimeAxis"]["TimeAxis:view_range"]
        assert view_range["start"][0] == "Absolute" and view_range["start"][1] <= 0.0, (origin, view_range)
        assert view_range["end"][0] == "Absolute", (origin, view_range)
        assert view_range["end"][1] == pytest.approx(end_s, abs=2e-9), origin


def test_a_live_view_follows_the_newest_tick(tmp_path):
    import rerun as rr

    path = tmp_path / "live-layout.rrd"
    recording = rr.RecordingStream(lay.APPLICATION_ID)
    recording.save(path, default_blueprint=lay.default_blueprint())
    recording.flush()
    recording.disconnect()
    props = blueprint_properties(path)
    for origin in lay.PANELS:
        view_range = props[f"view/{origin}/TimeAxis"]["TimeAxis:view_range"]
        assert view_range["start"][0] == view_range["end"][0] == "CursorRelative", view_range
        assert view_range["start"][1] == pytest.approx(-lay.LIVE_WINDOW_S, abs=1e-9)
        assert view_range["end"][1] == 0.0
        assert f"view/{origin}/ScalarAxis" not in props, "a live view autoscales"


def test_actuator_panels_are_scaled_to_what_the_actuator_did_not_to_its_limits(rrd, recorded_run):
    command = open_run(recorded_run.mcap).arrays("/command")
    props = blueprint_properties(rrd)
    for origin, fields in (
        (lay.ELEVATOR, ("elevator_rad", "elevator_unlimited_rad")),
        (lay.THROTTLE, ("throttle_norm", "throttle_unlimited_norm")),
    ):
        low, high = props[f"view/{origin}/ScalarAxis"]["ScalarAxis:range"][0]
        flown = np.concatenate([command[f] for f in fields])
        assert low <= flown.min() and flown.max() <= high, origin
        assert high - low < 1.5 * (flown.max() - flown.min()) + 0.05, (
            f"{origin} range ({low}, {high}) flattens the data"
        )
        name = props[f"view/{origin}"]["ViewBlueprint:display_name"][0]
        assert "limits" in name and "rate" in name and "held" in name, name


def test_timing_panel_shows_the_tick_period_and_is_not_scaled_to_one_spike(rrd, recorded_run):
    timing = open_run(recorded_run.mcap).arrays("/loop_timing")
    period_us = 1e6 / 50.0
    times, values = scalars(rrd_columns(rrd), lay.TIMING_DEADLINE)
    assert_allclose(values, period_us, rtol=1e-12)
    assert times.min() == pytest.approx(timing["flight_time_s"].min(), abs=TIME_ATOL_S)
    low, high = blueprint_properties(rrd)[f"view/{lay.TIMING}/ScalarAxis"]["ScalarAxis:range"][0]
    assert low == 0.0 and period_us < high


def test_events_list_every_setpoint_change_and_the_plots_mark_them(rrd):
    columns = rrd_columns(rrd)
    times, texts = columns[lay.SETPOINT_EVENTS]["TextLog:text"]
    pairs = zip(times.tolist(), texts, strict=True)
    changes = {round(t, 6): text[0] for t, text in pairs if text[0].startswith("[setpoint]")}
    assert set(changes) == {1.0, 2.0}, changes
    assert "airspeed 201.0000 → 206.0000 m/s" in changes[1.0] and "step" in changes[1.0]
    assert "pitch 0.0200 → 0.1200 rad" in changes[2.0] and "°" in changes[2.0]
    for entity, at, value in ((lay.AIRSPEED_MARKS, 1.0, 206.0), (lay.PITCH_MARKS, 2.0, 0.12)):
        mark_t, mark_v = scalars(columns, entity)
        assert_allclose(mark_t, [at], atol=TIME_ATOL_S)
        assert_allclose(mark_v, [value])


def test_tracking_errors_are_flown_minus_setpoint_and_flown_minus_predicted(rrd, recorded_run):
    run = open_run(recorded_run.mcap)
    setpoint, state = run.arrays("/setpoint"), run.arrays("/controller_state")
    columns = rrd_columns(rrd)
    for entity, sp_field, measured_field, predicted_entity in (
        (lay.AIRSPEED_ERROR_SETPOINT, "airspeed_m_s", "measured_airspeed_m_s", lay.AIRSPEED_PREDICTED),
        (lay.PITCH_ERROR_SETPOINT, "pitch_rad", "measured_pitch_rad", lay.PITCH_PREDICTED),
    ):
        times, values = scalars(columns, entity)
        assert_allclose(times, state["flight_time_s"], atol=TIME_ATOL_S)
        assert_allclose(values, state[measured_field] - setpoint[sp_field], rtol=0, atol=1e-12)
        _, predicted = scalars(columns, predicted_entity)
        error_entity = entity.replace("flown_minus_setpoint", "flown_minus_predicted")
        _, error = scalars(columns, error_entity)
        assert_allclose(error, state[measured_field] - predicted, rtol=0, atol=1e-12)


def test_the_default_tab_holds_the_plots_events_and_step_metrics_and_folds_the_side_panels(rrd):
    props = blueprint_properties(rrd)
    kinds = {
        k[len("view/") :]: v["ViewBlueprint:class_identifier"][0]
        for k, v in props.items()
        if k.startswith("view/") and "ViewBlueprint:class_identifier" in v
    }
    assert dict.fromkeys(lay.PANELS, "TimeSeries").items() <= kinds.items()
    assert kinds[lay.EVENTS] == "TextLog" and kinds[lay.SUMMARY] == "TextDocument" and kinds[lay.WORLD] == "3D"
    for panel in ("blueprint_panel", "selection_panel", "time_panel"):
        state = props[panel].get("PanelBlueprint:state") or props[panel]["TimePanelBlueprint:state"]
        assert state[0] == 2, f"{panel} opens folded"  # PanelState.Collapsed
    tabs = [v for v in props.values() if "ContainerBlueprint:active_tab" in v]
    assert len(tabs) == 1, "the 3D aircraft and simulator panels are on a second tab"
    columns = props[f"view/{lay.EVENTS}/TextLogColumns"]["TextLogColumns:text_log_columns"]
    shown = {c["kind"]: c["visible"] for c in columns}
    assert shown == {2: True, 1: False, 3: True}, "entity path hidden; level and body shown"


def test_the_step_metrics_are_in_the_recording_measured_beside_predicted(rrd):
    text = static_components(rrd, lay.SUMMARY)["TextDocument:text"][0]
    lines = text.splitlines()
    assert "airspeed 1.00 s" in lines[0] and "pitch 2.00 s" in lines[0]
    metrics = [line for line in lines if line.startswith(("| rise", "| overshoot", "| settle", "| ss error"))]
    assert len(metrics) == 4
    assert all(line.count("\\|") == 2 for line in metrics), "each cell pairs measured | predicted, one per step"


def test_legends_are_top_left_where_the_time_axis_leaves_room_before_engage(rrd):
    props = blueprint_properties(rrd)
    for origin in lay.PANELS:
        assert props[f"view/{origin}/PlotLegend"]["PlotLegend:corner"][0] == 1  # LeftTop
        assert props[f"view/{origin}/TimeAxis"]["TimeAxis:view_range"]["start"][1] < 0


def test_series_names_are_short():
    by_view = defaultdict(list)
    for path, style in (*lay.SERIES.items(), *lay.MARKERS.items()):
        by_view[path.rsplit("/", 1)[0]].append(style.name)
        assert len(style.name) <= 20, style.name
