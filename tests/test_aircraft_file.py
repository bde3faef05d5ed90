"""The aircraft file (shared contract 1) is validated when read."""

from __future__ import annotations

import numpy as np
import pytest

from design.aircraft_file import (
    builtin_aircraft_path,
    parse_aircraft,
    read_aircraft_file,
)
from design.errors import AircraftFileError


def _paper_text() -> str:
    return builtin_aircraft_path("paper").read_text()


def test_paper_file_reads_the_papers_model() -> None:
    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    assert aircraft.F.shape == (4, 4) and aircraft.G.shape == (4, 2) and aircraft.H.shape == (2, 4)
    assert aircraft.G[2, 0] == pytest.approx(-26.0091)
    assert [s.name for s in aircraft.outputs] == ["airspeed", "pitch"]
    assert [s.name for s in aircraft.inputs] == ["elevator", "throttle"]
    # d2 = s(s+1)(s+2) given by roots -> coefficients highest power first
    np.testing.assert_allclose(aircraft.channels[1].d, [1.0, 3.0, 2.0, 0.0])
    assert len(aircraft.text_sha256) == 64


@pytest.mark.parametrize(
    ("old", "new", "key", "allowed"),
    [
        ('q = 50.0\n\n[[design.channels]]', 'q = -50.0\n\n[[design.channels]]', "design.channels[0].q", "> 0"),
        ("t = { roots = [-0.1] }", "t = { roots = [0.1] }", "design.channels[0].t", "Hurwitz"),
        ("  [0.0, 0.0, 0.0, 1.0],\n]", "  [0.0, 0.0, 1.0],\n]", "model.H", "rows of equal length"),
        ('name = "airspeed"\n', "", "outputs[0].name", "a non-empty string"),
        ("format_version = 1", "format_version = 7", "format_version", "1 (the format this software reads)"),
    ],
)
def test_invalid_files_are_refused_with_the_key_named(old: str, new: str, key: str, allowed: str) -> None:
    text = _paper_text()
    assert old in text
    with pytest.raises(AircraftFileError) as caught:
        parse_aircraft(text.replace(old, new, 1), source="paper-mutated.toml")
    assert caught.value.file == "paper-mutated.toml" and caught.value.key == key
    assert allowed in caught.value.allowed
    assert str(caught.value).startswith(f"paper-mutated.toml: {key}: ")


@pytest.mark.parametrize("name", ["paper", "navion"])
def test_every_shipped_aircraft_file_reads(name: str) -> None:
    aircraft = read_aircraft_file(builtin_aircraft_path(name))
    n = aircraft.F.shape[0]
    assert aircraft.G.shape == (n, 2) and aircraft.H.shape == (2, n)
    assert all(ch.q > 0 for ch in aircraft.channels)


def test_unknown_builtin_aircraft_lists_the_shipped_ones() -> None:
    with pytest.raises(AircraftFileError, match=r"shipped: \[.*'navion'.*'paper'"):
        builtin_aircraft_path("no-such-aircraft")


def test_matrix_with_a_non_number_is_refused() -> None:
    text = _paper_text().replace("[-0.0097,   0.0016", '[-0.0097,   "x"', 1)
    with pytest.raises(AircraftFileError, match=r"model.F\[0\]\[1\]: got 'x'; allowed: a finite number") as caught:
        parse_aircraft(text, source="paper-mutated.toml")
    assert (caught.value.key, caught.value.value, caught.value.allowed) == ("model.F[0][1]", "x", "a finite number")
