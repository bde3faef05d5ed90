"""Step metrics against closed forms, the analysis of a known run, and the design prediction hook."""

from __future__ import annotations

import math

import numpy as np
import pytest

from logs.analysis import StepMetricsConfig, analyze_arrays, step_metrics

DT_S = 0.001

# (case, response y(t) for a unit step, reference metric values, tolerance, where the reference came from)
FIRST_ORDER_TAU_S = 0.5
ZETA, WN_RAD_S = 0.3, 4.0
WD = WN_RAD_S * math.sqrt(1 - ZETA**2)
PHI = math.acos(ZETA)
CASES = [
    (
        "first order, tau 0.5 s",
        lambda t: 1 - np.exp(-t / FIRST_ORDER_TAU_S),
        {"rise_time_s": FIRST_ORDER_TAU_S * math.log(9), "overshoot_pct": 0.0, "settling_time_s": FIRST_ORDER_TAU_S * math.log(50)},
        2 * DT_S,
        "closed form: 10-90 % = tau ln 9, 2 % band = tau ln 50",
    ),
    (
        "second order, zeta 0.3, wn 4 rad/s",
        lambda t: 1 - np.exp(-ZETA * WN_RAD_S * t) / math.sqrt(1 - ZETA**2) * np.sin(WD * t + PHI),
        {"overshoot_pct": 100 * math.exp(-ZETA * math.pi / math.sqrt(1 - ZETA**2))},
        1e-3,
        "closed form: Mp = exp(-zeta pi / sqrt(1 - zeta^2))",
    ),
]


@pytest.mark.parametrize(("case", "response", "reference", "tol", "source"), CASES, ids=[c[0] for c in CASES])
def test_step_metrics_match_closed_forms(case: str, response, reference: dict, tol: float, source: str) -> None:
    del case, source
    t = np.arange(0.0, 20.0, DT_S)
    r0, r1 = 3.0, 5.0  # a step of +2 from 3: metrics are normalised
    m = step_metrics(t, r0 + (r1 - r0) * response(t), r0, r1)
    for key, value in reference.items():
        assert m[key] == pytest.approx(value, abs=tol), key
    assert m["steady_state_error"] == pytest.approx(0.0, abs=1e-6)


def test_second_order_settling_is_inside_the_envelope_bound() -> None:
    t = np.arange(0.0, 20.0, DT_S)
    y = 1 - np.exp(-ZETA * WN_RAD_S * t) / math.sqrt(1 - ZETA**2) * np.sin(WD * t + PHI)
    settle = step_metrics(t, y, 0.0, 1.0)["settling_time_s"]
    envelope_bound = -math.log(0.02 * math.sqrt(1 - ZETA**2)) / (ZETA * WN_RAD_S)  # envelope enters the band
    assert 0.0 < settle <= envelope_bound


def test_negative_step_offset_and_unsettled_window() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    y = 10.0 - 4.0 * (1 - np.exp(-t / 5.0))  # step 10 -> 6 with tau 5 s, cut at 2 s
    m = step_metrics(t, y, 10.0, 6.0)
    assert m["rise_time_s"] is None and m["settling_time_s"] is None
    assert m["steady_state_error"] == pytest.approx(6.0 - y[-20:].mean())


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="settling_band"):
        StepMetricsConfig(settling_band=1.5)


def _arrays(n: int, dt: float) -> dict:
    ticks = np.arange(n)
    t = ticks * dt
    sp_v = np.where(t >= 1.0, 205.0, 201.0)
    sp_q = np.where(t >= 3.0, 0.1, 0.0)
    y_v = np.where(t >= 1.0, 201.0 + 4.0 * (1 - np.exp(-(t - 1.0) / 0.5)), 201.0)
    y_q = np.where(t >= 3.0, 0.1 * (1 - np.exp(-(t - 3.0) / 0.2)), 0.0)
    engaged = t < 5.0
    sat = (t > 1.0) & (t < 1.2)
    log_ns = (t * 1e9).astype(np.int64)
    tick_cols = {"tick": ticks, "flight_time_s": t, "log_time_ns": log_ns}
    return {
        "/setpoint": {**tick_cols, "airspeed_m_s": sp_v, "pitch_rad": sp_q},
        "/controller_state": {**tick_cols, "measured_airspeed_m_s": y_v, "measured_pitch_rad": y_q},
        "/command": {
            **tick_cols,
            "engaged": engaged,
            "elevator_rad": np.where(sat, 0.3, 0.01),
            "throttle_norm": np.full(n, 0.5),
            "elevator_unlimited_rad": np.where(sat, 0.5, 0.01),
            "throttle_unlimited_norm": np.full(n, 0.5),
            "elevator_saturated": sat,
            "throttle_saturated": np.zeros(n, dtype=bool),
        },
        "/events": {
            "log_time_ns": np.array([int(5.0e9)]),
            "time_s": np.array([5.0]),
            "name": np.array(["failsafe"], dtype=object),
            "level": np.array([4]),
            "message": np.array(["stale"], dtype=object),
        },
        "/loop_timing": {
            **tick_cols,
            "lateness_us": np.arange(n, dtype=float),
            "compute_us": np.full(n, 100.0),
            "telemetry_to_command_us": np.full(n, np.nan),
            "overruns": np.zeros(n, dtype=np.int64),
        },
    }


