"""One way to read the files a user writes (design.files): the same checks and the same error shape.

Every file kind refuses an unknown key (nearest key suggested), a value of the
wrong type and a value out of range, and each refusal names the file, the key
path, the value and what is allowed (``FileError.file/key/value/allowed``).
"""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import msgspec
import pytest

from design.aircraft_file import (
    builtin_aircraft_path,
    parse_aircraft,
    read_aircraft_file,
)
from design.errors import MISSING, AircraftFileError, ControllerFileError, FileError
from design.files import NonNegative, Positive, Table, decode, given, integer, number, read_toml


def _paper_text() -> str:
    return builtin_aircraft_path("paper").read_text()


def _refusal(text: str) -> AircraftFileError:
    with pytest.raises(AircraftFileError) as caught:
        parse_aircraft(text, source="mutated.toml")
    return caught.value


@pytest.mark.parametrize(
    ("old", "new", "key", "value", "suggestion"),
    [
        ("rate_limit_per_s = 1.0", "rate_limt_per_s = 1.0", "inputs[0].rate_limt_per_s", 1.0, "rate_limit_per_s"),
        ("[[design.channels]]\noutput = \"airspeed\"\nk = 0.1", "[[design.channels]]\noutput = \"airspeed\"\nkk = 0.1",
         "design.channels[0].kk", 0.1, "k"),
        ("[reference]\n", "[reference]\nsourse = \"x\"\n", "reference.sourse", "x", "source"),
        ("format_version = 1\n", "format_version = 1\nmodle = 3\n", "modle", 3, "model"),
        ("d = { roots = [-0.01, -0.005] }", "d = { roots = [-0.01, -0.005], gian = 2.0 }", "design.channels[0].d.gian",
         2.0, "gain"),
    ],
    ids=["input rate limit", "channel k", "reference", "top level", "polynomial gain"],
)
def test_aircraft_file_refuses_an_unknown_key_with_the_nearest_one(old, new, key, value, suggestion) -> None:
    text = _paper_text()
    assert old in text
    error = _refusal(text.replace(old, new, 1))
    assert (error.file, error.key, error.value, error.suggestion) == ("mutated.toml", key, value, suggestion)
    assert error.problem.startswith("unknown key") and suggestion in error.allowed
    assert str(error).endswith(f"did you mean {suggestion!r}?")


@pytest.mark.parametrize(
    ("old", "new", "key", "value", "allowed"),
    [
        ("rate_limit_per_s = 1.0", 'rate_limit_per_s = "fast"', "inputs[0].rate_limit_per_s", "fast",
         "a finite number > 0"),
        ("rate_limit_per_s = 1.0", "rate_limit_per_s = 0.0", "inputs[0].rate_limit_per_s", 0.0, "a finite number > 0"),
        ("rate_limit_per_s = 1.0", "rate_limit_per_s = inf", "inputs[0].rate_limit_per_s", float("inf"),
         "a finite number > 0"),
        ('name = "paper-1985"', 'name = "paper 1985"', "name", "paper 1985", "a filename-safe name"),
        ("min = -0.35 ", "min = 0.5 ", "inputs[0].min", 0.5, "below max = 0.35"),
        ("trim = -0.02 ", "trim = 0.4 ", "inputs[0].trim", 0.4, "within [min, max] = [-0.35, 0.35]"),
        ('gain = "8e-5"', 'gain = "eight"', "reference.decoupler[0].gain", "eight",
         "a decimal number written as a string"),
        ('gain = "8e-5"', "gain = 8e-5", "reference.decoupler[0].gain", 8e-5, "a decimal number written as a string"),
        ("channel = 2\ngain", "channel = 3\ngain", "reference.control[1].channel", 3, "an integer from 1 to 2"),
        ("[model]\n", "[[model]]\n", "model", None, "a table with keys F (required)"),
        ("d = { roots = [-0.01, -0.005] }", "d = { roots = [-0.01, [-0.005]] }", "design.channels[0].d.roots[1]",
         [-0.005], "a finite number or a complex pair [re, im]"),
    ],
    ids=["wrong type", "zero", "infinite", "name", "min above max", "trim outside", "printed digits",
         "printed as number", "reference channel", "table as array", "root pair"],
)
def test_aircraft_file_refuses_a_wrong_type_or_range_naming_key_value_allowed(old, new, key, value, allowed) -> None:
    text = _paper_text()
    assert old in text
    error = _refusal(text.replace(old, new, 1))
    assert (error.file, error.key) == ("mutated.toml", key)
    assert error.value == value if value is not None else isinstance(error.value, list)
    assert allowed in error.allowed
    assert str(error).startswith(f"mutated.toml: {key}: ") and f"allowed: {error.allowed}" in str(error)


def test_a_missing_required_key_says_missing_and_what_is_allowed() -> None:
    error = _refusal(_paper_text().replace("rate_limit_per_s = 1.0", "", 1))
    assert (error.key, error.value, error.problem, error.allowed) == (
        "inputs[0].rate_limit_per_s", MISSING, "missing", "a finite number > 0")


