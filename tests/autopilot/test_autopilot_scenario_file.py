"""The scenario file reads through design.files: unknown keys refused with a suggestion, one error shape."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.errors import ConfigError, ConfigFileError
from autopilot.scenario import parse_scenario_toml, read_scenario_file
from design.errors import MISSING, FileError

STEP = 'duration_s = 10\n[[airspeed_m_s]]\nkind = "step"\nat_s = 1.0\ndelta = 2.0\n'


def _refusal(text: str) -> ConfigFileError:
    with pytest.raises(ConfigFileError) as caught:
        parse_scenario_toml(text, source="flight.toml")
    assert isinstance(caught.value, ConfigError) and isinstance(caught.value, FileError)
    return caught.value


@pytest.mark.parametrize(
    ("text", "key", "value", "suggestion"),
    [
        (STEP.replace("delta = 2.0", "delts = 2.0"), "airspeed_m_s[0].delts", 2.0, "delta"),
        (STEP + "[base]\nairspeed = 201.0\n", "base.airspeed", 201.0, "airspeed_m_s"),
        (STEP + "[[pitch]]\nkind = 'step'\nat_s = 1.0\ndelta = 0.1\n", "pitch",
         [{"kind": "step", "at_s": 1.0, "delta": 0.1}], "pitch_rad"),
        (STEP.replace("duration_s = 10", "duraton_s = 10"), "duraton_s", 10, "duration_s"),
    ],
    ids=["segment", "base", "channel table", "top level"],
)
def test_unknown_key_is_refused_with_the_nearest_known_key(text, key, value, suggestion) -> None:
    error = _refusal(text)
    assert (error.file, error.key, error.value, error.suggestion) == ("flight.toml", key, value, suggestion)
    assert suggestion in error.allowed and error.problem.startswith("unknown key")


@pytest.mark.parametrize(
    ("text", "key", "value", "allowed"),
    [
        (STEP.replace("delta = 2.0", 'delta = "two"'), "airspeed_m_s[0].delta", "two", "a finite number"),
        (STEP.replace("at_s = 1.0", "at_s = -1.0"), "airspeed_m_s[0].at_s", -1.0, "a finite number >= 0"),
        (STEP.replace("duration_s = 10", "duration_s = 0"), "duration_s", 0, "a finite number > 0"),
        (STEP.replace('kind = "step"', 'kind = "jump"'), "airspeed_m_s[0].kind", "jump",
         "'step' or 'ramp' or 'doublet'"),
        (STEP.replace('kind = "step"', 'kind = "ramp"'), "airspeed_m_s[0].duration_s", MISSING, "a finite number > 0"),
        (STEP + "[[disturbance]]\nat_s = 3.0\ne0 = [0.1]\n", "disturbance[0].e0", [0.1], "an array of 2 numbers"),
        ('name = ""\nduration_s = 5\n', "name", "", "a non-empty string"),
    ],
    ids=["wrong type", "negative time", "zero duration", "kind", "missing", "e0 length", "empty name"],
)
def test_wrong_type_or_range_is_refused_naming_the_key_value_and_what_is_allowed(text, key, value, allowed) -> None:
    error = _refusal(text)
    assert (error.file, error.key, error.value) == ("flight.toml", key, value)
    assert allowed in error.allowed
    assert str(error).startswith(f"flight.toml: {key}: ")


def test_unreadable_scenario_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError) as caught:
        read_scenario_file(tmp_path / "absent.toml")
    assert caught.value.file == str(tmp_path / "absent.toml") and "cannot read scenario file" in str(caught.value)


def test_name_defaults_to_the_file_stem_and_base_to_none() -> None:
    scenario = parse_scenario_toml(STEP + "[base]\npitch_rad = 0.04\n", source="runs/climb.toml")
    assert scenario.name == "climb" and scenario.base == (None, 0.04)
    assert scenario.offsets(2.0) == (2.0, 0.0)