def test_analysis_of_a_known_run() -> None:
    dt = 0.01
    arrays = _arrays(700, dt)
    y = np.column_stack([arrays["/controller_state"]["measured_airspeed_m_s"], arrays["/controller_state"]["measured_pitch_rad"]])
    result = analyze_arrays(arrays, predicted=y + np.array([0.1, 0.0]))
    steps = {s["channel"]: s for s in result["steps"]}
    assert set(steps) == {"airspeed", "pitch"}
    assert steps["airspeed"]["flight_time_s"] == pytest.approx(1.0) and steps["airspeed"]["size"] == 4.0
    assert steps["airspeed"]["measured"]["rise_time_s"] == pytest.approx(0.5 * math.log(9), abs=dt)
    assert steps["pitch"]["measured"]["rise_time_s"] == pytest.approx(0.2 * math.log(9), abs=dt)
    assert steps["airspeed"]["rms_flown_vs_predicted"] == pytest.approx(0.1)
    assert result["rms_flown_vs_predicted"] == pytest.approx({"airspeed": 0.1, "pitch": 0.0})
    assert result["engaged_fraction"] == pytest.approx(500 / 700)
    elevator = result["actuators"]["elevator"]
    assert elevator["max"] == 0.3 and elevator["unlimited_max"] == 0.5
    assert elevator["saturated_ticks"] == 19 and elevator["saturated_s"] == pytest.approx(19 * dt)
    assert result["actuators"]["disengaged_ticks"] == 200
    assert result["failsafes"]["failsafe_count"] == 1
    assert result["failsafes"]["events"][0]["flight_time_s"] == pytest.approx(5.0)
    timing = result["loop_timing"]
    assert timing["lateness_us"]["max"] == 699.0 and timing["lateness_us"]["p50"] == pytest.approx(349.5)
    assert timing["telemetry_to_command_us"] is None
    assert "early_ticks" not in timing  # a log of an earlier version has no early field


def test_ticks_run_on_their_telemetry_are_counted() -> None:
    arrays = _arrays(700, 0.01)
    arrays["/loop_timing"]["early"] = np.arange(700) % 4 != 0
    assert analyze_arrays(arrays)["loop_timing"]["early_ticks"] == 525


def test_a_ramp_is_one_transition() -> None:
    arrays = _arrays(700, 0.01)
    t = arrays["/setpoint"]["flight_time_s"]
    arrays["/setpoint"]["airspeed_m_s"] = 201.0 + np.clip(t - 1.0, 0.0, 1.0) * 4.0
    steps = [s for s in analyze_arrays(arrays)["steps"] if s["channel"] == "airspeed"]
    assert len(steps) == 1 and steps[0]["from"] == 201.0 and steps[0]["to"] == pytest.approx(205.0)
    assert steps[0]["predicted"] is None


def test_prediction_of_the_sample_run_is_the_design_prediction() -> None:
    """logs.prediction converts units around design.prediction.simulate_sampled_loop, nothing more."""
    from pathlib import Path

    from autopilot.run_log import sent_disturbances
    from autopilot.scenario import parse_scenario_toml
    from autopilot.summary import disturbance_model
    from design.controller_file import parse_controller_document
    from design.prediction import simulate_sampled_loop
    from logs.prediction import predicted_response
    from logs.reader import open_run

    run = open_run(Path(__file__).resolve().parents[2] / "tests" / "data" / "sample_run.mcap")
    setpoint = run.arrays("/setpoint")
    predicted, note = predicted_response(run, setpoint, disturbances=sent_disturbances(run))
    assert predicted is not None and "design.prediction" in note and "disturbances" in note
    assert len(predicted) == len(setpoint["tick"])
    controller = parse_controller_document(run.attachments["controller.json"].data.decode(), source="test")
    trim = np.array([s.trim for s in controller.inputs])
    scale = np.array([s.per_model_unit for s in controller.inputs])
    r = (np.column_stack([setpoint["airspeed_m_s"], setpoint["pitch_rad"]]) - trim) / scale
    scenario = parse_scenario_toml(run.attachments["scenario.toml"].data.decode(), source="test")
    assert scenario.disturbances, "the sample is meant to hold an impulse disturbance"
    w = disturbance_model(controller, scenario, setpoint["flight_time_s"], sent=True)
    reference = trim + scale * simulate_sampled_loop(controller, r, output_disturbance_model=w).y_model
    # the prefix scan sums in another order than the tick-by-tick loop: equal to rounding
    np.testing.assert_allclose(predicted, reference, rtol=0, atol=1e-12 * np.abs(reference).max())
    assert not np.array_equal(predicted[-1], predicted[0])  # the steps moved it
    np.testing.assert_array_equal(predicted[0], trim)  # starts at trim, as the loop does