def test_a_gain_with_coefficients_is_refused_not_ignored() -> None:
    text = _paper_text().replace("n = { coefficients = [1.0] }", "n = { coefficients = [1.0], gain = 3.0 }", 1)
    error = _refusal(text)
    assert (error.key, error.value) == ("design.channels[0].n.gain", 3.0)


def test_unreadable_and_malformed_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(AircraftFileError) as caught:
        read_aircraft_file(tmp_path / "absent.toml")
    assert caught.value.file == str(tmp_path / "absent.toml") and caught.value.key == ""
    assert "cannot read aircraft file" in str(caught.value)
    bad = tmp_path / "bad.toml"
    bad.write_text("model = [")
    with pytest.raises(AircraftFileError, match=r"bad\.toml: not valid TOML"):
        read_aircraft_file(bad)


def test_controller_file_refuses_an_unknown_key_a_wrong_type_and_a_range(paper_design) -> None:
    from design.controller_file import (
        content_hash,
        controller_document,
        parse_controller_document,
    )

    document = controller_document(paper_design)

    def refusal(edit) -> ControllerFileError:
        doc = json.loads(json.dumps(document))
        edit(doc)
        doc["sha256"] = content_hash(doc)
        with pytest.raises(ControllerFileError) as caught:
            parse_controller_document(json.dumps(doc), source="c.json")
        return caught.value

    unknown = refusal(lambda d: d["outputs"][0].__setitem__("rate_limt_per_s", 2.0))
    assert (unknown.file, unknown.key, unknown.value, unknown.suggestion) == (
        "c.json", "outputs[0].rate_limt_per_s", 2.0, "rate_limit_per_s")
    wrong = refusal(lambda d: d["discrete"].__setitem__("dt_s", "0.02"))
    assert (wrong.key, wrong.value, wrong.allowed) == ("discrete.dt_s", "0.02", "a finite number > 0")
    out_of_range = refusal(lambda d: d.__setitem__("rate_hz", 5000.0))
    assert (out_of_range.key, out_of_range.value, out_of_range.allowed) == ("rate_hz", 5000.0, "10..400 Hz")


class _Sensor(Table):
    noise_std: NonNegative = 0.0
    delay_s: NonNegative = 0.0


class _Settings(Table):
    port: integer(0, 65535) = 0
    lag_s: Positive = 0.05
    sensors: dict[str, _Sensor] = {}  # noqa: RUF012 (msgspec copies an empty default)


@pytest.mark.parametrize(
    ("data", "key", "value", "allowed"),
    [
        ({"sensors": {"airspeed": {}, "pitch": {"noise_std": -1.0}}}, "sim.sensors.pitch.noise_std", -1.0,
         "a finite number >= 0"),
        ({"port": 70000}, "sim.port", 70000, "an integer from 0 to 65535"),
        ({"port": True}, "sim.port", True, "an integer from 0 to 65535"),
        ({"port": 1.0}, "sim.port", 1.0, "an integer from 0 to 65535"),
        ({"lag_s": float("nan")}, "sim.lag_s", float("nan"), "a finite number > 0"),
        ({"sensors": {"pitch": 3}}, "sim.sensors.pitch", 3, "a table with keys noise_std, delay_s"),
    ],
)
def test_decode_names_the_key_path_below_the_table_the_data_came_from(data, key, value, allowed) -> None:
    with pytest.raises(FileError) as caught:
        decode(data, _Settings, source="plane.toml", at="sim")
    error = caught.value
    assert (error.file, error.key, error.allowed) == ("plane.toml", key, allowed)
    assert error.value == value or (math.isnan(value) and math.isnan(error.value))


class _Link(Table):
    rate_hz: number(ge=10.0, le=400.0) | msgspec.UnsetType = msgspec.UNSET
    connect: str | msgspec.UnsetType = msgspec.UNSET


class _Overrides(Table):
    link: _Link | msgspec.UnsetType = msgspec.UNSET
    log: str | msgspec.UnsetType = msgspec.UNSET


def test_a_file_of_overrides_says_which_keys_it_set_and_is_checked_the_same_way() -> None:
    assert given(decode({"link": {"rate_hz": 100}}, _Overrides, source="<config>")) == {"link": {"rate_hz": 100.0}}
    assert given(decode({}, _Overrides, source="<config>")) == {}
    with pytest.raises(FileError) as caught:
        decode({"link": {"rate_hz": 5}}, _Overrides, source="<config>")
    assert (caught.value.key, caught.value.value, caught.value.allowed) == (
        "link.rate_hz", 5, "a finite number from 10 to 400")


def test_read_toml_reads_a_file_and_the_error_survives_pickling(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("lag_s = 0.1\n[sensors.pitch]\ndelay_s = 0.02\n")
    settings = read_toml(path, _Settings)
    assert settings.lag_s == 0.1 and settings.sensors["pitch"].delay_s == 0.02
    path.write_text("[sensors.pitch]\ndelay = 0.02\n")
    with pytest.raises(FileError) as caught:
        read_toml(path, _Settings)
    copy = pickle.loads(pickle.dumps(caught.value))
    assert (copy.file, copy.key, copy.value, copy.suggestion, str(copy)) == (
        str(path), "sensors.pitch.delay", 0.02, "delay_s", str(caught.value))
