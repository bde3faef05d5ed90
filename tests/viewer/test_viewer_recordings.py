"""A run's .rrd files, read back with rerun's own reader, against the run's MCAP.

One synthetic run is recorded through the real MCAP recorder and the real
live sink (``--rerun save``) at once; ``autopilot view RUN.mcap --save``
builds a second .rrd from the MCAP. Values are compared with the MCAP as read
by ``logs.reader``; times to 2 ns (Rerun stores durations in integer ns).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rrd_contents import blueprint_views, rrd_columns, scalars, static_entities

from autopilot.cli import main as autopilot_main
from logs import rerun_layout as lay
from logs.reader import open_run

TIME_ATOL_S = 2e-9

#: (entity, MCAP topic, field) for series drawn at the tick's flight time.
TICK_SERIES = [
    (lay.AIRSPEED_SETPOINT, "/setpoint", "airspeed_m_s"),
    (lay.PITCH_SETPOINT, "/setpoint", "pitch_rad"),
    (lay.AIRSPEED_MEASURED, "/controller_state", "measured_airspeed_m_s"),
    (lay.PITCH_MEASURED, "/controller_state", "measured_pitch_rad"),
    (lay.ELEVATOR_COMMANDED, "/command", "elevator_rad"),
    (lay.THROTTLE_COMMANDED, "/command", "throttle_norm"),
    (lay.ELEVATOR_REQUESTED, "/command", "elevator_unlimited_rad"),
    (lay.THROTTLE_REQUESTED, "/command", "throttle_unlimited_norm"),
    (lay.TIMING_LATENESS, "/loop_timing", "lateness_us"),
    (lay.TIMING_COMPUTE, "/loop_timing", "compute_us"),
    (lay.TIMING_TELEMETRY_TO_COMMAND, "/loop_timing", "telemetry_to_command_us"),
    (lay.TIMING_OVERRUNS, "/loop_timing", "overruns"),
]


@pytest.fixture(scope="module")
def live(recorded_run):
    return rrd_columns(recorded_run.live_rrd)


@pytest.fixture(scope="module")
def converted_rrd(recorded_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer-converted") / "view.rrd"
    assert autopilot_main(["view", str(recorded_run.mcap), "--save", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def converted(converted_rrd):
    return rrd_columns(converted_rrd)


@pytest.fixture(scope="module")
def run(recorded_run):
    return open_run(recorded_run.mcap)


def _mono_to_flight_time(run, mono_ns: np.ndarray) -> np.ndarray:
    """Independent of the converter: the latest tick at or before each instant (first tick before any)."""
    ticks = run.arrays("/loop_timing")
    k = np.clip(np.searchsorted(ticks["tick_mono_ns"], mono_ns, side="right") - 1, 0, None)
    return ticks["flight_time_s"][k] + (mono_ns - ticks["tick_mono_ns"][k]) * 1e-9


@pytest.mark.parametrize(("entity", "topic", "field"), TICK_SERIES)
def test_tick_series_equal_the_mcap_at_flight_time(live, run, entity, topic, field):
    arrays = run.arrays(topic)
    order = np.argsort(arrays["flight_time_s"], kind="stable")
    times, values = scalars(live, entity)
    assert_allclose(times, arrays["flight_time_s"][order], rtol=0, atol=TIME_ATOL_S)
    assert_array_equal(values, arrays[field][order].astype(float))


@pytest.mark.parametrize(
    ("entity", "command_field", "flag_field"),
    [
        (lay.ELEVATOR_SATURATED, "elevator_rad", "elevator_saturated"),
        (lay.THROTTLE_SATURATED, "throttle_norm", "throttle_saturated"),
    ],
)
def test_saturation_markers_sit_on_the_command_where_a_limit_was_active(live, run, entity, command_field, flag_field):
    command = run.arrays("/command")
    flagged = command[flag_field]
    assert flagged.any(), "the synthetic run is meant to saturate both actuators"
    times, values = scalars(live, entity)
    assert_allclose(times, command["flight_time_s"][flagged], rtol=0, atol=TIME_ATOL_S)
    assert_array_equal(values, command[command_field][flagged])


@pytest.mark.parametrize(
    ("entity", "output", "bound"),
    [
        (lay.ELEVATOR_MIN, "elevator", "min"),
        (lay.ELEVATOR_MAX, "elevator", "max"),
        (lay.THROTTLE_MIN, "throttle", "min"),
        (lay.THROTTLE_MAX, "throttle", "max"),
    ],
)
def test_limits_from_the_attached_controller_span_the_commands(live, converted, run, entity, output, bound):
    outputs = {o["name"]: o for o in run.attachment_json("controller.json")["outputs"]}
    limit = float(outputs[output][bound])
    command_times = run.arrays("/command")["flight_time_s"]
    for columns in (live, converted):
        times, values = scalars(columns, entity)
        assert set(values.tolist()) == {limit}
        assert times.min() == pytest.approx(command_times.min(), abs=TIME_ATOL_S)
        assert times.max() == pytest.approx(command_times.max(), abs=TIME_ATOL_S)


def test_design_prediction_is_the_sampled_loop_on_the_flown_setpoints(live, converted, run, recorded_run):
    from design.prediction import simulate_sampled_loop

    controller = recorded_run.controller
    setpoint = run.arrays("/setpoint")
    trim = np.array([s.trim for s in controller.inputs])
    scale = np.array([s.per_model_unit for s in controller.inputs])
    flown = np.column_stack([setpoint["airspeed_m_s"], setpoint["pitch_rad"]])
    expected = trim + scale * simulate_sampled_loop(controller, (flown - trim) / scale).y_model
    assert np.ptp(expected[:, 0]) > 0.5 and np.ptp(expected[:, 1]) > 0.01, "the steps move the prediction"
    for columns in (live, converted):
        for entity, j in ((lay.AIRSPEED_PREDICTED, 0), (lay.PITCH_PREDICTED, 1)):
            times, values = scalars(columns, entity)
            assert_allclose(times, setpoint["flight_time_s"], rtol=0, atol=TIME_ATOL_S)
            # the view uses the prefix scan (design.prediction.sampled_loop_outputs): the tick loop's sums in another order
            assert_allclose(values, expected[:, j], rtol=1e-13, atol=0)


def test_simulator_truth_and_reported_throttle_are_placed_by_arrival(live, run):
    truth = run.arrays("/sim/true_state")
    expected_t = _mono_to_flight_time(run, truth["arrival_mono_ns"])
    for entity, field in (
        (lay.AIRSPEED_TRUE, "airspeed_m_s"),
        (lay.PITCH_TRUE, "pitch_rad"),
        (lay.SIM_ALTITUDE, "altitude_m"),
        (lay.SIM_PITCH_RATE, "pitch_rate_rad_s"),
    ):
        times, values = scalars(live, entity)
        assert_allclose(times, expected_t, rtol=0, atol=TIME_ATOL_S)
        assert_array_equal(values, truth[field])
    telemetry = run.arrays("/telemetry")
    reported = telemetry["accepted"] & ~np.isnan(telemetry["throttle_pct"])
    assert not reported.all(), "the synthetic run has a rejected sample that must not be drawn"
    times, values = scalars(live, lay.THROTTLE_ACTUAL)
    assert_allclose(times, _mono_to_flight_time(run, telemetry["arrival_mono_ns"][reported]), rtol=0, atol=TIME_ATOL_S)
    assert_allclose(values, telemetry["throttle_pct"][reported] / 100.0, rtol=1e-15)


def test_events_are_a_text_log_on_flight_time(live, run):
    events = run.arrays("/events")
    clock_wall_ns, clock_mono_ns = run.run_clock
    expected_t = _mono_to_flight_time(run, events["log_time_ns"] - clock_wall_ns + clock_mono_ns)
    times, texts = live[lay.EVENTS]["TextLog:text"]
    _, levels = live[lay.EVENTS]["TextLog:level"]
    assert_allclose(times, np.sort(expected_t), rtol=0, atol=TIME_ATOL_S)
    assert times[0] < 0.0, "the engage event comes before the first tick"
    order = np.argsort(expected_t, kind="stable")
    for text, level, name, message, fox_level in zip(
        texts, levels, events["name"][order], events["message"][order], events["level"][order]
    ):
        assert name in text[0] and message in text[0]
        assert level[0] == {2: "INFO", 3: "WARN", 4: "ERROR"}[int(fox_level)]


def test_aircraft_pose_follows_reported_altitude_and_pitch(live, run):
    times, translations = live[lay.AIRCRAFT]["Transform3D:translation"]
    _, quaternions = live[lay.AIRCRAFT]["Transform3D:quaternion"]
    xyz = np.array([t[0] for t in translations])
    q = np.array([v[0] for v in quaternions])
    telemetry = run.arrays("/telemetry")
    hud = (telemetry["message"] == "VFR_HUD") & telemetry["accepted"]
    # Rerun stores 3D vectors and quaternions as float32.
    altitudes = set(telemetry["altitude_m"][hud].astype(np.float32).tolist())
    assert set(xyz[:, 2].tolist()) <= altitudes
    assert np.all(np.diff(xyz[np.argsort(times, kind="stable"), 0]) >= 0.0), "distance flown never decreases"
    half = telemetry["pitch_rad"][telemetry["message"] == "ATTITUDE"] / 2.0
    assert set(q[:, 1].tolist()) <= set((-np.sin(half)).astype(np.float32).tolist()), "nose up is about -y"
    assert set(q[:, 3].tolist()) <= set(np.cos(half).astype(np.float32).tolist())
    path_times, positions = live[lay.PATH]["Points3D:positions"]
    assert_array_equal(path_times, times)
    assert_allclose(np.array([p[0] for p in positions]), xyz[np.lexsort((xyz[:, 0], times))], rtol=0, atol=1e-9)


def test_live_and_converted_recordings_agree(live, converted):
    assert set(live) == set(converted)
    for entity, components in live.items():
        assert set(components) == set(converted[entity]), entity
        if entity in (lay.ELEVATOR_MIN, lay.ELEVATOR_MAX, lay.THROTTLE_MIN, lay.THROTTLE_MAX, lay.TIMING_DEADLINE):
            continue  # drawn at each batch's first and last command: batches differ, values do not
        for name, (times, values) in components.items():
            other_times, other_values = converted[entity][name]
            assert_allclose(times, other_times, rtol=0, atol=TIME_ATOL_S, err_msg=f"{entity} {name}")
            assert values == other_values, f"{entity} {name}"


def test_expected_entities_and_the_layout_are_in_the_file(live, converted, converted_rrd, recorded_run):
    from rerun.chunk import RrdReader

    expected = {entity for entity, _topic, _field in TICK_SERIES} | {
        lay.AIRSPEED_PREDICTED,
        lay.PITCH_PREDICTED,
        lay.AIRSPEED_TRUE,
        lay.PITCH_TRUE,
        lay.THROTTLE_ACTUAL,
        lay.ELEVATOR_SATURATED,
        lay.THROTTLE_SATURATED,
        lay.EVENTS,
        lay.AIRCRAFT,
        lay.PATH,
        lay.SIM_ALTITUDE,
        lay.SIM_PITCH_RATE,
    }
    for columns, path in ((live, recorded_run.live_rrd), (converted, converted_rrd)):
        assert expected <= set(columns)
        assert {lay.WORLD, lay.AIRCRAFT, *lay.SERIES_NAMES} <= static_entities(path)
        reader = RrdReader(path)
        assert [r.application_id for r in reader.recordings()] == [lay.APPLICATION_ID]
        assert len(reader.blueprints()) == 1


def test_view_refuses_to_overwrite_an_rrd(recorded_run, converted_rrd, capsys):
    before = converted_rrd.stat().st_size
    assert autopilot_main(["view", str(recorded_run.mcap), "--save", str(converted_rrd)]) != 0
    assert "refusing to overwrite" in capsys.readouterr().err
    assert converted_rrd.stat().st_size == before


def test_view_of_a_file_that_is_not_mcap_is_a_clear_error(tmp_path, capsys):
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("not a run log\n")
    assert autopilot_main(["view", str(bogus), "--save", str(tmp_path / "out.rrd")]) != 0
    assert "Error:" in capsys.readouterr().err


def test_view_reads_a_run_log_that_was_never_finished(recorded_run, live, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = recorded_run.mcap.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.8)])  # as if killed mid-write: no summary, no footer
    out = tmp_path / "cut.rrd"
    assert autopilot_main(["view", str(cut), "--save", str(out)]) == 0
    assert open_run(cut).recovered
    columns = rrd_columns(out)
    times, values = scalars(columns, lay.ELEVATOR_COMMANDED)
    full_times, full_values = scalars(live, lay.ELEVATOR_COMMANDED)
    assert 0 < len(times) <= len(full_times)
    assert_array_equal(values, full_values[: len(values)])


def test_the_layout_shows_tracking_saturation_and_timing_and_every_drawn_entity(converted, converted_rrd):
    views = blueprint_views(converted_rrd)
    assert {
        lay.AIRSPEED: "TimeSeries",
        lay.PITCH: "TimeSeries",
        lay.ELEVATOR: "TimeSeries",
        lay.THROTTLE: "TimeSeries",
        lay.TIMING: "TimeSeries",
        lay.EVENTS: "TextLog",
        lay.WORLD: "3D",
    }.items() <= views.items()
    for entity in converted:
        assert any(entity == origin or entity.startswith(origin + "/") for origin in views), f"{entity} is in no view"


def test_view_skips_and_counts_a_logged_record_off_its_schema(tmp_path, capsys):
    from synthetic_run import synthetic_records

    from logs.recorder import McapRecorder

    mcap = tmp_path / "odd.mcap"
    recorder = McapRecorder.create(mcap, aircraft_name="synthetic", fsync=False)
    records = list(synthetic_records(duration_s=0.5))
    for topic, mono_ns, payload in records:
        recorder.record(topic, mono_ns, payload)
    recorder.record("/command", records[-1][1] + 1, {"tick": 10_000, "tick_mono_ns": records[-1][1] + 1})
    recorder.close()
    out = tmp_path / "odd.rrd"
    assert autopilot_main(["view", str(mcap), "--save", str(out)]) == 0
    assert "skipped: 1 records off their schema" in capsys.readouterr().out
    times, _ = scalars(rrd_columns(out), lay.ELEVATOR_COMMANDED)
    assert len(times) == sum(1 for r in records if r[0] == "/command")
