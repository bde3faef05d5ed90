"""The live status line fits 80- and 100-column terminals; setpoint changes are printed as they happen."""

from __future__ import annotations

import math

import pytest

from autopilot.status_line import setpoint_changes, status_line

TICK = {"flight_time_s": 12.34, "duration_s": 80.0, "setpoint": (201.5, 0.04), "command": (-0.0201, 0.6012)}


@pytest.mark.parametrize("columns", [80, 100, 120, 200, 40])
@pytest.mark.parametrize("measured", [(201.4987, 0.0399), None])
def test_the_status_line_never_reaches_the_last_column(columns, measured):
    line = status_line(**TICK, measured=measured, columns=columns)
    assert len(line) <= columns - 1, (columns, line)
    assert line.startswith("t   12.3/80 s")


def test_at_100_columns_the_line_keeps_rad_and_pairs_measured_with_setpoint():
    line = status_line(**TICK, measured=(201.4987, 0.0399), columns=100)
    assert "201.499 | sp 201.500 m/s" in line and "+0.0399 | sp +0.0400 rad" in line and "thr 0.601" in line


def test_at_80_columns_pitch_and_elevator_are_in_degrees():
    line = status_line(**TICK, measured=(201.4987, 0.0399), columns=80)
    assert f"{math.degrees(0.0399):+.2f}|{math.degrees(0.04):+.2f}°" in line
    assert f"elev {math.degrees(-0.0201):+.2f}°" in line


def test_a_wide_terminal_gets_the_full_line():
    line = status_line(**TICK, measured=(201.4987, 0.0399), columns=200)
    assert "airspeed  201.499 m/s (sp  201.500)" in line and "elev -0.0201 rad" in line


def test_setpoint_changes_name_the_channel_the_values_and_the_unit():
    assert setpoint_changes(None, (201.0, 0.04)) == []
    assert setpoint_changes((201.0, 0.04), (201.0, 0.04)) == []
    (airspeed,) = setpoint_changes((201.0, 0.04), (201.5, 0.04))
    assert airspeed == "setpoint airspeed 201.0000 → 201.5000 m/s"
    (pitch,) = setpoint_changes((201.5, 0.04), (201.5, 0.06))
    assert pitch.startswith("setpoint pitch 0.0400 → 0.0600 rad") and "°" in pitch
