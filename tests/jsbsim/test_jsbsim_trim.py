"""Straight-and-level trim with JSBSim's FGTrim: the result, its residuals, and each refusal's message."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("jsbsim")

from hil.jsbsim.condition import KNOT_M_S, FlightCondition, parse_airspeed, parse_altitude
from hil.jsbsim.errors import ConditionError, EnvelopeError, TrimError
from hil.jsbsim.models import MessageLog, find_model, open_fdm, prepared_model
from hil.jsbsim.trim import trim


def _trim(model: str, speed: str, altitude: str, kind: str = "indicated"):
    condition = FlightCondition(parse_airspeed(speed), kind, parse_altitude(altitude))
    with prepared_model(model) as prepared:
        log = MessageLog()
        return trim(open_fdm(prepared, log), prepared.source.name, condition, log)


@pytest.mark.parametrize(
    "kind, attribute",
    [
        ("indicated", "calibrated_airspeed_m_s"),
        ("true", "true_airspeed_m_s"),
        ("equivalent", "equivalent_airspeed_m_s"),
    ],
)
def test_c172p_trims_at_the_asked_airspeed_of_each_kind(kind, attribute):
    result = _trim("c172p", "100kt", "4000ft", kind)
    assert getattr(result, attribute) == pytest.approx(100 * KNOT_M_S, rel=1e-6)
    assert max(map(abs, result.residual_linear_m_s2)) < 0.01
    assert max(map(abs, result.residual_angular_rad_s2)) < 0.001
    assert abs(result.gamma_rad) < 1e-6, "level"
    assert 0.0 < result.throttle_norm < 1.0 and -1.0 < result.elevator_norm < 1.0


def test_indicated_true_and_equivalent_differ_as_the_atmosphere_says():
    result = _trim("c172p", "100kt", "4000ft")
    # ISA at 1219 m: density ratio 0.8881; EAS = TAS sqrt(sigma), CAS ~ EAS at Mach 0.16
    assert result.equivalent_airspeed_m_s == pytest.approx(result.true_airspeed_m_s * math.sqrt(0.8881), rel=2e-3)
    assert result.calibrated_airspeed_m_s == pytest.approx(result.equivalent_airspeed_m_s, rel=2e-3)


@pytest.mark.parametrize(
    "speed, altitude, axis, meaning",
    [
        ("45kt", "4000ft", "wdot", "below the level-flight stall speed"),
        ("160kt", "4000ft", "udot", "thrust cannot balance drag"),
        ("100kt", "25000ft", "udot", "too high for the engine"),
    ],
)
def test_outside_the_envelope_is_refused_with_the_axis_and_its_meaning(speed, altitude, axis, meaning):
    with pytest.raises(EnvelopeError) as info:
        _trim("c172p", speed, altitude)
    message = str(info.value)
    assert "cannot fly straight and level" in message and "outside its level-flight envelope" in message
    assert f"{axis} not trimmable" in message and meaning in message


def test_a_model_without_an_engine_is_refused():
    with pytest.raises(TrimError, match=r"'SGS' has no engine: straight and level flight needs thrust"):
        _trim("SGS", "50kt", "3000ft")


def test_a_user_model_whose_elevator_cannot_balance_the_pitching_moment_does_not_trim(tmp_path):
    """A user folder (the c172p with its elevator's pitching moment divided by 1000): FGTrim cannot converge."""
    source = find_model("c172p")
    folder = tmp_path / "c172p_weak_elevator"
    folder.mkdir()
    text = source.xml.read_text(encoding="utf-8")
    assert text.count("<value>-1.1220</value>") == 1
    (folder / "c172p_weak_elevator.xml").write_text(
        text.replace("<value>-1.1220</value>", "<value>-0.0011</value>"), encoding="utf-8"
    )
    with pytest.raises(TrimError) as info:
        _trim(str(folder), "100kt", "4000ft")
    assert not isinstance(info.value, EnvelopeError)
    message = str(info.value)
    assert "'c172p_weak_elevator'" in message and "trim did not converge" in message and "qdot" in message


@pytest.mark.parametrize(
    "text, message",
    [
        ("100", "write a number with a unit"),
        ("100 furlongs", "write a number with a unit"),
        ("fast kt", "cannot read 'fast kt'"),
    ],
)
def test_unreadable_airspeed_is_refused(text, message):
    with pytest.raises(ConditionError, match=message):
        parse_airspeed(text)


def test_out_of_range_condition_and_unknown_kind_are_refused():
    with pytest.raises(ConditionError, match=r"altitude -10.0 m is outside \[0, 30000\] m"):
        FlightCondition(50.0, "indicated", -10.0)
    with pytest.raises(
        ConditionError, match=r"airspeed kind 'calibrated' is not one of \['true', 'indicated', 'equivalent'\]"
    ):
        FlightCondition(50.0, "calibrated", 1000.0)


def test_units_are_read():
    assert parse_airspeed("100kt") == pytest.approx(51.4444, rel=1e-5)
    assert parse_airspeed("51.4m/s") == 51.4
    assert parse_airspeed("185km/h") == pytest.approx(51.3889, rel=1e-5)
    assert parse_altitude("4000ft") == pytest.approx(1219.2)
    assert parse_altitude("1219m") == 1219.0
