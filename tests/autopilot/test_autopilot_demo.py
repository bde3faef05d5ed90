"""`autopilot fly` with no --connect: the built-in simulator, the demo scenario, the log, the summary."""

from __future__ import annotations

import pytest

from autopilot.bridge import Bridge
from autopilot.cli import main
from logs.channels import ATTACHMENT_AIRCRAFT, ATTACHMENT_CONFIG, ATTACHMENT_CONTROLLER, ATTACHMENT_SCENARIO
from logs.reader import open_run


def test_demo_flies_logs_and_replays_bit_identically(tmp_path, capsys) -> None:
    log = tmp_path / "demo.mcap"
    assert main(["fly", "--duration", "8", "--log", str(log), "--rerun", "off", "--quiet"]) == 0
    out = capsys.readouterr().out
    for expected in ("lockstep", "steps (measured | predicted)", "airspeed", "decoupling", "loop timing", "ended: duration"):
        assert expected in out
    run = open_run(log)
    assert run.finished
    for name in (ATTACHMENT_CONTROLLER, ATTACHMENT_SCENARIO, ATTACHMENT_CONFIG, ATTACHMENT_AIRCRAFT):
        assert name in run.attachments
    counts = run.counts
    assert counts["/command"] == counts["/loop_timing"] == counts["/setpoint"] > 300
    assert counts["/sim/true_state"] > 0 and counts["/telemetry"] > 0 and counts["/mavlink/out"] > counts["/command"]

    # Replay rule (docs/CONTRACTS.md): same Bridge from the attachments, /mavlink/in fed up to each
    # tick_mono_ns, tick with the logged tick_mono_ns and flight_time_s -> the same commands, exactly.
    text = {name: run.attachments[name].data.decode() for name in (ATTACHMENT_CONTROLLER, ATTACHMENT_SCENARIO, ATTACHMENT_CONFIG)}
    bridge = Bridge.from_texts(text[ATTACHMENT_CONTROLLER], text[ATTACHMENT_SCENARIO], text[ATTACHMENT_CONFIG])
    wall0, mono0 = run.run_clock
    log_times, packets = run.raw_messages("/mavlink/in")
    arrivals = [int(t) - wall0 + mono0 for t in log_times]
    _, timing = run.payloads("/loop_timing")
    _, commands = run.payloads("/command")
    index = 0
    for tick, command in zip(timing, commands):
        while index < len(packets) and arrivals[index] <= tick["tick_mono_ns"]:
            bridge.on_packet(packets[index], arrivals[index])
            index += 1
        again = bridge.tick(tick["tick_mono_ns"], tick["flight_time_s"])
        assert again.tick == command["tick"]
        assert again.command == (command["elevator_rad"], command["throttle_norm"])
        assert again.engaged == command["engaged"]


def test_split_cpus_puts_the_simulator_on_the_last_one() -> None:
    from autopilot.realtime_os import split_cpus_for_simulator

    assert split_cpus_for_simulator({0}) is None
    assert split_cpus_for_simulator({0, 1}) == (1, (0,))
    assert split_cpus_for_simulator(frozenset({5, 2, 3})) == (5, (2, 3))


@pytest.mark.slow
def test_real_time_demo_keeps_the_simulator_off_the_loops_cpus(tmp_path, capsys) -> None:
    import os

    import pytest

    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(allowed) < 2:
        pytest.skip("needs two CPUs to place the simulator apart")
    log = tmp_path / "rt.mcap"
    assert main(["fly", "--no-lockstep", "--duration", "2", "--log", str(log), "--rerun", "off", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert f"Simulator on CPU {allowed[-1]}, the loop on CPUs {allowed[:-1]}" in out
    config = open_run(log).attachments[ATTACHMENT_CONFIG].data.decode()
    assert f"cpu_affinity = {allowed[:-1]}".replace("'", "") in config.replace("'", "")
    assert sorted(os.sched_getaffinity(0)) == allowed  # the flying process's own mask is left as it was
