"""Hostile datagrams at the bridge and at the simulator: no crash, no stall, no non-finite command, every rejection counted.

Split: the bridge takes 100,000 hostile datagrams in-process on its pure
core (:meth:`Bridge.on_packet`, the code every read goes through) between
real ticks, plus 20,000 over UDP from the vehicle's own address while it
flies in real time; the simulator takes 100,000 over UDP while the same
flight goes on. Per-kind tests send each kind alone and check the exact
counter it lands in.
"""

from __future__ import annotations

import math
import socket
import time

import pytest
from flight_support import ThreadFlight, check_commands, decode_all
from hostile_frames import MALFORMED_KINDS, build_corpus
from link_proxy import LinkProxy
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LinkConfig
from hil.sim import SimConfig, run_simulator_process

PERIOD_NS = 20_000_000
BULK_IN_PROCESS = 100_000
BRIDGE_OVER_UDP = 20_000
SIM_OVER_UDP = 100_000
FLIGHT_S = 60.0  # an upper bound: the test stops the flight when the fuzz is over


def _vehicle_tick_frames(mav: mavlink.MAVLink, k: int) -> list[bytes]:
    """What a healthy vehicle sends in one 20 ms period (trim flight)."""
    frames = [
        mav.vfr_hud_encode(201.0, 201.0, 90, 60, 1000.0, 0.0).pack(mav),
        mav.attitude_encode(k * 20, 0.0, 0.04, 0.0, 0.0, 0.0, 0.0).pack(mav),
    ]
    if k % 50 == 0:
        frames.insert(0, mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4).pack(mav))
    return [bytes(f) for f in frames]


@pytest.mark.slow
def test_bridge_core_takes_100k_hostile_datagrams_between_real_ticks(paper_controller, steady_scenario) -> None:
    bridge = Bridge(paper_controller.controller, steady_scenario, FlyConfig())
    corpus = build_corpus(BULK_IN_PROCESS, seed=11, vehicle_side=True)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    every = 50
    now = 0
    sent_commands: list[bytes] = []
    engaged = []
    for start in range(0, len(corpus), every):
        for _, data in corpus[start:start + every]:
            bridge.on_packet(data, now)
        k = start // every
        now += PERIOD_NS
        for data in _vehicle_tick_frames(vehicle, k):
            bridge.on_packet(data, now)
        out = bridge.tick(now + 1000, k * 0.02)
        assert all(math.isfinite(v) for v in out.command)
        sent_commands.append(out.packets[-1])
        engaged.append(out.engaged)
    for k in range(len(engaged), len(engaged) + 10):  # a clean tail: the loop must re-engage
        now += PERIOD_NS
        for data in _vehicle_tick_frames(vehicle, k):
            bridge.on_packet(data, now)
        out = bridge.tick(now + 1000, k * 0.02)
        sent_commands.append(out.packets[-1])
    assert out.engaged, f"not re-engaged after the fuzz: {out.messages}"
    assert check_commands(decode_all(sent_commands)) == len(sent_commands)
    counters = bridge.counters
    malformed = sum(1 for kind, _ in corpus if kind in MALFORMED_KINDS)
    assert counters.chunks == len(corpus) + sum(len(_vehicle_tick_frames(vehicle, k)) for k in range(len(engaged) + 10))
    assert counters.bad_data >= malformed, counters
    for kind in ("garbage", "bad_crc", "truncated", "unknown_id"):
        assert counters.rejected.get(kind, 0) > 0, (kind, counters.rejected)
    assert counters.other_system > 0 and counters.rejected.get("airspeed", 0) > 0 and counters.rejected.get("pitch", 0) > 0
    print(f"\nbridge in-process: {len(corpus)} hostile datagrams, {sum(engaged)}/{len(engaged)} ticks engaged, "
          f"bad_data {counters.bad_data}, other_system {counters.other_system}, rejected {counters.rejected}")


def _fresh_bridge(paper_controller, steady_scenario) -> tuple[Bridge, mavlink.MAVLink]:
    return Bridge(paper_controller.controller, steady_scenario, FlyConfig()), mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


