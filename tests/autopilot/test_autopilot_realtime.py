"""The real-time loop over real UDP: failsafe on lost telemetry, rc-override PWM and release, clean stops."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LinkConfig, OutputConfig
from autopilot.link import MavlinkLink
from autopilot.outputs import normalised, pwm_us, throttle_normalised
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml

SCENARIO = parse_scenario_toml("name = 'hold'\nduration_s = 2.6\n", source="hold")
PERIOD_NS = 20_000_000


def _telemetry_arrivals(recorder) -> dict[str, np.ndarray]:
    """Arrival instants of each measurement message, from the raw /mavlink/in records."""
    parser = mavlink.MAVLink(None)
    times: dict[str, list[int]] = {"VFR_HUD": [], "ATTITUDE": []}
    for mono_ns, data in recorder.topic("/mavlink/in"):
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() in times:
                times[msg.get_type()].append(mono_ns)
    return {name: np.array(values) for name, values in times.items()}


def test_failsafe_rc_override_and_release_over_udp(paper, free_udp_port, fake_vehicle, list_recorder) -> None:
    config = FlyConfig(
        link=LinkConfig(connect=f"udpout:127.0.0.1:{free_udp_port}", telemetry_timeout_ticks=4),
        output=OutputConfig(kind="rc-override"),
    )
    bridge = Bridge(paper.controller, SCENARIO, config)
    # the link closes (its final release sent) before the vehicle stops, which keeps what is queued for it
    with fake_vehicle(free_udp_port, gaps=((1.0, 1.5),)) as vehicle, MavlinkLink(config.link.connect) as link:
        result = fly(bridge, link, list_recorder, duration_s=SCENARIO.duration_s)
    assert result.ended == "duration"
    s = result.series
    engaged = np.asarray(s.engaged, dtype=bool)
    tick_ns = np.asarray(s.tick_mono_ns)
    lateness_ns = np.asarray(s.lateness_us) * 1e3
    trip = int(np.argmax(engaged[1:] < engaged[:-1])) + 1
    assert engaged[:trip].any() and not engaged[trip]
    arrivals = _telemetry_arrivals(list_recorder)
    # The measurement that goes stale first: the older of the freshest airspeed (VFR_HUD) and pitch (ATTITUDE).
    last = min(a[a <= tick_ns[trip]].max() for a in arrivals.values())
    timeout_ns = 4 * PERIOD_NS
    # Trips at the first tick after the timeout: the tick before was within it, this one within one period
    # (plus however late this tick woke, which the loop measures) of it.
    assert tick_ns[trip] - last > timeout_ns
    assert tick_ns[trip - 1] - last <= timeout_ns
    assert tick_ns[trip] - last <= timeout_ns + PERIOD_NS + lateness_ns[trip] + 1_000_000
    resume = trip + int(np.argmax(engaged[trip:]))
    assert resume > trip and engaged[resume:].all()
    # Bumpless: the first command after re-engage equals the one held in failsafe (trim).
    assert s.elevator_rad[resume] == pytest.approx(s.elevator_rad[resume - 1], abs=1e-12)
    assert s.throttle_norm[resume] == pytest.approx(s.throttle_norm[resume - 1], abs=1e-12)

    overrides = [m for _, m in vehicle.of_type("RC_CHANNELS_OVERRIDE")]
    assert len(overrides) >= result.ticks  # every tick, plus the final release
    assert all(m.target_system == 1 and m.get_srcSystem() == 255 for m in overrides)
    assert all(m.chan1_raw == 65535 and m.chan4_raw == 65535 and m.chan8_raw == 65535 for m in overrides)
    commands = [p for _, p in list_recorder.topic("/command")]
    by_tick = {c["tick"]: c for c in commands}
    signals = paper.controller.outputs
    sent = [(c["elevator_pwm_us"], c["throttle_pwm_us"]) for c in commands]
    for c in commands:
        if c["engaged"]:
            expected = (
                pwm_us(normalised(c["elevator_rad"], signals[0].min, signals[0].max), config.output.rc.elevator),
                pwm_us(throttle_normalised(c["throttle_norm"]), config.output.rc.throttle),
            )
            assert (c["elevator_pwm_us"], c["throttle_pwm_us"]) == expected
        else:
            assert (c["elevator_pwm_us"], c["throttle_pwm_us"]) == (0, 0)
    received = [(m.chan2_raw, m.chan3_raw) for m in overrides]
    assert received[: len(sent)] == sent  # what the vehicle got, in order, is what the loop logged
    assert (0, 0) in received[trip: resume + 1]  # released in failsafe
    assert received[-1] == (0, 0)  # released on exit
    assert by_tick[trip]["engaged"] is False


@pytest.mark.slow
def test_sigterm_stops_cleanly_releasing_and_closing_the_log(paper, free_udp_port, fake_vehicle, tmp_path) -> None:
    from logs.reader import open_run

    controller = tmp_path / "controller.json"
    controller.write_text(paper.text)
    log = tmp_path / "run.mcap"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(p) for p in sys.path if p])}
    with fake_vehicle(free_udp_port) as vehicle:
        process = subprocess.Popen(
            [
                sys.executable, "-m", "autopilot", "fly", "--connect", f"udpout:127.0.0.1:{free_udp_port}",
                "--controller", str(controller), "--output", "rc-override", "--duration", "60",
                "--log", str(log), "--quiet",
            ],
            cwd=str(tmp_path),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        try:
            deadline = time.monotonic() + 30
            while len(vehicle.of_type("RC_CHANNELS_OVERRIDE")) < 25 and time.monotonic() < deadline:
                time.sleep(0.05)
            process.send_signal(signal.SIGTERM)
            out, err = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(10)
    assert process.returncode == 130, err.decode()
    overrides = [m for _, m in vehicle.of_type("RC_CHANNELS_OVERRIDE")]
    assert overrides[-1].chan2_raw == 0 and overrides[-1].chan3_raw == 0
    assert any(m.chan2_raw not in (0, 65535) for m in overrides)
    run = open_run(log)
    assert run.finished
    assert run.counts["/command"] > 0
    assert b"ended: signal SIGTERM" in out


def test_silent_vehicle_gives_a_clear_link_error(paper, free_udp_port, list_recorder) -> None:
    import socket

    from autopilot.errors import LinkError

    config = FlyConfig(link=LinkConfig(connect=f"udpout:127.0.0.1:{free_udp_port}", heartbeat_wait_s=0.5))
    bridge = Bridge(paper.controller, SCENARIO, config)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", free_udp_port))
        silent.settimeout(2.0)
        with MavlinkLink(config.link.connect) as link, pytest.raises(LinkError, match="no HEARTBEAT from vehicle system 1"):
            fly(bridge, link, list_recorder, duration_s=1.0)
        hello, _ = silent.recvfrom(2048)
    (first,) = mavlink.MAVLink(None).parse_buffer(hello)
    assert first.get_type() == "HEARTBEAT" and first.get_srcSystem() == 255 and first.get_srcComponent() == 191
    assert list_recorder.topic("/command") == []  # never ticked, so never commanded
