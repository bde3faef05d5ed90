"""The records part and the setpoints alone: deferred payloads, order, hand-over, the tick's three records."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from autopilot.errors import ConfigError
from autopilot.scenario import parse_scenario_toml
from autopilot.setpoints import Setpoints
from autopilot.tick_records import (
    LEVEL_WARNING,
    Deferred,
    Records,
    append_tick_records,
    built,
)

AIRSPEED = SimpleNamespace(name="airspeed", trim=201.0, min=50.0, max=400.0)
PITCH = SimpleNamespace(name="pitch", trim=0.04, min=-0.5, max=0.5)


def test_records_keep_their_order_and_build_deferred_payloads_when_taken() -> None:
    records = Records()
    records.telemetry(10, "VFR_HUD", None, None, ("airspeed_m_s", "climb_m_s"), (201.0, math.inf))
    records.event(2_000_000_123, LEVEL_WARNING, "reject", "rejected something")
    records.true_state(30, 40_000, 200.0, 0.05, 0.01, 1000.0)
    taken, messages = records.take()
    assert messages == ("rejected something",) and records.take() == ([], ())
    assert [type(payload) is Deferred for _, _, payload in taken] == [True, False, True]
    topics = [(topic, mono_ns) for topic, mono_ns, _ in built(taken)]
    assert topics == [("/telemetry", 10), ("/events", 2_000_000_123), ("/sim/true_state", 30)]
    telemetry, event, true_state = (payload for _, _, payload in taken)
    assert telemetry["airspeed_m_s"] == 201.0 and telemetry["climb_m_s"] is None and telemetry["pitch_rad"] is None
    assert telemetry["accepted"] and telemetry["message"] == "VFR_HUD"
    assert event["timestamp"] == {"sec": 2, "nsec": 123} and event["level"] == LEVEL_WARNING
    assert true_state == {"arrival_mono_ns": 30, "vehicle_time_us": 40_000, "airspeed_m_s": 200.0, "pitch_rad": 0.05,
                          "pitch_rate_rad_s": 0.01, "altitude_m": 1000.0, "distance_m": None}


def test_the_tick_records_say_what_the_tick_did() -> None:
    out = SimpleNamespace(tick=7, tick_mono_ns=140, flight_time_s=0.14, setpoint=(201.5, 0.04), measured=None,
                          command=(-0.02, 0.6), unlimited=(-0.02, 0.6), saturated=(False, True), engaged=False)
    records: list = []
    append_tick_records(records, out, output="rc-override", elevator_norm=-0.057, elevator_pwm_us=0,
                        throttle_pwm_us=0, error_model=None, law_state=[0.0, 1.0])
    (t1, _, setpoint), (t2, _, command), (t3, _, state) = records
    assert (t1, t2, t3) == ("/setpoint", "/command", "/controller_state")
    assert setpoint == {"tick": 7, "tick_mono_ns": 140, "flight_time_s": 0.14, "airspeed_m_s": 201.5, "pitch_rad": 0.04}
    assert command["output"] == "rc-override" and command["throttle_saturated"] and command["elevator_pwm_us"] == 0
    assert state["error_model"] == [] and state["x"] == [0.0, 1.0] and state["measured_pitch_rad"] is None


def test_setpoints_are_base_plus_offsets_and_a_bad_base_is_refused() -> None:
    scenario = parse_scenario_toml('name = "s"\nduration_s = 5.0\n[[airspeed_m_s]]\nkind = "step"\nat_s = 1.0\n'
                                   'delta = 2.0\n', source="test")
    setpoints = Setpoints(scenario, (AIRSPEED, PITCH))
    assert setpoints.at(0.5) == pytest.approx((201.0, 0.04)) and setpoints.at(1.5) == pytest.approx((203.0, 0.04))
    setpoints.prepare(1.5)
    assert setpoints.at(0.5) == pytest.approx((201.0, 0.04))  # prepared for another instant: worked out again
    setpoints.set_base_airspeed(210.0)
    assert setpoints.at(1.5) == pytest.approx((212.0, 0.04))
    low = parse_scenario_toml('name = "low"\nduration_s = 5.0\n[base]\nairspeed_m_s = 20.0\n', source="test")
    with pytest.raises(ConfigError, match="scenario low: base setpoint airspeed 20 outside the envelope"):
        Setpoints(low, (AIRSPEED, PITCH))
