"""The airframe in process: exact stepping, actuators, turbulence, disturbance, sensors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

from hil.sim.errors import SimError
from hil.sim.settings import vehicle_settings
from hil.sim.turbulence import DrydenTurbulence, dryden_filters
from hil.sim.vehicle import Vehicle


def _vehicle(aircraft, **overrides):
    options = dict(physics_rate_hz=500.0, turbulence="off", sensor_noise=False, actuator_lags=False, seed=0)
    options.update(overrides)
    return Vehicle(aircraft, vehicle_settings(aircraft), **options)


@pytest.mark.parametrize(
    "case, d_elevator_rad, d_throttle",
    [("elevator step", 0.01, 0.0), ("throttle step", 0.0, 0.1), ("both", -0.02, 0.2)],
)
def test_zero_order_hold_equals_the_closed_form_step_response(paper_aircraft, analytic_outputs, case, d_elevator_rad, d_throttle):
    vehicle = _vehicle(paper_aircraft)
    vehicle.set_commands(
        elevator=paper_aircraft.input("elevator").trim + d_elevator_rad,
        throttle=paper_aircraft.input("throttle").trim + d_throttle,
    )
    got, times = [], []
    for k in range(400):
        vehicle.step(1 + k % 13)  # uneven runs exercise every chunk length
        got.append(vehicle.outputs_model())
        times.append(vehicle.time_us / 1e6)
    want = analytic_outputs(paper_aircraft, np.array([d_elevator_rad, d_throttle]), np.array(times))
    scale = np.max(np.abs(want), axis=0)
    # source: closed form via eigendecomposition; tolerance: round-off of 2000 steps
    np.testing.assert_allclose(np.array(got) / scale, want / scale, rtol=0, atol=1e-9, err_msg=case)


def test_chunked_and_single_steps_give_the_same_flight(paper_aircraft):
    a = _vehicle(paper_aircraft, turbulence="moderate", sensor_noise=True, actuator_lags=True, seed=7)
    b = _vehicle(paper_aircraft, turbulence="moderate", sensor_noise=True, actuator_lags=True, seed=7)
    for vehicle in (a, b):
        vehicle.set_commands(elevator=0.1, throttle=0.9)
    for _ in range(50):
        a.step(10)
        for _ in range(10):
            b.step(1)
    np.testing.assert_allclose(a.state, b.state, rtol=1e-12, atol=1e-14)
    assert a.snapshot().altitude_m == pytest.approx(b.snapshot().altitude_m, rel=1e-12)


def test_same_seed_same_flight_other_seed_other_flight(paper_aircraft):
    flights = []
    for seed in (3, 3, 4):
        vehicle = _vehicle(paper_aircraft, turbulence="light", sensor_noise=True, actuator_lags=True, seed=seed)
        readings = []
        for _ in range(100):
            vehicle.step(10)
            snap = vehicle.snapshot()
            readings.append((snap.measured_airspeed_m_s, snap.measured_pitch_rad, snap.pitch_rad))
        flights.append(np.array(readings))
    np.testing.assert_array_equal(flights[0], flights[1])
    assert not np.array_equal(flights[0], flights[2])


def test_actuator_lag_rate_limit_and_clipping(paper_aircraft):
    vehicle = _vehicle(paper_aircraft, actuator_lags=True)
    elevator = paper_aircraft.input("elevator")
    vehicle.set_commands(elevator=10.0)  # far outside the limits
    assert vehicle.elevator.command == elevator.max
    assert vehicle.elevator.clipped_commands == 1
    positions = [vehicle.elevator.position]
    for _ in range(500):
        vehicle.step(1)
        positions.append(vehicle.elevator.position)
    steps = np.diff(positions)
    assert np.all(steps <= elevator.rate_limit_per_s * vehicle.dt_s + 1e-15)
    assert np.all(steps >= 0.0)
    assert positions[-1] == pytest.approx(elevator.max, abs=1e-6)
    assert max(positions) <= elevator.max


def test_commands_must_be_finite(paper_aircraft):
    vehicle = _vehicle(paper_aircraft)
    with pytest.raises(SimError, match="finite"):
        vehicle.set_commands(elevator=float("nan"))
    assert np.all(np.isfinite(vehicle.state))


def test_dryden_filters_have_the_stated_standard_deviation():
    sigma, speed = 2.5, 201.0
    a, b, c = dryden_filters(sigma, speed, 533.4, 300.0)
    continuous = c @ solve_continuous_lyapunov(a, -b @ b.T) @ c.T
    np.testing.assert_allclose(np.diag(continuous), [sigma**2, sigma**2], rtol=1e-9)
    turbulence = DrydenTurbulence(
        sigma_m_s=sigma, airspeed_m_s=speed, length_scale_u_m=533.4, length_scale_w_m=300.0,
        dt_s=0.002, rng=np.random.default_rng(0),
    )
    g = turbulence.noise_gain
    discrete = c @ solve_discrete_lyapunov(turbulence.ad, g @ g.T) @ c.T
    # exact discretization keeps the stationary variance (source: Van Loan 1978)
    np.testing.assert_allclose(np.diag(discrete), [sigma**2, sigma**2], rtol=1e-6)


def test_impulse_disturbance_follows_t_over_psi(paper_aircraft):
    vehicle = _vehicle(paper_aircraft)
    settings = vehicle_settings(paper_aircraft)
    e0 = np.array([0.02, -0.05])
    vehicle.apply_impulse(e0)
    times, got = [], []
    for _ in range(300):
        vehicle.step(5)
        times.append(vehicle.time_us / 1e6)
        got.append(vehicle.outputs_model())
    got = np.array(got)
    for i, name in enumerate(("airspeed", "pitch")):
        f = settings.impulse_filters[name]
        _, want = signal.impulse((f.t, f.psi), T=np.array(times))
        np.testing.assert_allclose(got[:, i], e0[i] * want, rtol=1e-7, atol=1e-10 * abs(e0[i]))


def test_impulse_needs_finite_values_and_a_filter(paper_aircraft):
    vehicle = _vehicle(paper_aircraft)
    with pytest.raises(SimError, match="finite"):
        vehicle.apply_impulse([float("inf"), 0.0])
    bare = dataclasses.replace(paper_aircraft, simulator={})
    vehicle = _vehicle(bare)
    with pytest.raises(SimError, match="no impulse-disturbance filter"):
        vehicle.apply_impulse([0.0, 0.1])


def test_sensor_delay_bias_and_noise(paper_aircraft):
    table = {
        **paper_aircraft.simulator,
        "sensors": {
            "airspeed": {"noise_std": 0.0, "bias": 0.5, "delay_s": 0.02},
            "pitch": {"noise_std": 0.01, "bias": 0.0, "delay_s": 0.0},
        },
    }
    aircraft = dataclasses.replace(paper_aircraft, simulator=table)
    vehicle = _vehicle(aircraft, sensor_noise=True)
    vehicle.set_commands(throttle=1.0)
    true_airspeed, measured_airspeed, pitch_error = [], [], []
    for _ in range(400):
        vehicle.step(1)
        snap = vehicle.snapshot()
        true_airspeed.append(snap.indicated_airspeed_m_s)
        measured_airspeed.append(snap.measured_airspeed_m_s)
        pitch_error.append(snap.measured_pitch_rad - snap.pitch_rad)
    delay = 10  # 0.02 s at 500 Hz
    np.testing.assert_allclose(np.array(measured_airspeed[delay:]) - 0.5, true_airspeed[:-delay], rtol=0, atol=1e-9)
    assert true_airspeed[-1] > true_airspeed[0]
    assert 0.008 < np.std(pitch_error) < 0.012


def test_altitude_integrates_the_climb_rate(paper_aircraft):
    vehicle = _vehicle(paper_aircraft, actuator_lags=True)
    vehicle.set_commands(elevator=paper_aircraft.input("elevator").trim - 0.01)  # nose up
    snaps = []
    for _ in range(200):
        vehicle.step(5)
        snaps.append(vehicle.snapshot())
    altitude = np.array([s.altitude_m for s in snaps])
    climb = np.array([s.climb_m_s for s in snaps])
    dt = 5 * vehicle.dt_s
    assert altitude[-1] > altitude[0]
    np.testing.assert_allclose(np.diff(altitude) / dt, 0.5 * (climb[1:] + climb[:-1]), rtol=1e-3, atol=1e-3)
    gamma = np.array([s.pitch_rad - s.alpha_rad for s in snaps])
    np.testing.assert_allclose(climb, [s.airspeed_m_s for s in snaps] * np.sin(gamma), rtol=1e-9)


def test_servo_lag_is_the_exact_first_order_response(paper_aircraft):
    vehicle = _vehicle(paper_aircraft, actuator_lags=True)
    tau_s = vehicle_settings(paper_aircraft).elevator_time_constant_s
    trim = paper_aircraft.input("elevator").trim
    step = 0.004  # small enough that the rate limit never binds
    vehicle.set_commands(elevator=trim + step)
    times, positions = [], []
    for k in range(60):
        vehicle.step(1 + k % 4)
        times.append(vehicle.time_us / 1e6)
        positions.append(vehicle.elevator.position)
    want = trim + step * (1.0 - np.exp(-np.array(times) / tau_s))  # source: closed form of tau p' = c - p
    np.testing.assert_allclose(positions, want, rtol=0, atol=1e-13)
