"""The Bridge core, fed real pymavlink bytes: deviation form, failsafe, determinism, outputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import (
    FlyConfig,
    LinkConfig,
    OutputConfig,
    RcChannel,
    RcMapping,
    SimulatorConfig,
    TimingConfig,
    WingLeveller,
    parse_config_toml,
)
from autopilot.errors import ConfigError
from autopilot.scenario import parse_scenario_toml
from design.discretize import zoh
from design.prediction import simulate_sampled_loop

PERIOD_NS = 20_000_000
SCENARIO = """
name = "small"
duration_s = 30.0
[[airspeed_m_s]]
kind = "step"
at_s = 1.0
delta = 0.08
[[pitch_rad]]
kind = "step"
at_s = 15.0
delta = 0.01
"""


def _scenario(text: str = SCENARIO):
    return parse_scenario_toml(text, source="test")


def _lockstep_flight(paper, scenario, ticks: int, config: FlyConfig, VehicleEncoder):
    """The bridge against the controller file's own plant, frames as the simulator sends them."""
    c = paper.controller
    bridge = Bridge(c, scenario, config)
    vehicle = VehicleEncoder()
    Phi, Gam = zoh(c.plant_F, c.plant_G, c.dt_s)
    x = np.zeros(4)
    ys, outs, chunks = [], [], []
    for k in range(ticks):
        y = c.plant_H @ x
        airspeed, pitch = 201.0 + 201.0 * y[0], 0.04 + y[1]
        frame = []
        if k % 50 == 0:
            frame.append(vehicle.heartbeat())
        frame += [vehicle.vfr_hud(airspeed), vehicle.attitude(pitch, k * 20), vehicle.hil_state(k * 20_000, airspeed, pitch)]
        arrival = 1_000_000 + k * PERIOD_NS
        for data in frame:
            bridge.on_packet(data, arrival)
            chunks.append((data, arrival))
        out = bridge.tick(arrival + 1000, k * c.dt_s)
        u = (np.array(out.command) - [-0.02, 0.6]) / [1.0, 1.0]
        x = Phi @ x + Gam @ u
        ys.append(y)
        outs.append(out)
    return bridge, np.array(ys), outs, chunks


def test_lockstep_loop_matches_the_design_prediction(paper, vehicle_encoder) -> None:
    # Source: design.prediction.simulate_sampled_loop. The bytes carry VFR_HUD.airspeed as float32, so the
    # airspeed agrees to float32 resolution at 201 m/s (1.5e-5 m/s = 7.6e-8 V0), pitch to float32 of 0.05 rad.
    c = paper.controller
    scenario = _scenario()
    ticks = 1500
    _, ys, outs, _ = _lockstep_flight(paper, scenario, ticks, FlyConfig(timing=TimingConfig(lockstep=True)), vehicle_encoder)
    assert all(o.engaged for o in outs)
    t = np.arange(ticks) * c.dt_s
    r = np.array([scenario.offsets(tt) for tt in t]) / [201.0, 1.0]
    pred = simulate_sampled_loop(c, r)
    step = np.array([0.08 / 201.0, 0.01])
    rms = np.sqrt(np.mean((ys - pred.y_model) ** 2, axis=0))
    assert np.all(rms < 1e-4 * step)


def test_replay_from_texts_is_bit_identical(paper, vehicle_encoder) -> None:
    # What replay does: a Bridge built from the attached texts, fed the same packets at the same instants.
    config = FlyConfig(timing=TimingConfig(lockstep=True))
    scenario = _scenario()
    _bridge, _, outs, chunks = _lockstep_flight(paper, scenario, 300, config, vehicle_encoder)
    replay = Bridge.from_texts(paper.text, SCENARIO, config.to_toml())
    index = 0
    for out in outs:
        while index < len(chunks) and chunks[index][1] <= out.tick_mono_ns:
            replay.on_packet(*chunks[index])
            index += 1
        again = replay.tick(out.tick_mono_ns, out.flight_time_s)
        assert again.packets == out.packets
        assert again.command == out.command
        assert again.records == out.records


def _realtime(paper, VehicleEncoder, **groups):
    return Bridge(paper.controller, _scenario(), FlyConfig(**groups)), VehicleEncoder()


