"""Lockstep over real UDP with a pymavlink client: analytic match, determinism, impulse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil
from scipy import signal

from hil.sim import SimConfig, run_simulator_thread
from hil.sim.settings import vehicle_settings

mavlink = mavutil.mavlink
FRAME_END = "HIL_STATE_QUATERNION"
LEAVE_ALONE = 65535


def _frame(client) -> list:
    """Messages up to and including the frame's HIL_STATE_QUATERNION."""
    out = []
    while True:
        msg = client.recv(timeout_s=5.0)
        assert msg is not None, "no lockstep frame within 5 s"
        out.append(msg)
        if msg.get_type() == FRAME_END:
            return out


def _by_type(frame: list) -> dict:
    return {m.get_type(): m for m in frame}


def _leave_alone(client) -> None:
    client.mav.rc_channels_override_send(1, 1, *([LEAVE_ALONE] * 8))


def _float32_slack(values) -> np.ndarray:
    return np.abs(np.spacing(np.abs(np.asarray(values, dtype=np.float32)))).astype(float)


def test_lockstep_step_response_equals_the_analytic_response(paper_aircraft, analytic_outputs, make_client):
    config = SimConfig(lockstep=True, turbulence="off", sensor_noise=False, actuator_lags=False, lockstep_timeout_s=5.0)
    elevator, throttle = paper_aircraft.input("elevator"), paper_aircraft.input("throttle")
    airspeed, pitch = paper_aircraft.output("airspeed"), paper_aircraft.output("pitch")
    step_frame, frames = 5, 150
    norm = np.float32(2.0 * (elevator.trim + 0.01 - elevator.min) / (elevator.max - elevator.min) - 1.0)
    throttle_cmd = np.float32(throttle.trim + 0.1)
    applied = elevator.min + (float(norm) + 1.0) * 0.5 * (elevator.max - elevator.min)
    du = np.array([applied - elevator.trim, float(throttle_cmd) - throttle.trim])
    controls = [0.0] * 16
    controls[1], controls[3] = float(norm), float(throttle_cmd)
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        samples = []
        for k in range(frames):
            frame = _by_type(_frame(client))
            samples.append(frame)
            if k < step_frame:
                _leave_alone(client)
            else:
                client.mav.hil_actuator_controls_send(frame[FRAME_END].time_usec, controls, 0, 1)
        stats = sim.stats()
    assert stats["lockstep_timeouts"] == 0 and stats["rejected_total"] == 0
    period_us = 20_000
    assert [f[FRAME_END].time_usec for f in samples] == [k * period_us for k in range(frames)]
    assert [f["ATTITUDE"].time_boot_ms for f in samples] == [k * 20 for k in range(frames)]
    t = np.array([f[FRAME_END].time_usec for f in samples]) / 1e6 - step_frame * period_us / 1e6
    want = np.zeros((frames, 2))
    want[t > 0] = analytic_outputs(paper_aircraft, du, t[t > 0])
    want_airspeed = airspeed.trim + airspeed.per_model_unit * want[:, 0]
    want_pitch = pitch.trim + pitch.per_model_unit * want[:, 1]
    got_airspeed = np.array([f["VFR_HUD"].airspeed for f in samples])
    got_pitch = np.array([f["ATTITUDE"].pitch for f in samples])
    # 1e-6 of the response amplitude, plus the float32 rounding of the wire field
    amplitude = np.max(np.abs(want), axis=0) * [airspeed.per_model_unit, pitch.per_model_unit]
    assert np.all(np.abs(got_airspeed - want_airspeed) <= 1e-6 * amplitude[0] + _float32_slack(want_airspeed))
    assert np.all(np.abs(got_pitch - want_pitch) <= 1e-6 * amplitude[1] + _float32_slack(want_pitch))
    assert amplitude[0] > 0.5 and amplitude[1] > 0.05  # the step really moved the aircraft


def _flight(seed: int, make_client) -> list[tuple[str, bytes]]:
    config = SimConfig(lockstep=True, seed=seed, turbulence="moderate", lockstep_timeout_s=5.0)
    payloads = []
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        for k in range(120):
            frame = _frame(client)
            payloads += [(m.get_type(), bytes(m.get_payload())) for m in frame]
            if k == 30:
                client.mav.command_long_send(1, 1, 31010, 0, 0.01, -0.02, 0, 0, 0, 0, 0)
            if k % 3 == 0:
                client.mav.rc_channels_override_send(1, 1, 0, 1500 + 4 * k, 1650, 0, 0, 0, 0, 0)
            else:
                controls = [0.0] * 16
                controls[1], controls[3] = 0.2 * math.sin(0.1 * k), 0.6 + 0.1 * math.cos(0.05 * k)
                client.mav.hil_actuator_controls_send(frame[-1].time_usec, controls, 0, 1)
    return payloads


