"""End to end: the demo flies with ``--rerun save``, then ``autopilot view`` rebuilds it from the MCAP.

The real loop, the built-in simulator over UDP on 127.0.0.1, the real MCAP
recorder and the live sink; no viewer is opened.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rrd_contents import rrd_columns, scalars

from autopilot.cli import main as autopilot_main
from logs import rerun_layout as lay
from logs.reader import open_run

TIME_ATOL_S = 2e-9
LIMIT_ENTITIES = {lay.ELEVATOR_MIN, lay.ELEVATOR_MAX, lay.THROTTLE_MIN, lay.THROTTLE_MAX, lay.TIMING_DEADLINE}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer-fly")
    mcap, live, converted = folder / "demo.mcap", folder / "live.rrd", folder / "view.rrd"
    assert autopilot_main(["fly", "--duration", "3", "--log", str(mcap), "--rerun", "save", str(live), "--quiet"]) == 0
    assert autopilot_main(["view", str(mcap), "--save", str(converted)]) == 0
    return open_run(mcap), rrd_columns(live), rrd_columns(converted)


def test_live_and_converted_recordings_of_a_flight_agree(flown):
    _, live, converted = flown
    assert set(live) == set(converted)
    for entity, components in live.items():
        if entity in LIMIT_ENTITIES:
            continue  # drawn at each batch's first and last command: batches differ, values do not
        for name, (times, values) in components.items():
            other_times, other_values = converted[entity][name]
            assert_allclose(times, other_times, rtol=0, atol=TIME_ATOL_S, err_msg=f"{entity} {name}")
            assert values == other_values, f"{entity} {name}"


@pytest.mark.parametrize(
    ("entity", "topic", "field"),
    [
        (lay.AIRSPEED_MEASURED, "/controller_state", "measured_airspeed_m_s"),
        (lay.PITCH_SETPOINT, "/setpoint", "pitch_rad"),
        (lay.ELEVATOR_COMMANDED, "/command", "elevator_rad"),
        (lay.THROTTLE_COMMANDED, "/command", "throttle_norm"),
        (lay.TIMING_LATENESS, "/loop_timing", "lateness_us"),
    ],
)
def test_a_flight_rrd_holds_the_logged_values(flown, entity, topic, field):
    run, live, _ = flown
    arrays = run.arrays(topic)
    keep = ~np.isnan(arrays[field].astype(float))
    times, values = scalars(live, entity)
    assert_allclose(times, np.sort(arrays["flight_time_s"][keep]), rtol=0, atol=TIME_ATOL_S)
    assert_array_equal(values, arrays[field][keep][np.argsort(arrays["flight_time_s"][keep], kind="stable")])


def test_a_flight_shows_prediction_truth_events_and_the_aircraft(flown):
    run, live, _ = flown
    for entity in (lay.AIRSPEED_PREDICTED, lay.PITCH_PREDICTED, lay.AIRSPEED_TRUE, lay.AIRCRAFT, lay.EVENTS):
        assert entity in live, entity
    assert len(scalars(live, lay.AIRSPEED_PREDICTED)[0]) == run.counts["/setpoint"]
    assert len(live[lay.EVENTS]["TextLog:text"][0]) == run.counts["/events"]


def test_the_reported_elevator_is_servo2_of_the_received_servo_output_raw(flown):
    from pymavlink.dialects.v20 import common as mavlink

    run, live, converted = flown
    outputs = {o["name"]: o for o in run.attachment_json("controller.json")["outputs"]}
    low, high = float(outputs["elevator"]["min"]), float(outputs["elevator"]["max"])
    wall0, mono0 = run.run_clock
    ticks = run.arrays("/loop_timing")
    parser = mavlink.MAVLink(None)
    log_times, frames = run.raw_messages("/mavlink/in")
    expected_t, expected_v = [], []
    for log_time, frame in zip(log_times.tolist(), frames):
        for message in parser.parse_buffer(frame) or []:
            if message.get_type() == "SERVO_OUTPUT_RAW":
                mono = log_time - wall0 + mono0
                k = max(int(np.searchsorted(ticks["tick_mono_ns"], mono, side="right")) - 1, 0)
                expected_t.append(ticks["flight_time_s"][k] + (mono - ticks["tick_mono_ns"][k]) * 1e-9)
                expected_v.append(low + 0.5 * ((message.servo2_raw - 1500) / 500 + 1.0) * (high - low))
    assert len(expected_v) > 10, "the built-in simulator reports SERVO_OUTPUT_RAW"
    for columns in (live, converted):
        times, values = scalars(columns, lay.ELEVATOR_ACTUAL)
        assert_allclose(times, expected_t, rtol=0, atol=TIME_ATOL_S)
        assert_allclose(values, expected_v, rtol=0, atol=1e-15)