def _feed(bridge, vehicle, now_ns, airspeed=201.0, pitch=0.04, heartbeat=False):
    if heartbeat:
        bridge.on_packet(vehicle.heartbeat(), now_ns)
    bridge.on_packet(vehicle.vfr_hud(airspeed), now_ns)
    bridge.on_packet(vehicle.attitude(pitch, now_ns // 1_000_000), now_ns)


def test_stale_telemetry_trips_within_one_tick_and_resumes_bumplessly(paper, vehicle_encoder) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder, link=LinkConfig(telemetry_timeout_ticks=4))
    t = 0
    _feed(bridge, vehicle, t, heartbeat=True)
    outs = []
    last_arrival = 0
    for k in range(60):
        t = k * PERIOD_NS + 100
        if k < 20 or k >= 40:
            _feed(bridge, vehicle, t - 50, airspeed=201.3, pitch=0.045, heartbeat=(k % 25 == 0))
            if k < 20:
                last_arrival = t - 50
        outs.append(bridge.tick(t, k * 0.02))
    trip = next(k for k, o in enumerate(outs) if k > 0 and not o.engaged)
    age_at_trip = outs[trip].tick_mono_ns - last_arrival
    timeout_ns = 4 * PERIOD_NS
    assert timeout_ns < age_at_trip <= timeout_ns + PERIOD_NS
    assert outs[trip - 1].engaged
    assert outs[trip].command == pytest.approx((-0.02, 0.6))
    assert any(r[0] == "/events" and r[2]["name"] == "failsafe" for r in outs[trip].records)
    resume = next(k for k in range(trip, 60) if outs[k].engaged)
    assert resume == 40
    # Bumpless: the first command after re-engage is the command held during the failsafe (trim).
    assert outs[resume].command == pytest.approx(outs[resume - 1].command, abs=1e-12)


def test_rejected_measurements_are_counted_and_fail_safe(paper, vehicle_encoder) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder)
    _feed(bridge, vehicle, 0, heartbeat=True)
    assert bridge.tick(1000, 0.0).engaged
    bridge.on_packet(vehicle.vfr_hud(math.nan), 2000)
    out = bridge.tick(3000, 0.02)
    assert not out.engaged
    bridge.on_packet(vehicle.attitude(1.5), 4000)
    bridge.on_packet(vehicle.vfr_hud(201.0), 4000)
    assert not bridge.tick(5000, 0.04).engaged
    bridge.on_packet(vehicle.attitude(0.04), 6000)
    assert bridge.tick(7000, 0.06).engaged
    assert bridge.counters.rejected == {"airspeed": 1, "pitch": 1}
    rejected = [r for r in out.records if r[0] == "/telemetry" and not r[2]["accepted"]]
    assert rejected and "nan" in rejected[0][2]["reject_reason"]


def test_other_systems_and_garbage_are_ignored_and_counted(paper, vehicle_encoder) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder)
    other = vehicle_encoder(system=7)
    _feed(bridge, vehicle, 0, heartbeat=True)
    bridge.on_packet(other.vfr_hud(150.0), 10)
    bridge.on_packet(bytes(range(256)), 20)
    frame = bytearray(vehicle.vfr_hud(180.0))
    frame[-1] ^= 0xFF
    bridge.on_packet(bytes(frame), 30)
    out = bridge.tick(1000, 0.0)
    assert out.measured == pytest.approx((201.0, 0.04))
    assert bridge.counters.other_system == 1
    assert bridge.counters.bad_data >= 1


def test_heartbeat_loss_fails_safe(paper, vehicle_encoder) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder, link=LinkConfig(heartbeat_timeout_s=1.0))
    _feed(bridge, vehicle, 0, heartbeat=True)
    engaged = []
    for k in range(80):
        t = k * PERIOD_NS
        _feed(bridge, vehicle, t)
        engaged.append(bridge.tick(t + 10, k * 0.02).engaged)
    first_off = engaged.index(False)
    assert first_off * PERIOD_NS + 10 > 1_000_000_000 >= (first_off - 1) * PERIOD_NS + 10


