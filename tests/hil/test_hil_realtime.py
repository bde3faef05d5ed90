"""Real time over real UDP: the simulator in its own process, a pymavlink client.

Rates are measured over a few seconds of wall clock and allowed 10 % (the
machine is shared); everything else is checked on the simulator's own stamps.
"""

from __future__ import annotations

import itertools
import socket
import time
from collections import Counter, defaultdict

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from hil.sim import DEFAULT_RATES_HZ, SimConfig, run_simulator_process

mavlink = mavutil.mavlink
QUIET = dict(turbulence="off", sensor_noise=False, actuator_lags=False)


def _float32_slack(values) -> np.ndarray:
    return np.abs(np.spacing(np.abs(np.asarray(values, dtype=np.float32)))).astype(float)


def test_telemetry_rates_units_and_identity(make_client):
    window_s = 3.0
    with run_simulator_process(SimConfig()) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        start = time.monotonic()
        messages = client.collect(window_s)
        elapsed = time.monotonic() - start
        stats = sim.stats()
    counts = Counter(m.get_type() for m in messages)
    for name in ("ATTITUDE", "VFR_HUD", "HIL_STATE_QUATERNION", "GLOBAL_POSITION_INT", "SERVO_OUTPUT_RAW"):
        rate = counts[name] / elapsed
        assert rate == pytest.approx(DEFAULT_RATES_HZ[name], rel=0.10), (name, counts[name], elapsed, stats["realtime_slips"])
    assert abs(counts["HEARTBEAT"] - window_s * DEFAULT_RATES_HZ["HEARTBEAT"]) <= 1
    assert abs(counts["SYS_STATUS"] - window_s * DEFAULT_RATES_HZ["SYS_STATUS"]) <= 1
    heartbeat = next(m for m in messages if m.get_type() == "HEARTBEAT")
    assert (heartbeat.get_srcSystem(), heartbeat.get_srcComponent()) == (1, 1)
    assert heartbeat.type == mavlink.MAV_TYPE_FIXED_WING
    stamps = defaultdict(list)
    for m in messages:
        if m.get_type() in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            stamps[m.get_type()].append(m.time_boot_ms)
        elif m.get_type() in ("HIL_STATE_QUATERNION", "SERVO_OUTPUT_RAW"):
            stamps[m.get_type()].append(m.time_usec)
    for name, values in stamps.items():
        assert np.all(np.diff(values) > 0), f"{name} stamps not increasing"
    # simulated time runs with the wall clock (speedup 1)
    span_s = (stamps["HIL_STATE_QUATERNION"][-1] - stamps["HIL_STATE_QUATERNION"][0]) / 1e6
    assert span_s == pytest.approx(elapsed, rel=0.10)
    hud = [m for m in messages if m.get_type() == "VFR_HUD"]
    assert all(100.0 < m.airspeed < 320.0 and m.heading == 90 for m in hud)  # m/s; course east
    position = [m for m in messages if m.get_type() == "GLOBAL_POSITION_INT"]
    assert all(abs(m.alt - 3_000_000) < 50_000 and m.hdg == 9000 for m in position)  # mm MSL; cdeg
    assert position[-1].lon > position[0].lon  # flying east
    east_m_s = np.mean([m.vy for m in position]) / 100.0
    assert east_m_s == pytest.approx(201.0, rel=0.05)


def test_set_message_interval_and_request_data_stream(make_client):
    with run_simulator_process(SimConfig(**QUIET)) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        client.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000, 0, 0, 0, 0, 0)
        ack = client.recv("COMMAND_ACK", timeout_s=5.0)
        client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 0, 0)  # stop
        # a reply to a request sent after the stop: what follows it was sent after the stop took effect
        client.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0
        )
        assert client.recv("MESSAGE_INTERVAL", timeout_s=5.0) is not None
        messages = client.collect(2.0)
        client.mav.command_long_send(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)
        interval = client.recv("MESSAGE_INTERVAL", timeout_s=5.0)
        client.mav.command_long_send(1, 1, 42424, 0, 0, 0, 0, 0, 0, 0, 0)
        unsupported = client.recv("COMMAND_ACK", timeout_s=5.0)
        client.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        version = client.recv("AUTOPILOT_VERSION", timeout_s=5.0)
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED)
    attitude_ms = [m.time_boot_ms for m in messages if m.get_type() == "ATTITUDE"]
    assert len(attitude_ms) >= 15
    assert set(np.diff(attitude_ms)) == {100}  # 10 Hz on the simulator's clock
    assert not [m for m in messages if m.get_type() == "GLOBAL_POSITION_INT"]
    assert [m for m in messages if m.get_type() == "VFR_HUD"]  # others unchanged
    assert interval.interval_us == 100_000
    assert (unsupported.command, unsupported.result) == (42424, mavlink.MAV_RESULT_UNSUPPORTED)
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_parameters_answer_list_and_read(make_client):
    with run_simulator_process(SimConfig(seed=5, **QUIET)) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        client.mav.param_request_list_send(1, 1)
        values = {}
        while True:
            msg = client.recv("PARAM_VALUE", timeout_s=2.0)
            if msg is None:
                break
            values[msg.param_id] = msg
            if len(values) == msg.param_count:
                break
        client.mav.param_request_read_send(1, 1, b"RC_OVERRIDE_TIME", -1)
        single = client.recv("PARAM_VALUE", timeout_s=5.0)
    assert len(values) == next(iter(values.values())).param_count
    assert values["SIM_SEED"].param_value == 5.0
    assert values["SIM_CTRL_SYSID"].param_value == 255.0
    assert single.param_id == "RC_OVERRIDE_TIME" and single.param_value == pytest.approx(3.0)