@pytest.mark.parametrize(
    ("kind", "counter"),
    [("truncated", "truncated"), ("bad_crc", "bad_crc"), ("unknown_id", "unknown_id"), ("random", "garbage")],
)
def test_bridge_counts_each_malformed_kind_where_it_belongs(paper_controller, steady_scenario, kind, counter) -> None:
    bridge, vehicle = _fresh_bridge(paper_controller, steady_scenario)
    corpus = [data for k, data in build_corpus(11 * 300, seed=3, vehicle_side=True) if k == kind]
    heartbeat = _vehicle_tick_frames(vehicle, 0)[0]
    for data in corpus:
        bridge.on_packet(data, 0)
        bridge.on_packet(heartbeat, 0)  # a valid datagram after each bad one is never lost
    assert bridge.counters.vehicle_heartbeats == len(corpus)
    if kind == "random":
        assert bridge.counters.rejected[counter] >= len(corpus)
    else:
        assert bridge.counters.rejected == {counter: len(corpus)}
    assert bridge.counters.messages == len(corpus)


def test_bridge_refuses_hostile_values_and_commands(paper_controller, steady_scenario) -> None:
    bridge, vehicle = _fresh_bridge(paper_controller, steady_scenario)
    gcs = mavlink.MAVLink(None, srcSystem=1, srcComponent=190)
    for k in range(5):
        for data in _vehicle_tick_frames(vehicle, k):
            bridge.on_packet(data, k * PERIOD_NS)
        bridge.tick(k * PERIOD_NS + 1000, k * 0.02)
    assert bridge.engaged
    for value in (math.nan, math.inf, -math.inf, 3.4e38, -1e9):
        for param1 in (math.nan, math.inf, 0.0):
            bridge.on_packet(bytes(gcs.command_long_encode(255, 191, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, param1, value,
                                                           -1, 0, 0, 0, 0).pack(gcs)), 5 * PERIOD_NS)
    bridge.on_packet(bytes(vehicle.vfr_hud_encode(math.nan, 0.0, 0, 0, 0.0, 0.0).pack(vehicle)), 5 * PERIOD_NS)
    out = bridge.tick(5 * PERIOD_NS + 1000, 0.1)
    trim = tuple(s.trim for s in paper_controller.controller.outputs)
    assert not out.engaged and out.command == pytest.approx(trim, abs=1e-12)
    assert bridge.setpoint(0.0)[0] == pytest.approx(201.0)  # no hostile speed became a setpoint
    assert bridge.counters.rejected == {"airspeed": 1}
    acks = [m for m in decode_all(list(out.packets)) if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 15 and all(a.result != mavlink.MAV_RESULT_ACCEPTED for a in acks)


def _fuzz_both(sock: socket.socket, sim_port: int, to_sim: list[bytes], proxy: LinkProxy, to_bridge: list[bytes],
               *, rate_per_s: float, slice_len: int = 100) -> tuple[int, int]:
    """Send ``to_sim`` at ``rate_per_s`` and ``to_bridge`` in proportion, in small slices (no socket buffer overflows)."""
    start = time.monotonic()
    sent_sim = sent_bridge = 0
    ratio = len(to_bridge) / len(to_sim) if to_bridge else 0.0
    for i in range(0, len(to_sim), slice_len):
        ahead = i / rate_per_s - (time.monotonic() - start)
        if ahead > 0:
            time.sleep(ahead)
        for data in to_sim[i:i + slice_len]:
            try:
                sock.sendto(data, ("127.0.0.1", sim_port))
                sent_sim += 1
            except BlockingIOError:
                continue
        j0, j1 = round(i * ratio), round((i + slice_len) * ratio)
        sent_bridge += proxy.inject_to_bridge(to_bridge[j0:j1])
    return sent_sim, sent_bridge


@pytest.mark.slow
def test_bridge_and_simulator_fly_on_through_a_udp_fuzz(paper_controller, steady_scenario) -> None:
    sim_config = SimConfig(turbulence="light", seed=5, flood_packets_per_s=200_000.0, flood_burst_packets=20_000)
    to_sim = [data for _, data in build_corpus(SIM_OVER_UDP, seed=21, vehicle_side=False)]
    bridge_corpus = build_corpus(BRIDGE_OVER_UDP, seed=22, vehicle_side=True)
    to_bridge = [data for _, data in bridge_corpus]
    malformed = sum(1 for kind, _ in bridge_corpus if kind in MALFORMED_KINDS)
    with run_simulator_process(sim_config) as sim, LinkProxy(sim.port, seed=1, max_duration_s=60.0) as proxy:
        config = FlyConfig(link=LinkConfig(connect=proxy.url, heartbeat_wait_s=20.0))
        fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            with ThreadFlight(paper_controller.controller, steady_scenario, config, duration_s=FLIGHT_S) as flight:
                deadline = time.monotonic() + 20.0
                while not flight.bridge.engaged:
                    assert time.monotonic() < deadline, "the bridge did not engage"
                    time.sleep(0.05)
                before = sim.stats()
                wall0 = time.monotonic()
                sent_sim, sent_bridge = _fuzz_both(fuzzer, sim.port, to_sim, proxy, to_bridge, rate_per_s=20_000.0)
                give_up = time.monotonic() + 15.0
                while sim.stats()["datagrams_in"] - before["datagrams_in"] < SIM_OVER_UDP:  # top up what the kernel dropped
                    assert time.monotonic() < give_up, "the simulator read fewer than the fuzz sent in time"
                    more, _ = _fuzz_both(fuzzer, sim.port, to_sim[:10_000], proxy, [], rate_per_s=10_000.0)
                    sent_sim += more
                wall = time.monotonic() - wall0
                after = sim.stats()
                result = flight.finish()
        finally:
            fuzzer.close()
        assert sim.alive
    commands = [d for _, d in proxy.from_bridge]
    checked = check_commands(decode_all(commands))
    assert checked >= result.ticks
    expected_ticks = result.wall_s * 50.0
    assert result.ticks >= 0.8 * expected_ticks, (result.ticks, expected_ticks)  # the loop kept its rate (loosely)
    assert result.overruns <= 0.2 * expected_ticks
    sim_advance = after["time_s"] - before["time_s"]
    assert sim_advance >= 0.8 * wall, (sim_advance, wall)  # the simulator kept real time
    rejected = {k: after["rejected"][k] - before["rejected"][k] for k in after["rejected"]}
    received = after["datagrams_in"] - before["datagrams_in"]
    assert received >= SIM_OVER_UDP  # what the kernel dropped on a loaded machine was sent again
    for kind in ("garbage", "truncated", "bad_crc", "unknown_id", "wrong_sysid", "non_finite", "pwm_out_of_range"):
        assert rejected[kind] > 0, (kind, rejected)
    assert sum(rejected.values()) >= 0.5 * received
    assert math.isfinite(after["airspeed_m_s"]) and math.isfinite(after["pitch_rad"])
    bridge_counters = flight.bridge.counters
    assert sent_bridge >= 0.9 * BRIDGE_OVER_UDP and bridge_counters.bad_data >= 0.9 * malformed
    engaged = sum(result.series.engaged)
    print(f"\nUDP fuzz: simulator {sent_sim} sent, {received} read, rejected {rejected}, sim {sim_advance:.2f} s "
          f"in {wall:.2f} s wall; bridge {sent_bridge} injected, ticks {result.ticks}/{expected_ticks:.0f} "
          f"({engaged} engaged, overruns {result.overruns}), bad_data {bridge_counters.bad_data}, "
          f"other_system {bridge_counters.other_system}, rejected {bridge_counters.rejected}; "
          f"{checked} commands decoded, all finite")


def test_simulator_counts_each_kind_where_it_belongs() -> None:
    """Each kind alone over UDP: the simulator's counter of that kind grows by exactly the number sent."""
    n = 300
    ours = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    corpus = build_corpus(11 * n, seed=4, vehicle_side=False)
    sends = {kind: [d for k, d in corpus if k == kind] for kind in ("truncated", "bad_crc", "unknown_id")}
    sends["garbage"] = [d for k, d in corpus if k == "random"]
    sends["wrong_sysid"] = [bytes(stranger.hil_actuator_controls_encode(0, [0.1] * 16, 0, 1).pack(stranger))] * n
    sends["non_finite"] = [bytes(ours.hil_actuator_controls_encode(0, [0.0, math.nan] + [0.0] * 14, 0, 0).pack(ours))] * n
    sends["pwm_out_of_range"] = [bytes(ours.rc_channels_override_encode(1, 1, 0, 3000, 1500, 0, 0, 0, 0, 0).pack(ours))] * n
    deltas = {}
    with run_simulator_process(SimConfig(turbulence="off")) as sim:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for kind, datagrams in sends.items():
                before = sim.stats()
                for i, data in enumerate(datagrams):
                    sock.sendto(data, ("127.0.0.1", sim.port))
                    if i % 50 == 49:
                        time.sleep(0.005)
                deadline = time.monotonic() + 5.0
                while (after := sim.stats())["datagrams_in"] - before["datagrams_in"] < len(datagrams):
                    assert time.monotonic() < deadline, f"{kind}: the simulator did not read everything"
                    time.sleep(0.02)
                deltas[kind] = {k: after["rejected"][k] - before["rejected"][k] for k in after["rejected"]}
                assert after["airspeed_m_s"] == pytest.approx(201.0, abs=5.0)
        finally:
            sock.close()
        assert sim.alive
    for kind, datagrams in sends.items():
        if kind == "garbage":
            assert deltas[kind][kind] >= len(datagrams), deltas[kind]
        else:
            assert deltas[kind][kind] == len(datagrams), (kind, deltas[kind])


def test_a_non_finite_attitude_quaternion_is_rejected_not_read_as_90_degrees(paper_controller, steady_scenario) -> None:
    bridge = Bridge(paper_controller.controller, steady_scenario, FlyConfig(link=LinkConfig(measurement="hil_state")))
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for q in ([math.nan, 0.0, 0.0, 0.0], [1.0, 0.0, math.inf, 0.0]):
        frame = vehicle.hil_state_quaternion_encode(0, q, 0, 0, 0, 0, 0, 0, 0, 0, 0, 20100, 20100, 0, 0, 0)
        bridge.on_packet(bytes(frame.pack(vehicle)), 0)
    records = [p for topic, _, p in bridge.take_records() if topic == "/telemetry"]
    assert len(records) == 2 and not any(r["accepted"] for r in records)
    assert all("nan" in r["reject_reason"] for r in records), [r["reject_reason"] for r in records]
    assert bridge.counters.rejected["pitch"] == 2


@pytest.mark.slow
def test_simulator_survives_the_commands_that_once_killed_it() -> None:
    """Found by the fuzz: a huge message interval read back, and a huge impulse, each killed the simulator;
    a request to stop HEARTBEAT made it look dead."""
    ours = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    attitude = float(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    packets = [
        ours.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, attitude, 3.4e38, 0, 0, 0, 0, 0),
        ours.command_long_encode(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, attitude, 0, 0, 0, 0, 0, 0),
        ours.command_long_encode(1, 1, mavlink.MAV_CMD_USER_1, 0, 1e30, -1e30, 0, 0, 0, 0, 0),
        ours.command_long_encode(1, 1, mavlink.MAV_CMD_USER_1, 0, 0.9, 0.0, 0, 0, 0, 0, 0),
        ours.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 0.0, -1.0, 0, 0, 0, 0, 0),
    ]
    with run_simulator_process(SimConfig(turbulence="off", rates_hz={"GLOBAL_POSITION_INT": 50.0})) as sim:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.2)
        parser = mavlink.MAVLink(None)
        answers = []
        try:
            for packet in packets:
                sock.sendto(bytes(packet.pack(ours)), ("127.0.0.1", sim.port))
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                try:
                    data = sock.recv(65535)
                except TimeoutError:
                    continue
                answers += [m for m in parser.parse_buffer(data) or [] if m.get_type() in ("COMMAND_ACK", "MESSAGE_INTERVAL")]
            stats = sim.stats()
        finally:
            sock.close()
        assert sim.alive
    assert math.isfinite(stats["airspeed_m_s"]) and math.isfinite(stats["pitch_rad"])
    intervals = [m for m in answers if m.get_type() == "MESSAGE_INTERVAL"]
    assert intervals and intervals[0].interval_us == 2**31 - 1
    impulse_acks = [m.result for m in answers if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_USER_1]
    assert impulse_acks == [mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_ACCEPTED]  # 1e30 refused, 0.9 flown
    assert stats["impulses"] == 1
    interval_acks = [m.result for m in answers
                     if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert interval_acks == [mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED]  # HEARTBEAT cannot be stopped
    assert stats["telemetry_rates_hz"]["HEARTBEAT"] == 1.0