def test_heartbeat_and_message_interval_requests(paper, vehicle_encoder, decode) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder)
    first = decode(bridge.tick(0, 0.0).packets)
    assert first[0].get_type() == "HEARTBEAT"
    assert first[0].get_srcSystem() == 255 and first[0].get_srcComponent() == 191
    _feed(bridge, vehicle, 10, heartbeat=True)
    sent = decode(bridge.tick(PERIOD_NS, 0.02).packets)
    requests = [m for m in sent if m.get_type() == "COMMAND_LONG"]
    assert {int(m.param1) for m in requests} == {mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_ATTITUDE}
    assert all(m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and m.param2 == 20_000 for m in requests)
    heartbeats = 0
    for k in range(2, 160):
        heartbeats += sum(m.get_type() == "HEARTBEAT" for m in decode(bridge.tick(k * PERIOD_NS, k * 0.02).packets))
    assert heartbeats == 3  # at 1 s, 2 s and 3 s of the tick clock (3.18 s flown)


def test_the_stream_requested_is_the_one_the_measurement_reads(paper, vehicle_encoder, decode) -> None:
    # measurement = "hil_state" reads HIL_STATE_QUATERNION: that is the stream to ask for at the loop rate
    bridge, vehicle = _realtime(paper, vehicle_encoder, link=LinkConfig(measurement="hil_state"))
    bridge.tick(0, 0.0)
    _feed(bridge, vehicle, 10, heartbeat=True)
    requests = [m for m in decode(bridge.tick(PERIOD_NS, 0.02).packets) if m.get_type() == "COMMAND_LONG"]
    assert [int(m.param1) for m in requests] == [mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION]
    assert requests[0].command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and requests[0].param2 == 20_000


def test_do_change_speed_moves_the_airspeed_setpoint_and_is_acked(paper, vehicle_encoder, decode) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder)
    gcs = vehicle_encoder(system=255, component=190)
    _feed(bridge, vehicle, 0, heartbeat=True)
    bridge.on_packet(gcs.change_speed(205.0), 5)
    out = bridge.tick(100, 0.0)
    assert out.setpoint[0] == pytest.approx(205.0)
    acks = [m for m in decode(out.packets) if m.get_type() == "COMMAND_ACK"]
    assert acks[0].result == mavlink.MAV_RESULT_ACCEPTED and acks[0].target_system == 255 and acks[0].target_component == 190
    bridge.on_packet(gcs.change_speed(900.0), 200)
    out = bridge.tick(300, 0.02)
    assert out.setpoint[0] == pytest.approx(205.0)
    assert [m.result for m in decode(out.packets) if m.get_type() == "COMMAND_ACK"] == [mavlink.MAV_RESULT_DENIED]
    assert bridge.setpoint(2.0)[0] == pytest.approx(205.08)


