"""The JSBSim vehicle: the simulated vehicle's step interface over the real nonlinear model."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("jsbsim")

from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
from hil.jsbsim.condition import KNOT_M_S, FlightCondition
from hil.sim.errors import SimError
from hil.sim.jsbsim_vehicle import JSBSimVehicle
from hil.sim.settings import vehicle_settings
from hil.sim.vehicle import VehicleState

CONDITION = FlightCondition(100 * KNOT_M_S, "indicated", 1219.2)


def _vehicle(**kwargs) -> JSBSimVehicle:
    aircraft = read_aircraft_file(builtin_aircraft_path("c172p"))
    options = {"model": "c172p", "condition": CONDITION, "physics_rate_hz": 120.0} | kwargs
    return JSBSimVehicle(aircraft, vehicle_settings(aircraft), **options)


def test_it_starts_trimmed_and_holds_straight_and_level():
    with _vehicle() as vehicle:
        start = vehicle.snapshot()
        assert isinstance(start, VehicleState)
        assert start.indicated_airspeed_m_s == pytest.approx(100 * KNOT_M_S, rel=1e-6)
        assert start.airspeed_m_s > start.indicated_airspeed_m_s, "true above calibrated at 4000 ft"
        assert vehicle.equivalent_airspeed_m_s() == pytest.approx(start.indicated_airspeed_m_s, rel=2e-3)
        vehicle.step(120 * 10)
        after = vehicle.snapshot()
        assert after.time_us == 10_000_000 and vehicle.steps == 1200
        assert abs(after.indicated_airspeed_m_s - start.indicated_airspeed_m_s) < 0.05
        assert abs(after.height_above_start_m) < 1.0 and abs(after.climb_m_s) < 0.1
        assert after.course_deg == pytest.approx(90.0, abs=0.1)


def test_an_elevator_step_pitches_the_way_the_linear_model_says():
    with _vehicle() as vehicle:
        trim_elevator = vehicle.elevator.command
        vehicle.set_commands(elevator=trim_elevator - 0.05)  # trailing edge up: nose up
        vehicle.step(120)
        state = vehicle.snapshot()
        assert state.pitch_rad > vehicle.trim_result.theta_rad + 0.01
        assert state.elevator_command == pytest.approx(trim_elevator - 0.05)


def test_commands_are_clipped_and_counted_and_must_be_finite():
    with _vehicle() as vehicle:
        vehicle.set_commands(throttle=1.5)
        assert vehicle.throttle.command == 1.0 and vehicle.throttle.clipped_commands == 1
        with pytest.raises(SimError, match="elevator command must be finite"):
            vehicle.set_commands(elevator=math.nan)
        with pytest.raises(SimError, match="impulse disturbance is not mapped"):
            vehicle.apply_impulse([0.1, 0.0])


def _flown(turbulence: str, seed: int) -> tuple[float, float]:
    with _vehicle(turbulence=turbulence, seed=seed) as vehicle:
        vehicle.step(120 * 5)
        state = vehicle.snapshot()
        return state.airspeed_m_s, state.pitch_rad


def test_turbulence_is_jsbsims_and_seeded():
    calm = _flown("off", 1)
    first, again, other = _flown("light", 1), _flown("light", 1), _flown("light", 2)
    assert first == again
    assert first != other
    assert abs(first[0] - calm[0]) > 0.01
    with pytest.raises(SimError, match="turbulence: got 'stormy'"):
        _vehicle(turbulence="stormy")
