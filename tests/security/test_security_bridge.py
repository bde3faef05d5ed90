"""The bridge with a signing key, and its system-id rule: the real runner over real UDP on 127.0.0.1.

A scripted vehicle (signing with pymavlink's own code) holds the aircraft at
trim; attackers pretend to be the vehicle (its system id) and report a very
different airspeed and pitch: unsigned, signed with the wrong key, and as
replays of the vehicle's own signed frames. With signing the bridge flies on
the vehicle's frames only and its commands stay at trim; without signing the
same attack moves the surfaces (so the attack is a real one).
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LinkConfig, LoggingConfig, TimingConfig
from autopilot.connection import link_report, open_flight_link
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml
from hil.mavlink.signing import SigningConfig, timestamp_now

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(201, 233))
TRIM_AIRSPEED_M_S = 201.0
#: The trim pitch as the float32 the wire carries, so the loop's error is exactly zero at trim.
TRIM_PITCH_RAD = float(np.float32(0.04))


@pytest.fixture(scope="module")
def controller() -> Any:
    import json

    from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
    from design.controller_file import controller_document, parse_controller_document
    from design.pipeline import design_controller

    document = controller_document(design_controller(read_aircraft_file(builtin_aircraft_path("paper")), rate_hz=50.0))
    return parse_controller_document(json.dumps(document), source="designed for the test")


class _Recorder:
    def __init__(self) -> None:
        self.raw_in: list[bytes] = []

    def record(self, topic: str, mono_ns: int, payload: Any) -> None:
        del topic, mono_ns, payload

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        if topic == "/mavlink/in":
            self.raw_in.append(data)


def _codec(key: bytes | None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp_now(time.time())
    return mav


def _telemetry(mav: mavlink.MAVLink, airspeed_m_s: float, pitch_rad: float, k: int) -> list[bytes]:
    out = [
        mav.vfr_hud_encode(airspeed_m_s, airspeed_m_s, 90, 60, 1000.0, 0.0),
        mav.attitude_encode(20 * k, 0.0, pitch_rad, 0.0, 0.0, 0.0, 0.0),
    ]
    if k % 10 == 0:
        out.insert(0, mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4))
    return [bytes(m.pack(mav)) for m in out]


def _fly(controller: Any, port: int, *, key: bytes | None) -> tuple[Any, dict, list[bytes], set[bytes]]:
    scenario = parse_scenario_toml(
        f'name = "hold"\nduration_s = 1.5\n[base]\nairspeed_m_s = {TRIM_AIRSPEED_M_S!r}\npitch_rad = {TRIM_PITCH_RAD!r}\n'
    )
    config = FlyConfig(link=LinkConfig(connect=f"udpin:127.0.0.1:{port}", heartbeat_wait_s=10.0), timing=TimingConfig(rate_hz=50.0), logging=LoggingConfig(run_log="none"))
    bridge = Bridge(controller, scenario, config)
    recorder = _Recorder()
    sent_by_vehicle: set[bytes] = set()
    stop = threading.Event()
    vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def vehicle() -> None:
        mav = _codec(key)
        captured: list[bytes] = []
        k = 0
        while not stop.is_set():
            frames = _telemetry(mav, TRIM_AIRSPEED_M_S, TRIM_PITCH_RAD, k)
            for frame in frames:
                sent_by_vehicle.add(frame)
                vehicle_sock.sendto(frame, ("127.0.0.1", port))
            captured += frames
            # the attackers, each cycle after the vehicle: its own earlier frames again,
            # then the vehicle's id with other values, unsigned and with the wrong key (sent last,
            # so without signing theirs are the freshest samples at the next tick)
            for frame in captured[-6:-2]:
                attacker_sock.sendto(frame, ("127.0.0.1", port))
            for attacker in (_codec(None), _codec(WRONG_KEY)):
                for frame in _telemetry(attacker, 240.0, 0.3, k):
                    attacker_sock.sendto(frame, ("127.0.0.1", port))
            k += 1
            time.sleep(0.02)

    thread = threading.Thread(target=vehicle, daemon=True)
    signing = None if key is None else SigningConfig(key)
    try:
        with open_flight_link(config.link.connect, source_system=255, source_component=191, signing=signing) as link:
            thread.start()
            result = fly(bridge, link, recorder, duration_s=1.5)
            report = link_report(link)
    finally:
        stop.set()
        thread.join(5.0)
        vehicle_sock.close()
        attacker_sock.close()
    return result, report, recorder.raw_in, sent_by_vehicle


def test_signed_bridge_flies_only_on_the_vehicles_signed_frames(controller, free_udp_port) -> None:
    result, report, received, sent_by_vehicle = _fly(controller, free_udp_port, key=KEY)
    series = result.series
    engaged = np.asarray(series.engaged, dtype=bool)
    elevator = np.asarray(series.elevator_rad)[engaged]
    throttle = np.asarray(series.throttle_norm)[engaged]
    assert engaged.sum() > 20
    assert np.max(np.abs(elevator - (-0.02))) < 1e-9 and np.max(np.abs(throttle - 0.6)) < 1e-9
    rejected = report["signing"]["rejected"]
    assert rejected["unsigned"] > 0 and rejected["bad_signature"] > 0 and rejected["replayed"] > 0
    by_message = report["signing"]["rejected_by_message"]
    assert by_message["unsigned VFR_HUD"] > 0 and by_message["bad_signature ATTITUDE"] > 0
    frames = [bytes(d) for d in received]
    assert frames and all(f in sent_by_vehicle for f in frames)  # every frame the bridge parsed is the vehicle's
    assert len(set(frames)) == len(frames)  # and none of them twice


def test_without_signing_the_same_attack_moves_the_surfaces(controller, free_udp_port) -> None:
    result, report, _, _ = _fly(controller, free_udp_port, key=None)
    engaged = np.asarray(result.series.engaged, dtype=bool)
    elevator = np.asarray(result.series.elevator_rad)[engaged]
    assert "signing" not in report
    assert engaged.sum() > 20 and np.max(np.abs(elevator - (-0.02))) > 1e-3


def test_the_bridge_listens_only_to_the_vehicle_and_its_ground_station(controller) -> None:
    scenario = parse_scenario_toml('name = "hold"\nduration_s = 1.0\n')
    bridge = Bridge(controller, scenario, FlyConfig(link=LinkConfig(target_system=1, gcs_system=250)))
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    speed = lambda mav, v: bytes(  # noqa: E731
        mav.command_long_encode(255, 191, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.0, v, -1.0, 0, 0, 0, 0).pack(mav)
    )
    for frame in _telemetry(stranger, 240.0, 0.3, 0) + [speed(stranger, 205.0)]:
        bridge.on_packet(frame, 1)
    assert not bridge.vehicle_seen and bridge.counters.other_system == 4
    assert bridge.tick(2, 0.0).setpoint[0] == pytest.approx(201.0)
    bridge.on_packet(speed(gcs, 205.0), 3)
    assert bridge.tick(4, 0.02).setpoint[0] == pytest.approx(205.0)