def test_rc_override_pwm_channels_and_release(paper, vehicle_encoder, decode) -> None:
    rc = RcMapping(elevator=RcChannel(channel=2, reversed=True), throttle=RcChannel(channel=3))
    bridge, vehicle = _realtime(paper, vehicle_encoder, output=OutputConfig(kind="rc-override", rc=rc))
    _feed(bridge, vehicle, 0, heartbeat=True)
    out = bridge.tick(10, 0.0)
    (override,) = [m for m in decode(out.packets) if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    # Trim elevator -0.02 rad over [-0.35, 0.35] is norm -0.0571, reversed +0.0571 -> 1500 + 28.6 = 1529 us;
    # trim throttle 0.6 -> 1000 + 600 = 1600 us. Channels 1, 4-8 left alone (UINT16_MAX), 9-18 ignored (0).
    assert (override.chan2_raw, override.chan3_raw) == (1529, 1600)
    assert override.chan1_raw == 65535 and override.chan4_raw == 65535 and override.chan9_raw == 0
    assert override.target_system == 1
    command = next(r[2] for r in out.records if r[0] == "/command")
    assert (command["elevator_pwm_us"], command["throttle_pwm_us"]) == (1529, 1600)
    bridge.on_packet(vehicle.vfr_hud(math.inf), 20)
    (released,) = [m for m in decode(bridge.tick(30, 0.02).packets) if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert (released.chan2_raw, released.chan3_raw) == (0, 0)
    (final,) = decode(bridge.stop(40, "test").packets)
    assert (final.chan2_raw, final.chan3_raw, final.chan1_raw) == (0, 0, 65535)


def test_wing_leveller_commands_opposite_roll(paper, vehicle_encoder, decode) -> None:
    leveller = WingLeveller(enabled=True, kp_per_rad=1.0, kd_per_rad_s=0.0)
    bridge, vehicle = _realtime(paper, vehicle_encoder, output=OutputConfig(kind="rc-override", wing_leveller=leveller))
    bridge.on_packet(vehicle.heartbeat(), 0)
    bridge.on_packet(vehicle.vfr_hud(201.0), 0)
    bridge.on_packet(vehicle.attitude(0.04, 0, roll_rad=0.2), 0)
    (override,) = [m for m in decode(bridge.tick(10, 0.0).packets) if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert override.chan1_raw == 1400  # right wing down 0.2 rad -> norm -0.2 -> 1500 - 100 us


def test_disturbance_sent_only_when_flying_the_builtin_simulator(paper, decode) -> None:
    text = SCENARIO + "\n[[disturbance]]\nat_s = 0.5\ne0 = [0.002, 0.01]\n"
    for enabled in (True, False):
        bridge = Bridge(paper.controller, _scenario(text), FlyConfig(simulator=SimulatorConfig(disturbances=enabled)))
        sent = []
        for k in range(40):
            sent += decode(bridge.tick(k * PERIOD_NS, k * 0.02).packets)
        impulses = [m for m in sent if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_USER_1]
        if enabled:
            assert len(impulses) == 1
            assert (impulses[0].param1, impulses[0].param2) == pytest.approx((0.002, 0.01))
        else:
            assert impulses == []


def test_controller_rate_must_match_the_loop_rate(paper) -> None:
    with pytest.raises(ConfigError, match="rate_hz"):
        Bridge(paper.controller, _scenario(), FlyConfig(timing=TimingConfig(rate_hz=100.0)))


def test_config_round_trips_through_toml() -> None:
    config = FlyConfig(
        link=LinkConfig(connect="udpin:127.0.0.1:14550"),
        timing=TimingConfig(rate_hz=100),
        output=OutputConfig(
            kind="rc-override",
            rc=RcMapping(elevator=RcChannel(channel=2, reversed=True)),
            wing_leveller=WingLeveller(enabled=True, kp_per_rad=2.0),
        ),
    )
    assert parse_config_toml(config.to_toml()) == config
    assert_allclose(config.timing.period_ns, 10_000_000)


def test_flight_series_is_a_bounded_ring_in_time_order() -> None:
    from autopilot.bridge import TickOutput
    from autopilot.flight_series import FlightSeries

    series = FlightSeries(capacity=5)
    for k in range(8):
        out = TickOutput(
            tick=k, tick_mono_ns=1000 * k, flight_time_s=0.02 * k, packets=(), records=[], engaged=k % 2 == 0,
            command=(-0.02, 0.6), setpoint=(201.0, 0.04), measured=None, telemetry_arrival_mono_ns=None,
        )
        series.add(out, 1.0, 2.0, float("nan"), 0)
        assert len(series) == min(k + 1, 5)
    assert series.wrapped and series.ticks == 8
    assert series.tick_mono_ns.tolist() == [3000, 4000, 5000, 6000, 7000]
    assert series.engaged.tolist() == [False, True, False, True, False]
    with pytest.raises(AttributeError):
        series.no_such_field  # noqa: B018


def test_tick_in_two_halves_is_the_whole_tick(paper, vehicle_encoder) -> None:
    # The real-time runner sends between tick_command() and finish_tick(); packets and records must be the
    # ones tick() makes, and the halves must come in order.
    whole, vehicle = _realtime(paper, vehicle_encoder)
    halves = Bridge(paper.controller, _scenario(), FlyConfig())
    for k in range(80):
        t = k * PERIOD_NS + 100
        for bridge in (whole, halves):
            _feed(bridge, vehicle, t - 50, airspeed=201.0 + 0.01 * k, pitch=0.04, heartbeat=(k % 25 == 0))
        a = whole.tick(t, k * 0.02)
        b = halves.tick_command(t, k * 0.02)
        assert not any(topic == "/command" for topic, _, _ in b.records)  # the tick's records come after
        with pytest.raises(RuntimeError, match="before finish_tick"):
            halves.tick_command(t, k * 0.02)
        halves.finish_tick(b)
        assert (a.packets, a.command, a.engaged) == (b.packets, b.command, b.engaged)
        assert a.records == b.records
    with pytest.raises(RuntimeError, match="not the one in progress"):
        halves.finish_tick(b)


def test_fresh_telemetry_arrival_needs_both_measurements_after_the_last_used(paper, vehicle_encoder) -> None:
    bridge, vehicle = _realtime(paper, vehicle_encoder)
    assert bridge.fresh_telemetry_arrival(None) is None
    bridge.on_packet(vehicle.vfr_hud(201.0), 1_000)
    assert bridge.fresh_telemetry_arrival(None) is None  # no pitch yet
    bridge.on_packet(vehicle.attitude(0.04, 0), 1_500)
    assert bridge.fresh_telemetry_arrival(None) == 1_500
    assert bridge.fresh_telemetry_arrival(1_500) is None
    bridge.on_packet(vehicle.attitude(0.05, 1), 3_000)
    assert bridge.fresh_telemetry_arrival(1_500) is None  # the airspeed is still the old one
    bridge.on_packet(vehicle.vfr_hud(201.5), 3_200)
    assert bridge.fresh_telemetry_arrival(1_500) == 3_200


@pytest.mark.parametrize("measurement", ["vfr_hud_attitude", "hil_state"])
def test_measurements_read_from_their_fields_are_the_message_path(paper, vehicle_encoder, measurement) -> None:
    # A datagram of measurements only, one (real time) or several (a lockstep frame), is read without pymavlink
    # objects (the path a tick waits for); a bridge without that path must record, count and command exactly the
    # same. A datagram with anything else in it takes the message path. prepare_tick (done before a real-time wait,
    # sometimes for another instant) must not change a tick either.
    fields, objects = (Bridge(paper.controller, _scenario(), FlyConfig(link=LinkConfig(measurement=measurement))) for _ in range(2))
    objects.telemetry._field_readers = {}
    read_by_fields: list[int] = []
    readers = fields.telemetry._field_readers
    for msg_id, read in list(readers.items()):
        readers[msg_id] = lambda v, a, read=read, msg_id=msg_id: (read_by_fields.append(msg_id), read(v, a))
    vehicle, stranger = vehicle_encoder(), vehicle_encoder(system=7)
    for k in range(120):
        t = k * PERIOD_NS + 100
        airspeed = math.nan if k == 40 else 900.0 if k == 41 else 201.0 + 0.01 * k
        frames = [vehicle.vfr_hud(airspeed), vehicle.attitude(0.04 + 0.001 * (k % 9), k * 20, roll_rad=0.01),
                  vehicle.hil_state(k * 20_000, 201.0 if k != 40 else 0.0, 0.04), stranger.vfr_hud(150.0)]
        datagrams = list(frames) if k % 2 else [b"".join(frames[:3]), frames[3]]  # one per message, or a lockstep frame
        if k % 25 == 0:
            datagrams.insert(0, vehicle.heartbeat())
        if k % 10 == 5:  # a heartbeat in the measurements' datagram: all of it takes the message path
            datagrams = [vehicle.heartbeat() + b"".join(frames[:3]), frames[3]]
        for bridge in (fields, objects):
            for i, datagram in enumerate(datagrams):
                bridge.on_packet(datagram, t - 500 + i)
        fields.prepare_tick(k * 0.02 if k % 3 else 99.0)
        a, b = fields.tick(t, k * 0.02), objects.tick(t, k * 0.02)
        assert (a.packets, a.command, a.engaged, a.measured) == (b.packets, b.command, b.engaged, b.measured)
        assert a.records == b.records
        assert all(isinstance(payload, dict) for _, _, payload in a.records)
    assert fields.counters == objects.counters
    assert fields.counters.other_system == 120 and fields.counters.rejected
    assert fields.counters.engages >= 2  # engaged, failed safe on the bad airspeed, engaged again
    assert len(read_by_fields) == 3 * (120 - 12)  # the vehicle's measurements took the field path, but for k % 10 == 5