def test_real_time_step_response_equals_the_analytic_response(paper_aircraft, analytic_outputs, make_client):
    airspeed, pitch = paper_aircraft.output("airspeed"), paper_aircraft.output("pitch")
    elevator, throttle = paper_aircraft.input("elevator"), paper_aircraft.input("throttle")
    elevator_pwm, throttle_pwm = 1480, 1750
    elevator_cmd = elevator.min + ((elevator_pwm - 1500) / 500 + 1.0) * 0.5 * (elevator.max - elevator.min)
    du = np.array([elevator_cmd - elevator.trim, (throttle_pwm - 1000) / 1000 - throttle.trim])
    with run_simulator_process(SimConfig(**QUIET)) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        client.mav.rc_channels_override_send(1, 1, 0, elevator_pwm, throttle_pwm, 0, 0, 0, 0, 0)
        messages = client.collect(2.0)
        stats = sim.stats()
    t_cmd_s = stats["last_command_time_us"] / 1e6
    assert stats["accepted_commands"] == 1
    times, got_pitch, got_airspeed = [], [], []
    for previous, msg in itertools.pairwise(messages):
        # VFR_HUD carries no stamp: it is sent right after the ATTITUDE of the same step
        if msg.get_type() == "VFR_HUD" and previous.get_type() == "ATTITUDE":
            times.append(previous.time_boot_ms / 1e3)
            got_pitch.append(previous.pitch)
            got_airspeed.append(msg.airspeed)
    t = np.array(times) - t_cmd_s
    assert np.sum(t > 0) > 60
    want = np.zeros((len(t), 2))
    want[t > 0] = analytic_outputs(paper_aircraft, du, t[t > 0])
    want_airspeed = airspeed.trim + airspeed.per_model_unit * want[:, 0]
    want_pitch = pitch.trim + pitch.per_model_unit * want[:, 1]
    amplitude = np.max(np.abs(want), axis=0) * [airspeed.per_model_unit, pitch.per_model_unit]
    assert amplitude[0] > 0.1 and amplitude[1] > 0.01
    assert np.all(np.abs(np.array(got_airspeed) - want_airspeed) <= 1e-6 * amplitude[0] + _float32_slack(want_airspeed))
    assert np.all(np.abs(np.array(got_pitch) - want_pitch) <= 1e-6 * amplitude[1] + _float32_slack(want_pitch))