def test_lockstep_is_deterministic_byte_for_byte(make_client):
    first, second, other_seed = _flight(11, make_client), _flight(11, make_client), _flight(12, make_client)
    assert len(first) > 360
    assert first == second
    assert [p for p in first if p[0] == "ATTITUDE"] != [p for p in other_seed if p[0] == "ATTITUDE"]


def test_impulse_command_adds_the_papers_output_disturbance(paper_aircraft, make_client):
    config = SimConfig(lockstep=True, turbulence="off", sensor_noise=False, actuator_lags=False, lockstep_timeout_s=5.0)
    e0 = (0.002, 0.01)
    impulse_frame, frames = 3, 120
    acks, pitch_samples, times = [], [], []
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        for k in range(frames):
            frame = _frame(client)
            acks += [m for m in frame if m.get_type() == "COMMAND_ACK"]
            pitch_samples.append(_by_type(frame)["ATTITUDE"].pitch)
            times.append(frame[-1].time_usec / 1e6)
            if k == impulse_frame:
                client.mav.command_long_send(1, 1, 31010, 0, e0[0], e0[1], 0, 0, 0, 0, 0)
            _leave_alone(client)
    assert [(a.command, a.result) for a in acks] == [(31010, mavlink.MAV_RESULT_ACCEPTED)]
    settings = vehicle_settings(paper_aircraft)
    t = np.array(times) - times[impulse_frame]
    after = t > 0
    f = settings.impulse_filters["pitch"]
    _, w = signal.impulse((f.t, f.psi), T=t[after])
    # Pitch output: plant response to the airspeed disturbance is nil (output disturbance),
    # so pitch = trim + e0_pitch * impulse response of t/psi.
    want = paper_aircraft.output("pitch").trim + e0[1] * w
    got = np.array(pitch_samples)[after]
    assert np.all(np.abs(got - want) <= 1e-6 * np.max(np.abs(e0[1] * w)) + _float32_slack(want))
    assert np.all(np.array(pitch_samples)[~after] == np.float32(paper_aircraft.output("pitch").trim))


def test_no_answer_is_reported_and_the_frame_repeated(make_client):
    config = SimConfig(lockstep=True, lockstep_timeout_s=0.3)
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        first = _frame(client)
        text = client.recv("STATUSTEXT", timeout_s=3.0)
        repeat = client.recv(FRAME_END, timeout_s=3.0)
        stats = sim.stats()
    assert text is not None and "no answer" in text.text
    assert repeat.time_usec == first[-1].time_usec  # the simulator did not advance
    assert stats["lockstep_timeouts"] >= 1 and stats["steps"] == 0


@pytest.mark.parametrize("answer", ["unflagged HIL_ACTUATOR_CONTROLS", "override from another system"])
def test_only_a_proper_answer_advances(answer, make_client):
    config = SimConfig(lockstep=True, lockstep_timeout_s=5.0)
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        _frame(client)
        if answer.startswith("unflagged"):
            client.mav.hil_actuator_controls_send(0, [0.0] * 16, 0, 0)
        else:
            client.mav.srcSystem = 42
            _leave_alone(client)
            client.mav.srcSystem = 255
        stray = client.recv(FRAME_END, timeout_s=0.5)
        _leave_alone(client)
        following = client.recv(FRAME_END, timeout_s=5.0)
    assert stray is None
    assert following is not None and following.time_usec == 20_000


def test_clipped_commands_show_in_servo_output_and_counters(paper_aircraft, make_client):
    config = SimConfig(lockstep=True, actuator_lags=False, lockstep_timeout_s=5.0, rates_hz={"SERVO_OUTPUT_RAW": 50.0})
    controls = [0.0] * 16
    controls[1], controls[3] = 1.7, -0.4  # beyond full nose-down elevator and below idle
    with run_simulator_thread(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        frame = _frame(client)
        client.mav.hil_actuator_controls_send(frame[-1].time_usec, controls, 0, 1)
        servo = _by_type(_frame(client))["SERVO_OUTPUT_RAW"]
        stats = sim.stats()
    assert (servo.servo2_raw, servo.servo3_raw) == (2000, 1000)
    assert stats["elevator_rad"] == paper_aircraft.input("elevator").max
    assert stats["throttle_norm"] == paper_aircraft.input("throttle").min
    assert stats["clipped_commands"] == 2
