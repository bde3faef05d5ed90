"""The vehicle protocol alone: heartbeats, message intervals, acks, DO_CHANGE_SPEED and disturbances on real bytes."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.encoder import FrameEncoder
from autopilot.scenario import parse_scenario_toml
from autopilot.setpoints import Setpoints
from autopilot.telemetry import TickClock
from autopilot.tick_records import BridgeCounters, Records
from autopilot.vehicle_protocol import VehicleProtocol

PERIOD_NS = 20_000_000
AIRSPEED = SimpleNamespace(name="airspeed", trim=201.0, min=50.0, max=400.0)
PITCH = SimpleNamespace(name="pitch", trim=0.04, min=-0.5, max=0.5)


def _protocol(disturbances: str = "", send_disturbances: bool = True):
    scenario = parse_scenario_toml(f'name = "p"\nduration_s = 10.0\n{disturbances}', source="test")
    setpoints = Setpoints(scenario, (AIRSPEED, PITCH))
    records, counters = Records(), BridgeCounters()
    protocol = VehicleProtocol(
        encoder=FrameEncoder(255, 191), clock=TickClock(lockstep=False), records=records, counters=counters,
        setpoints=setpoints, airspeed=AIRSPEED, target_system=1, target_component=1, gcs_system=250,
        streams=(mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_ATTITUDE), period_ns=PERIOD_NS,
        heartbeat_interval_s=1.0, disturbances=scenario.disturbances, send_disturbances=send_disturbances,
    )
    return protocol, setpoints, records, counters


def _hear(protocol, frame: bytes, arrival_mono_ns: int) -> None:
    (msg,) = mavlink.MAVLink(None).parse_buffer(frame)
    protocol.on_message(msg, msg.get_msgId(), arrival_mono_ns)


def _sent(protocol, tick_mono_ns: int, decode) -> list:
    out: list[bytes] = []
    protocol.packets(tick_mono_ns, out)
    return decode(out)


def test_heartbeats_then_interval_requests_retried_until_acked(vehicle_encoder, decode) -> None:
    protocol, _, records, counters = _protocol()
    vehicle = vehicle_encoder()
    assert [m.get_type() for m in _sent(protocol, 0, decode)] == ["HEARTBEAT"]  # no vehicle yet: no requests
    assert _sent(protocol, PERIOD_NS, decode) == []
    _hear(protocol, vehicle.heartbeat(), 30_000_000)
    assert protocol.vehicle_seen and counters.vehicle_heartbeats == 1
    assert records.take()[1] == ("vehicle 1 heartbeat",)
    first = _sent(protocol, 40_000_000, decode)
    assert [(m.command, int(m.param1), m.param2, m.confirmation) for m in first] == [
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD, 20_000.0, 0),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000.0, 0),
    ]
    assert _sent(protocol, 60_000_000, decode) == []  # the retry waits a second
    again = _sent(protocol, 1_040_000_000, decode)
    assert [m.get_type() for m in again] == ["HEARTBEAT", "COMMAND_LONG", "COMMAND_LONG"]
    assert {m.confirmation for m in again[1:]} == {1}
    ack = vehicle.mav.command_ack_encode(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 191
    )
    _hear(protocol, bytes(ack.pack(vehicle.mav)), 1_050_000_000)
    assert _sent(protocol, 2_100_000_000, decode)[1:] == []  # acknowledged: no more requests
    protocol.ask_again()  # e.g. a vehicle rebooted: its streams are gone
    assert [int(m.param1) for m in _sent(protocol, 2_120_000_000, decode)] == [
        mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_ATTITUDE,
    ]


def test_do_change_speed_from_the_vehicle_or_the_gcs_only(vehicle_encoder, decode) -> None:
    protocol, setpoints, records, counters = _protocol()
    gcs, stranger = vehicle_encoder(system=250, component=190), vehicle_encoder(system=9)
    _hear(protocol, stranger.change_speed(210.0), 10)
    assert counters.other_system == 1 and setpoints.at(0.0)[0] == pytest.approx(201.0)
    _hear(protocol, gcs.change_speed(210.0), 20)
    _hear(protocol, gcs.change_speed(900.0), 30)
    _hear(protocol, gcs.change_speed(-1.0), 40)
    _hear(protocol, gcs.change_speed(220.0, target_component=5), 50)  # another component of ours: not for us
    assert setpoints.at(0.0)[0] == pytest.approx(210.0) and counters.speed_changes == 1
    acks = [m for m in _sent(protocol, 60, decode) if m.get_type() == "COMMAND_ACK"]
    accepted, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
    assert [m.result for m in acks] == [accepted, denied, accepted]
    assert {(m.target_system, m.target_component) for m in acks} == {(250, 190)}
    assert [m for m in _sent(protocol, 80, decode) if m.get_type() == "COMMAND_ACK"] == []  # each ack sent once
    _, messages = records.take()
    assert messages[0] == "airspeed setpoint base set to 210 m/s by system 250"
    assert messages[1].startswith("refused DO_CHANGE_SPEED airspeed 900")
    assert messages[2].endswith("no change requested")


def test_other_commands_are_acked_unsupported(vehicle_encoder, decode) -> None:
    protocol, *_ = _protocol()
    vehicle = vehicle_encoder()
    command = vehicle.mav.command_long_encode(255, 191, mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0, 0, 0, 0, 0, 0)
    _hear(protocol, bytes(command.pack(vehicle.mav)), 10)
    (ack,) = [m for m in _sent(protocol, 20, decode) if m.get_type() == "COMMAND_ACK"]
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_RESULT_UNSUPPORTED)


def test_disturbances_are_sent_once_when_due_or_skipped(decode) -> None:
    text = "[[disturbance]]\nat_s = 0.5\ne0 = [0.002, 0.01]\n"
    for send in (True, False):
        protocol, _, records, _ = _protocol(text, send_disturbances=send)
        out: list[bytes] = []
        protocol.disturbances(1, 0.48, out)
        assert out == []
        protocol.disturbances(2, 0.5, out)
        protocol.disturbances(3, 0.52, out)
        impulses = decode(out)
        _, messages = records.take()
        if send:
            assert [(m.command, m.param1, m.param2, m.param3) for m in impulses] == [
                (mavlink.MAV_CMD_USER_1, pytest.approx(0.002), pytest.approx(0.01), 0.0)
            ]
            assert messages == ("impulse disturbance e0 = [0.002, 0.01] sent",)
        else:
            assert impulses == [] and messages[0].endswith("skipped (sim_disturbances is off)")


def test_one_sequence_number_for_every_frame(vehicle_encoder, decode) -> None:
    protocol, *_ = _protocol()
    _hear(protocol, vehicle_encoder().heartbeat(), 0)
    frames: list[bytes] = []
    for k in range(260):
        protocol.packets(k * 1_000_000_000, frames)
    assert [m.get_seq() for m in decode(frames)] == [n % 256 for n in range(len(frames))]
    assert len(frames) > 256
