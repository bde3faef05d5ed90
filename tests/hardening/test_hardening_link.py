"""A bad link between the flying bridge and the simulator: loss, duplicates, reordering, bursts, stalls, reboots, restarts.

The bridge (the real runner in a thread, real time, 50 Hz) talks to a real
simulator process through :class:`link_proxy.LinkProxy`. Timeouts are
shortened to keep the test short (bridge heartbeat timeout 1 s, simulator RC
override timeout 1 s); the telemetry timeout is the default 4 ticks (80 ms).
What must hold whatever the link does:

* the bridge never flies on a measurement older than its telemetry timeout
  (it fails safe instead), and every re-engage is bumpless (the first
  engaged command equals the one before it);
* every command it sends is finite and inside the actuator limits;
* the simulator returns to trim when an RC override lapses or is released.
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack

import pytest
from flight_support import ListRecorder, ThreadFlight, check_commands, decode_all, reengage_jumps, stale_engaged_ticks
from link_proxy import CLEAN, Impairment, LinkProxy

from autopilot.config import FlyConfig, LinkConfig, OutputConfig
from hil.sim import SimConfig, run_simulator_process

BUMPLESS_TOL = 1e-9
LOSSY = Impairment(loss=0.2, duplicate=0.05, reorder=0.1)
BLACKHOLE = Impairment(blackhole=True)


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _events(result, name: str) -> list[tuple[int, str]]:
    return [(t, m) for t, n, _, m in result.series.events if n == name]


@pytest.mark.slow
def test_loss_duplicates_reordering_bursts_and_a_vehicle_reboot(paper_controller, steady_scenario) -> None:
    # as ArduPilot after boot, the vehicle streams its measurements slower than the loop needs until asked
    slow = {"ATTITUDE": 4.0, "VFR_HUD": 4.0}
    sim_config = SimConfig(seed=3, turbulence="light", rates_hz=slow)
    recorder = ListRecorder()
    with ExitStack() as stack:
        sim_cm = run_simulator_process(sim_config)
        sim = sim_cm.__enter__()
        stack.callback(lambda: sim_cm.__exit__(None, None, None))
        port = sim.port
        proxy = stack.enter_context(LinkProxy(port, seed=7, max_duration_s=90.0))
        config = FlyConfig(link=LinkConfig(connect=proxy.url, heartbeat_wait_s=20.0))
        flight = stack.enter_context(
            ThreadFlight(paper_controller.controller, steady_scenario, config, duration_s=120.0, recorder=recorder)
        )
        _wait(lambda: flight.bridge.engaged, 20.0, "the first engage")
        time.sleep(1.0)
        lossy_start = time.monotonic_ns()
        proxy.impair(to_sim=LOSSY, to_bridge=LOSSY)
        time.sleep(3.0)
        lossy_end = time.monotonic_ns()
        proxy.impair(to_sim=CLEAN, to_bridge=CLEAN)
        time.sleep(0.5)
        burst_start = time.monotonic_ns()
        proxy.impair(to_bridge=BLACKHOLE)
        time.sleep(0.5)
        proxy.impair(to_bridge=CLEAN)
        burst_end = time.monotonic_ns()
        _wait(lambda: flight.bridge.engaged, 5.0, "re-engage after the burst")
        time.sleep(0.5)
        first_life = sim.stats()
        reboot_ns = time.monotonic_ns()
        sim_cm.__exit__(None, None, None)  # the vehicle reboots: a new process, the same port
        sim_cm = run_simulator_process(SimConfig(seed=4, turbulence="light", listen_port=port, rates_hz=slow))
        sim = sim_cm.__enter__()
        _wait(lambda: not flight.bridge.engaged, 5.0, "the failsafe after the reboot")
        _wait(lambda: flight.bridge.engaged, 20.0, "re-engage after the reboot")
        time.sleep(1.0)
        second_life = sim.stats()
        result = flight.finish()
    assert math.isfinite(first_life["airspeed_m_s"])
    timeout_ns = config.link.telemetry_timeout_ticks * config.timing.period_ns
    assert stale_engaged_ticks(recorder, timeout_ns) == []
    jumps = reengage_jumps(recorder)
    assert len(jumps) >= 2  # the burst and the reboot at least
    assert all(e <= BUMPLESS_TOL and t <= BUMPLESS_TOL for e, t in jumps), jumps
    commands = [p for _, p in recorder.topic("/command")]
    lossy = [c["engaged"] for c in commands if lossy_start <= c["tick_mono_ns"] < lossy_end]
    assert len(lossy) > 100 and sum(lossy) >= 0.8 * len(lossy)  # 20 % loss: still flying nearly all the time
    failsafes = [t for t, _ in _events(result, "failsafe")]
    assert any(burst_start <= t <= burst_end for t in failsafes), "no failsafe during a 0.5 s blackout"
    assert any(t >= reboot_ns for t in failsafes)
    assert proxy.counts["dropped"] > 0 and proxy.counts["duplicated"] > 0 and proxy.counts["reordered"] > 0
    assert second_life["accepted_commands"] > 0 and second_life["time_s"] < first_life["time_s"] + 30.0
    assert second_life["telemetry_rates_hz"]["ATTITUDE"] == 50.0  # the bridge asked the rebooted vehicle again
    assert check_commands(decode_all([d for _, d in proxy.from_bridge])) >= result.ticks
    print(f"\nlink: {result.ticks} ticks, {len(failsafes)} failsafes, {len(jumps)} re-engages (max jump "
          f"{max(max(j) for j in jumps):.1e}), engaged {sum(lossy)}/{len(lossy)} under 20 % loss, proxy {proxy.counts}")


@pytest.mark.slow
def test_override_lapse_stall_and_bridge_restart_with_rc_override(paper_controller, steady_scenario) -> None:
    sim_config = SimConfig(seed=5, turbulence="off", override_timeout_s=1.0)
    trim = {s.name: s.trim for s in paper_controller.controller.outputs}
    recorder = ListRecorder()
    with run_simulator_process(sim_config) as sim, LinkProxy(sim.port, seed=8, max_duration_s=90.0) as proxy:
        config = FlyConfig(
            link=LinkConfig(connect=proxy.url, heartbeat_wait_s=20.0),
            output=OutputConfig(kind="rc-override"),
        )
        with ThreadFlight(paper_controller.controller, steady_scenario, config, duration_s=120.0,
                          recorder=recorder) as flight:
            _wait(lambda: flight.bridge.engaged, 20.0, "the first engage")
            _wait(lambda: sim.stats()["throttle_command_norm"] != trim["throttle"], 5.0, "the override to act")
            # the controller's commands stop reaching the vehicle: its override lapses to trim
            lapses = sim.stats()["override_lapses"]
            proxy.impair(to_sim=BLACKHOLE)
            _wait(lambda: sim.stats()["override_lapses"] >= lapses + 2, 5.0, "the override to lapse")
            lapsed = sim.stats()
            proxy.impair(to_sim=CLEAN)
            _wait(lambda: sim.stats()["throttle_command_norm"] != trim["throttle"], 5.0, "the override to resume")
            # the vehicle stalls (nothing reaches the bridge): the bridge fails safe and releases the override
            lapses = sim.stats()["override_lapses"]
            proxy.impair(to_bridge=BLACKHOLE)
            _wait(lambda: not flight.bridge.engaged, 2.0, "the failsafe on a stalled vehicle")
            _wait(lambda: sim.stats()["throttle_command_norm"] == trim["throttle"], 2.0, "the release")
            released = sim.stats()
            time.sleep(0.3)
            proxy.impair(to_bridge=CLEAN)
            _wait(lambda: flight.bridge.engaged, 5.0, "re-engage after the stall")
            time.sleep(0.5)
            first = flight.finish()
        accepted_before = sim.stats()["accepted_commands"]
        second_recorder = ListRecorder()
        with ThreadFlight(paper_controller.controller, steady_scenario, config, duration_s=120.0,
                          recorder=second_recorder) as restarted:  # the bridge restarts: new process state, new port
            _wait(lambda: restarted.bridge.engaged, 20.0, "the restarted bridge to engage")
            _wait(lambda: sim.stats()["accepted_commands"] > accepted_before + 20, 5.0, "its commands to be accepted")
            second = restarted.finish()
    assert lapsed["elevator_command_rad"] == trim["elevator"] and lapsed["throttle_command_norm"] == trim["throttle"]
    assert released["override_lapses"] == lapses  # released by the bridge, not lapsed
    assert released["elevator_command_rad"] == trim["elevator"]
    timeout_ns = config.link.telemetry_timeout_ticks * config.timing.period_ns
    for rec in (recorder, second_recorder):
        assert stale_engaged_ticks(rec, timeout_ns) == []
        assert all(e <= BUMPLESS_TOL and t <= BUMPLESS_TOL for e, t in reengage_jumps(rec))
    assert len(reengage_jumps(recorder)) >= 1
    last_sent = decode_all([d for _, d in proxy.from_bridge if d])
    overrides = [m for m in last_sent if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert check_commands(overrides) == len(overrides) >= first.ticks + second.ticks
    assert first.ended == "test over" and second.ended == "test over"
    assert any(n == "stop" for _, n, _, _ in first.series.events)
    print(f"\nrc-override: lapse to trim after {sim_config.override_timeout_s:g} s, release on a stall, "
          f"restart: {first.ticks} + {second.ticks} ticks")
