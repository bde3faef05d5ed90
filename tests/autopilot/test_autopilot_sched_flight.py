"""The real-time options in a config file, and a real-time flight over UDP taking and giving back its settings.

The flight is against the fake vehicle of ``conftest`` on 127.0.0.1; the
policy the loop thread ran under is read inside the loop (``on_tick``), the
run's ``realtime`` event from the recorder, and the thread's state after
``fly`` returns from the kernel.
"""

from __future__ import annotations

import argparse
import os
import sys

import pytest

from autopilot.bridge import Bridge
from autopilot.commands import fly as fly_command
from autopilot.config import FlyConfig, LinkConfig, TimingConfig, parse_config_toml
from autopilot.errors import ConfigError
from autopilot.link import MavlinkLink
from autopilot.realtime_os import get_timer_slack_ns, realtime_request
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml

SCENARIO = parse_scenario_toml("name = 'hold'\nduration_s = 0.6\n", source="hold")


def test_real_time_keys_from_a_file_round_trip() -> None:
    text = (
        '[timing]\nsched_policy = "fifo"\nsched_priority = 40\nlock_memory = false\ncpu_affinity = [1, 0]\n'
        "spin_adaptive = false\nspin_us = 350.0\nspin_max_us = 800.0\ncpu_dma_latency_us = 0\n"
    )
    config = parse_config_toml(text, source="rt.toml")
    assert (config.timing.sched_policy, config.timing.sched_priority, config.timing.lock_memory) == ("fifo", 40, False)
    timing = config.timing
    assert timing.cpu_affinity == (1, 0) and (timing.spin_adaptive, timing.spin_us, timing.spin_max_us) == (False, 350.0, 800.0)
    assert parse_config_toml(config.to_toml(), source="again") == config
    request = realtime_request(config)
    assert (request.sched_policy, request.sched_priority, request.lock_memory, request.cpus) == ("fifo", 40, False, (1, 0))
    assert config.timing.cpu_dma_latency_us == 0 == request.cpu_dma_latency_us


def test_defaults_take_what_is_permitted_and_learn_the_spin() -> None:
    config = FlyConfig()
    timing = config.timing
    assert (timing.sched_policy, timing.lock_memory, timing.cpu_affinity, timing.spin_adaptive) == ("auto", True, None, True)
    assert config.timing.cpu_dma_latency_us is None  # machine-wide: only when asked
    assert realtime_request(config).sched_policy == "auto"
    assert realtime_request(FlyConfig(timing=TimingConfig(sched_policy="fifo"))).sched_policy == "fifo"
    # --sched-fifo is the one flag for it: the file's sched_policy = "fifo", not a second switch.
    parser = argparse.ArgumentParser()
    fly_command.add_arguments(parser)
    flagged = fly_command.effective_config(parser.parse_args(["--sched-fifo"]))
    assert realtime_request(flagged).sched_policy == "fifo"


