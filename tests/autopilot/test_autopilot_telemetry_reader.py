"""The telemetry reader alone, fed real pymavlink bytes: samples, records, counts, datagrams against streams."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.connection import open_flight_link
from autopilot.link import MavlinkLink, delivers_datagrams
from autopilot.telemetry import TickClock
from autopilot.telemetry_reader import TelemetryReader
from autopilot.tick_records import BridgeCounters, Records, built
from hil.mavlink.signing import SigningConfig


class _Envelope:
    def __init__(self, lo: float, hi: float) -> None:
        self.min, self.max = lo, hi


def _reader(*, measurement: str = "vfr_hud_attitude", datagrams: bool = True, lockstep: bool = False):
    others: list[tuple[str, int, int]] = []
    clock, records, counters = TickClock(lockstep=lockstep), Records(), BridgeCounters()
    reader = TelemetryReader(
        airspeed=_Envelope(50.0, 400.0), pitch=_Envelope(-0.5, 0.5), measurement=measurement, target_system=1,
        datagrams=datagrams, clock=clock, records=records, counters=counters,
        on_message=lambda msg, msg_id, arrival: others.append((msg.get_type(), msg_id, arrival)),
    )
    return reader, clock, records, counters, others


def test_measurements_become_samples_and_telemetry_records(vehicle_encoder) -> None:
    reader, _, records, counters, others = _reader()
    vehicle = vehicle_encoder()
    reader.read(vehicle.vfr_hud(201.5, throttle_pct=55), 1_000)
    reader.read(vehicle.attitude(0.04, 7, roll_rad=0.1, rollspeed=0.02), 2_000)
    assert reader.airspeed.value == pytest.approx(201.5) and reader.airspeed.stamp_ns == 1_000
    assert reader.pitch.value == pytest.approx(0.04) and reader.pitch.vehicle_time_us == 7000
    assert reader.roll == pytest.approx((0.1, 0.02))
    assert reader.fresh_arrival(None) == 2_000 and reader.fresh_arrival(1_000) is None
    taken, _ = records.take()
    payloads = [payload for _, _, payload in built(taken)]
    assert [p["message"] for p in payloads] == ["VFR_HUD", "ATTITUDE"]
    assert payloads[0]["throttle_pct"] == 55 and payloads[0]["pitch_rad"] is None and payloads[0]["accepted"]
    assert counters.messages == 2 and counters.chunks == 2 and others == []


def test_implausible_values_are_kept_rejected_and_counted(vehicle_encoder) -> None:
    reader, _, records, counters, _ = _reader()
    vehicle = vehicle_encoder()
    reader.read(vehicle.vfr_hud(math.nan), 10)
    reader.read(vehicle.attitude(0.9), 20)
    assert reader.airspeed.reject_reason == "airspeed is nan"
    assert "outside the envelope" in reader.pitch.reject_reason
    assert counters.rejected == {"airspeed": 1, "pitch": 1}
    taken, messages = records.take()
    assert list(messages) == ["rejected airspeed is nan", "rejected " + reader.pitch.reject_reason]
    telemetry = [payload for topic, _, payload in built(taken) if topic == "/telemetry"]
    assert [p["accepted"] for p in telemetry] == [False, False] and telemetry[0]["airspeed_m_s"] is None


def test_other_systems_are_counted_and_other_messages_handed_on(vehicle_encoder) -> None:
    reader, _, _, counters, others = _reader()
    vehicle, stranger = vehicle_encoder(), vehicle_encoder(system=7)
    reader.read(stranger.vfr_hud(150.0), 10)
    reader.read(stranger.vfr_hud(150.0) + vehicle.heartbeat(), 20)  # a datagram with a heartbeat: the message path
    reader.read(vehicle.heartbeat(), 30)
    assert reader.airspeed is None
    assert counters.other_system == 2 and counters.messages == 4
    heartbeat = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    assert others == [("HEARTBEAT", heartbeat, 20), ("HEARTBEAT", heartbeat, 30)]


def test_hil_state_sets_the_lockstep_clock_and_the_true_state(vehicle_encoder) -> None:
    reader, clock, records, counters, _ = _reader(measurement="hil_state", lockstep=True)
    vehicle = vehicle_encoder()
    assert clock.stamp(5_000) == 0  # lockstep before any frame
    reader.read(vehicle.hil_state(40_000, 201.0, 0.05), 5_000)
    assert clock.sim_time_us == 40_000 and clock.stamp(123) == 40_000_000
    assert reader.frame_arrival_mono_ns == 5_000 and counters.frames == 1
    assert reader.airspeed.value == pytest.approx(201.0) and reader.pitch.value == pytest.approx(0.05)
    assert reader.airspeed.stamp_ns == 40_000_000  # the sample is stamped on the simulated time
    topics = [topic for topic, _, _ in records.take()[0]]
    assert topics == ["/sim/true_state", "/telemetry"]
    reader.read(vehicle.vfr_hud(180.0), 6_000)  # hil_state reads no VFR_HUD: recorded, not measured
    assert reader.airspeed.value == pytest.approx(201.0)


def test_a_datagram_link_drops_an_unfinished_frame_and_a_stream_keeps_it(vehicle_encoder) -> None:
    frame = vehicle_encoder().vfr_hud(201.0)
    datagrams, _, _, counted, _ = _reader(datagrams=True)
    stream, _, _, kept, _ = _reader(datagrams=False)
    for reader in (datagrams, stream):
        reader.read(frame[:10], 100)
        reader.read(frame[10:], 200)
    assert counted.rejected.get("truncated") == 1 and datagrams.airspeed is None
    assert "truncated" not in kept.rejected and stream.airspeed.value == pytest.approx(201.0)
    assert stream.airspeed.arrival_mono_ns == 200


def test_garbage_and_bad_crc_are_counted_by_kind(vehicle_encoder) -> None:
    reader, _, _, counters, _ = _reader()
    frame = bytearray(vehicle_encoder().vfr_hud(180.0))
    frame[-1] ^= 0xFF
    reader.read(bytes(frame), 10)
    reader.read(b"\x00" * 16, 20)
    assert counters.rejected.get("bad_crc") == 1 and counters.rejected.get("garbage", 0) >= 1
    assert counters.bad_data >= 2 and reader.airspeed is None


def test_an_unknown_measurement_source_is_refused() -> None:
    with pytest.raises(ValueError, match="measurement: got 'gps'"):
        _reader(measurement="gps")


@pytest.mark.parametrize(
    ("url", "datagrams"),
    [
        (None, True),  # the built-in simulator, over UDP
        ("udpin:127.0.0.1:14550", True),
        ("udpout:127.0.0.1:14550", True),
        ("udp:127.0.0.1:14550", True),
        ("tcp:127.0.0.1:5760", False),
        ("tcpin:127.0.0.1:5760", False),
        ("/dev/ttyAMA0:921600", False),
    ],
)
def test_the_link_says_whether_it_delivers_datagrams(url, datagrams) -> None:
    assert delivers_datagrams(url) is datagrams


@pytest.mark.parametrize("signed", [False, True])
def test_an_open_udp_link_says_it_delivers_datagrams(free_udp_port, signed) -> None:
    url = f"udpin:127.0.0.1:{free_udp_port}"
    with MavlinkLink(url) as link:
        assert link.delivers_datagrams is True
    signing = SigningConfig(bytes(range(1, 33))) if signed else None
    with open_flight_link(url, source_system=255, source_component=191, signing=signing) as stack:
        assert stack.delivers_datagrams is True  # through the reconnecting (and the signing) layer