def _servo(client, predicate, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.recv("SERVO_OUTPUT_RAW", timeout_s=deadline - time.monotonic())
        if msg is not None and predicate(msg):
            return msg
    return None


def test_override_lapses_after_its_timeout_and_release_is_immediate(make_client):
    config = SimConfig(speedup=4.0, **QUIET)
    trim_elevator_pwm, trim_throttle_pwm = 1471, 1600  # -0.02 rad over [-0.35, 0.35]; 0.6
    with run_simulator_process(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        client.mav.rc_channels_override_send(1, 1, 0, 1700, 1800, 0, 0, 0, 0, 0)
        moved = _servo(client, lambda m: m.servo2_raw == 1700 and m.servo3_raw == 1800, 5.0)
        t_cmd_us = sim.stats()["last_command_time_us"]
        back = _servo(client, lambda m: m.servo2_raw == trim_elevator_pwm and m.servo3_raw == trim_throttle_pwm, 5.0)
        lapse_stats = sim.stats()
        client.mav.rc_channels_override_send(1, 1, 0, 1700, 1800, 0, 0, 0, 0, 0)
        assert _servo(client, lambda m: m.servo2_raw == 1700, 5.0) is not None
        client.mav.rc_channels_override_send(1, 1, 0, 0, 65535, 0, 0, 0, 0, 0)  # release elevator only
        released_at = sim.stats()
        first_after = _servo(client, lambda m: m.time_usec > released_at["time_s"] * 1e6 + 2000, 5.0)
        release_stats = sim.stats()
    assert moved is not None and back is not None
    lapse_s = (back.time_usec - t_cmd_us) / 1e6
    assert 3.0 <= lapse_s <= 3.0 + 0.1 + 1e-6  # SERVO_OUTPUT_RAW at 10 Hz
    assert lapse_stats["override_lapses"] == 2
    assert release_stats["elevator_command_rad"] == -0.02
    assert (first_after.servo2_raw, first_after.servo3_raw) == (trim_elevator_pwm, 1800)


def _wait_stats(sim, predicate, what: str, timeout_s: float = 10.0) -> dict:
    """The simulator's stats once ``predicate`` holds for them (polled; fails after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while not predicate(stats := sim.stats()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}: {stats}"
        time.sleep(0.01)
    return stats


def _wait_read(sim, before: dict, n: int) -> dict:
    """The simulator's stats once it has read ``n`` more datagrams than in ``before``."""
    return _wait_stats(sim, lambda stats: stats["datagrams_in"] >= before["datagrams_in"] + n, f"{n} datagrams read")


def test_bad_input_is_counted_by_kind_and_never_reaches_the_state(make_client):
    config = SimConfig(flood_packets_per_s=500.0, flood_burst_packets=100, **QUIET)
    with run_simulator_process(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            ours = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
            stranger = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
            good = ours.heartbeat_encode(18, 8, 0, 0, 0).pack(ours)
            nan_controls = [float("nan")] + [0.0] * 15
            inf_controls = [0.0, float("inf")] + [0.0] * 14
            bad_crc = bytearray(good)
            bad_crc[-1] ^= 0xFF
            unknown = bytearray(good)
            unknown[7:10] = b"\x77\x77\x00"
            sends = {
                "garbage": [b"\x00\x01hello, not mavlink"],
                "truncated": [good[:-4]],
                "bad_crc": [bytes(bad_crc)],
                "unknown_id": [bytes(unknown)],
                "wrong_sysid": [
                    stranger.hil_actuator_controls_encode(0, [0.5] * 16, 0, 1).pack(stranger),
                    stranger.rc_channels_override_encode(1, 1, 0, 1900, 1900, 0, 0, 0, 0, 0).pack(stranger),
                ],
                "non_finite": [
                    ours.hil_actuator_controls_encode(0, nan_controls, 0, 1).pack(ours),
                    ours.hil_actuator_controls_encode(0, inf_controls, 0, 1).pack(ours),
                ],
                "pwm_out_of_range": [ours.rc_channels_override_encode(1, 1, 0, 3000, 1500, 0, 0, 0, 0, 0).pack(ours)],
            }
            before_sends = sim.stats()
            for packets in sends.values():
                for packet in packets:
                    raw.sendto(packet, ("127.0.0.1", sim.port))
                    time.sleep(0.01)  # paced below the flood limit
            before_fuzz = _wait_read(sim, before_sends, sum(len(packets) for packets in sends.values()))
            rng = np.random.default_rng(1)
            for _ in range(100):  # random bytes, some starting with a MAVLink 2 marker
                noise = rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
                raw.sendto(noise if rng.random() < 0.5 else b"\xfd" + noise, ("127.0.0.1", sim.port))
                time.sleep(0.002)
            before_flood = _wait_read(sim, before_fuzz, 100)
            for _ in range(3000):
                raw.sendto(good, ("127.0.0.1", sim.port))
            _wait_stats(sim, lambda stats: stats["rejected"]["flood"] > 0, "the flood to be rejected")
            texts = [m.text for m in client.collect(1.5) if m.get_type() == "STATUSTEXT"]
            status = client.recv("SYS_STATUS", timeout_s=3.0)
            before_command = sim.stats()
            client.mav.rc_channels_override_send(1, 1, 0, 1600, 0, 0, 0, 0, 0, 0)
            after = _wait_read(sim, before_command, 1)
        finally:
            raw.close()
    expected = {kind: len(packets) for kind, packets in sends.items()}
    assert {k: before_fuzz["rejected"][k] for k in expected} == expected
    assert before_flood["rejected_total"] - before_fuzz["rejected_total"] >= 100  # each random datagram counted
    assert before_flood["accepted_commands"] == 0
    assert before_flood["elevator_command_rad"] == -0.02 and before_flood["throttle_command_norm"] == 0.6
    assert after["rejected"]["flood"] > 0
    assert after["accepted_commands"] == 1  # the simulator still takes a good command
    assert np.isfinite([after["airspeed_m_s"], after["pitch_rad"], after["elevator_rad"], after["throttle_norm"]]).all()
    assert any(t.startswith("rejected non_finite") for t in texts)
    assert any(t.startswith("rejected flood") for t in texts)
    assert status.errors_comm >= sum(expected.values())
    assert status.errors_count1 == after["rejected"]["bad_crc"] >= 1