@pytest.mark.parametrize(
    "text, match",
    [
        ('[timing]\nsched_policy = "rt"', "timing.sched_policy: got 'rt'"),
        ('[timing]\nsched_policy = "other"\nsched_fifo = true', "timing.sched_fifo: unknown key"),
        ("sched_fifo = true", 'sched_fifo.*sched_policy = "fifo"'),
        ("[timing]\nlock_memory = 1", "timing.lock_memory"),
        ("[timing]\ncpu_affinity = []", "timing.cpu_affinity: got"),
        ("[timing]\ncpu_affinity = [-1]", "timing.cpu_affinity"),
        ("[timing]\ncpu_affinity = [0, 0]", "distinct"),
        ('[timing]\ncpu_affinity = "1"', "timing.cpu_affinity"),
        ("[timing]\ncpu_affinity = [true]", "timing.cpu_affinity"),
        ("[timing]\nspin_adaptive = 1", "timing.spin_adaptive"),
        ("[timing]\nspin_max_us = 0.0", "timing.spin_max_us"),
        ("[timing]\nspin_max_us = 6000.0", "timing.spin_max_us"),
        ("[timing]\ncpu_dma_latency_us = -1", "timing.cpu_dma_latency_us"),
        ("[timing]\ncpu_dma_latency_us = 1.5", "timing.cpu_dma_latency_us"),
    ],
)
def test_bad_real_time_keys_are_refused(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_config_toml(text, source="rt.toml")


def _fly(paper, port, fake_vehicle, recorder, timing=None):
    config = FlyConfig(link=LinkConfig(connect=f"udpout:127.0.0.1:{port}"), timing=timing or TimingConfig())
    bridge = Bridge(paper.controller, SCENARIO, config)
    seen: list[tuple[int, int]] = []

    def on_tick(out) -> None:
        if not seen:
            seen.append((os.sched_getscheduler(0), get_timer_slack_ns()))

    before = (os.sched_getscheduler(0), get_timer_slack_ns(), os.sched_getaffinity(0))
    with fake_vehicle(port), MavlinkLink(config.link.connect) as link:
        result = fly(bridge, link, recorder, duration_s=SCENARIO.duration_s, on_tick=on_tick)
    after = (os.sched_getscheduler(0), get_timer_slack_ns(), os.sched_getaffinity(0))
    return result, seen[0], before, after


@pytest.mark.skipif(sys.platform != "linux", reason="the real-time settings are Linux calls")
def test_a_flight_says_what_it_ran_under_and_leaves_the_thread_as_found(
    paper, free_udp_port, fake_vehicle, list_recorder
) -> None:
    cpu = max(os.sched_getaffinity(0))
    result, (policy, slack), before, after = _fly(
        paper, free_udp_port, fake_vehicle, list_recorder, timing=TimingConfig(sched_policy="other", cpu_affinity=(cpu,))
    )
    assert result.ended == "duration" and result.ticks > 0
    assert policy == os.SCHED_OTHER and slack == 1
    assert after == before
    events = [p for _, p in list_recorder.topic("/events") if p["name"] == "realtime"]
    assert events and events[0]["message"].startswith("real-time loop thread: SCHED_OTHER, timer slack 1 ns")
    assert f"CPUs [{cpu}]" in events[0]["message"]
    assert [e[3] for e in result.series.events if e[1] == "realtime"] == [e["message"] for e in events]
    # The last one says what spin margin the flight learned (too short a flight: not learned yet).
    assert events[-1]["message"].startswith("spin margin ")


@pytest.mark.skipif(sys.platform != "linux", reason="the real-time settings are Linux calls")
def test_the_default_flight_takes_fifo_when_permitted_or_says_why_not(
    paper, free_udp_port, fake_vehicle, list_recorder
) -> None:
    result, (policy, _), before, after = _fly(paper, free_udp_port, fake_vehicle, list_recorder)
    assert result.ended == "duration"
    assert after == before
    messages = [(p["level"], p["message"]) for _, p in list_recorder.topic("/events") if p["name"] == "realtime"]
    if policy == os.SCHED_FIFO:
        assert messages[0][1].startswith("real-time loop thread: SCHED_FIFO 50")
        assert all(level < 3 for level, _ in messages)
    else:
        assert any(level == 3 and "SCHED_FIFO 50 not permitted" in text for level, text in messages)


def test_a_lockstep_flight_takes_no_real_time_settings(paper, list_recorder) -> None:
    from hil.sim import SimConfig, run_simulator_process

    rates = {"ATTITUDE": 50.0, "VFR_HUD": 50.0, "HIL_STATE_QUATERNION": 50.0}
    sim_config = SimConfig(lockstep=True, turbulence="off", sensor_noise=False, control_rate_hz=50.0, rates_hz=rates)
    config = FlyConfig(
        timing=TimingConfig(lockstep=True, sched_policy="fifo", cpu_affinity=(max(os.sched_getaffinity(0)),)),
        link=LinkConfig(heartbeat_wait_s=20.0),
    )
    seen: list[int] = []
    with run_simulator_process(sim_config) as sim:
        bridge = Bridge(paper.controller, SCENARIO, config)
        with MavlinkLink(sim.connect_url) as link:
            result = fly(bridge, link, list_recorder, duration_s=SCENARIO.duration_s,
                         on_tick=lambda out: seen.append(len(os.sched_getaffinity(0))))
    assert result.ended == "duration" and result.ticks > 0
    assert [p for _, p in list_recorder.topic("/events") if p["name"] == "realtime"] == []
    assert set(seen) == {len(os.sched_getaffinity(0))}  # the affinity was never narrowed
