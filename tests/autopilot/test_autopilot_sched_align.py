"""PhaseAligner on synthetic arrivals, and a real-time flight against the simulator aligning its grid once."""

from __future__ import annotations

import random

import pytest

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LinkConfig, TimingConfig, parse_config_toml
from autopilot.errors import AutopilotError
from autopilot.link import MavlinkLink
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml
from autopilot.timing import PhaseAligner

PERIOD = 10_000_000


def _feed(aligner: PhaseAligner, phases_ns: list[int], *, start_ns: int = 5 * PERIOD) -> tuple[int | None, list[int]]:
    """Tick k's deadline at start + k period; its sample arrived ``phase`` after the grid point before it."""
    result = None
    deadlines, arrivals = [], []
    for k, phase in enumerate(phases_ns):
        deadline = start_ns + k * PERIOD
        arrival = deadline - PERIOD + phase
        out = aligner.observe(deadline, arrival)
        deadlines.append(deadline)
        arrivals.append(arrival)
        if out is not None:
            assert result is None, "the aligner answers once"
            result = out
    return result, list(arrivals)


def _ages_after(delay_ns: int, arrivals: list[int], start_ns: int) -> list[int]:
    """Wait from each arrival to the next deadline of the delayed grid."""
    return [(start_ns + delay_ns - a) % PERIOD for a in arrivals]


@pytest.mark.parametrize("phase_ns", [3_000_000, 9_950_000, 50_000])
def test_the_delay_puts_the_deadlines_just_after_nearly_every_arrival(phase_ns):
    rng = random.Random(phase_ns)
    aligner = PhaseAligner(PERIOD, settle_ticks=0, samples=400, quantile=0.99, guard_ns=100_000)
    phases = [(phase_ns + rng.randint(-150_000, 150_000)) % PERIOD for _ in range(400)]
    delay, arrivals = _feed(aligner, phases)
    assert delay is not None and 0 <= delay < PERIOD and not aligner.reason
    ages = sorted(_ages_after(delay, arrivals, 5 * PERIOD))
    # before: a sample waited up to a period; after: guard + scatter for all but the latest 1 %
    assert ages[int(0.98 * len(ages))] <= 100_000 + 300_000
    assert sum(age > 400_000 for age in ages) <= 0.02 * len(ages)
    assert aligner.aligned_at_tick == 400 and aligner.scatter_ns <= 200_000


def test_it_waits_for_the_settle_ticks_and_counts_each_sample_once():
    aligner = PhaseAligner(PERIOD, settle_ticks=10, samples=8)
    for k in range(10):  # settling: not counted
        assert aligner.observe(k * PERIOD, k * PERIOD - 1_000_000) is None
    for k in range(10, 30):  # the same sample again and again: counted once
        assert aligner.observe(k * PERIOD, 9 * PERIOD) is None
    outs = [aligner.observe(k * PERIOD, k * PERIOD - 2_000_000) for k in range(30, 40)]
    assert sum(o is not None for o in outs) == 1 and aligner.done
    assert aligner.observe(50 * PERIOD, 50 * PERIOD - 1) is None  # after its answer, never again
    assert aligner.observe(51 * PERIOD, None) is None


def test_a_stream_without_a_stable_phase_is_left_alone():
    rng = random.Random(1)
    aligner = PhaseAligner(PERIOD, settle_ticks=0, samples=200)
    delay, _ = _feed(aligner, [rng.randrange(PERIOD) for _ in range(200)])
    assert delay == 0 and "not stable" in aligner.reason and "not aligned" in aligner.describe()


@pytest.mark.parametrize(
    "kwargs", [{"settle_ticks": -1}, {"samples": 2}, {"quantile": 1.0}, {"quantile": 0.2}, {"guard_ns": -5}]
)
def test_bad_aligner_settings_are_refused(kwargs):
    settings = {"settle_ticks": 0, "samples": 16, **kwargs}
    with pytest.raises(AutopilotError, match="phase aligner"):
        PhaseAligner(PERIOD, **settings)


def test_the_key_is_in_the_config_file():
    assert FlyConfig().timing.align_to_telemetry is True
    config = parse_config_toml("[timing]\nalign_to_telemetry = false\n", source="a.toml")
    assert config.timing.align_to_telemetry is False and parse_config_toml(config.to_toml(), source="again") == config
    with pytest.raises(Exception, match="align_to_telemetry"):
        parse_config_toml('[timing]\nalign_to_telemetry = "yes"\n', source="b.toml")


@pytest.mark.slow
@pytest.mark.parametrize(("align", "on_telemetry"), [(True, True), (True, False), (False, True)])
def test_a_real_time_flight_aligns_its_grid_when_asked(paper, list_recorder, align, on_telemetry):
    from hil.sim import SimConfig, run_simulator_process

    scenario = parse_scenario_toml("name = 'hold'\nduration_s = 2.5\n", source="hold")
    config = FlyConfig(
        timing=TimingConfig(rate_hz=50.0, sched_policy="other", align_to_telemetry=align, tick_on_telemetry=on_telemetry),
        link=LinkConfig(heartbeat_wait_s=20.0),
    )
    with run_simulator_process(SimConfig(turbulence="off", sensor_noise=False)) as sim:
        bridge = Bridge(paper.controller, scenario, config)
        with MavlinkLink(sim.connect_url) as link:
            result = fly(bridge, link, list_recorder, duration_s=scenario.duration_s)
    assert result.ended == "duration"
    events = [p["message"] for _, p in list_recorder.topic("/events") if p["name"] == "realtime"]
    aligned = [m for m in events if "tick grid" in m]
    timing = [p for _, p in list_recorder.topic("/loop_timing")]
    early = [p for p in timing if p["early"]]
    if align:
        # once, or again if the phase moved on a busy machine; every alignment says so
        assert aligned[0].startswith("tick grid aligned to the telemetry at tick")
        assert len([m for m in aligned if m.startswith("tick grid aligned")]) == result.alignments >= 1
        assert result.aligned_at_tick >= 50 + 25  # 1 s to settle, then 25 new samples
    else:
        assert aligned == [] and result.aligned_at_tick is None and result.alignments == 0
    loop = [p["message"] for _, p in list_recorder.topic("/events") if p["name"] == "loop"]
    assert len(loop) == 1 and loop[0].startswith("garbage collection between ticks")
    if align and on_telemetry:
        assert early, f"no tick ran on its telemetry's arrival: {events}"
        assert min(p["tick"] for p in early) >= 50 + 25  # never before the grid is aligned
        for p in early:  # before its deadline, after the telemetry that completed its input
            assert p["wake_mono_ns"] < p["deadline_mono_ns"] and p["lateness_us"] >= 0.0
            assert p["telemetry_to_command_us"] >= p["compute_us"]
    else:
        assert early == []


def _aligned(window_phase_ns: int = 2_000_000, **kwargs) -> tuple[PhaseAligner, int]:
    """An aligner aligned on a steady stream (phases around ``window_phase_ns``); returns it and its delay."""
    aligner = PhaseAligner(PERIOD, settle_ticks=0, samples=32, guard_ns=250_000, realign_after=8, **kwargs)
    rng = random.Random(7)
    delay, _ = _feed(aligner, [window_phase_ns + rng.randrange(-20_000, 20_000) for _ in range(32)])
    assert delay is not None and aligner.alignments == 1
    return aligner, delay


def test_the_window_runs_from_the_earliest_sample_to_the_deadline():
    aligner, _delay = _aligned()
    # spread of the samples (at most 40 µs) plus the guard: where arrivals are expected before each deadline
    assert 250_000 <= aligner.window_ns <= 250_000 + 40_000
    assert "arrivals from" in aligner.describe()


def test_a_moved_stream_is_aligned_again_after_realign_after_misses_in_a_row():
    aligner, _delay = _aligned()
    deadline = 100 * PERIOD
    arrival_phase = -150_000  # in the window: 150 µs before each deadline
    for k in range(50):
        assert aligner.observe(deadline + k * PERIOD, deadline + k * PERIOD + arrival_phase) is None
    assert not aligner.realigning
    # 7 misses (after the deadline), one sample back in the window, 7 more misses: still aligned
    base = deadline + 50 * PERIOD
    for k in range(15):
        phase = arrival_phase if k == 7 else 400_000
        assert aligner.observe(base + k * PERIOD, base + k * PERIOD + phase) is None
    assert not aligner.realigning
    # the 8th miss in a row: collect again, then one new delay
    base += 15 * PERIOD
    assert aligner.observe(base, base + 400_000) is None
    assert aligner.realigning and "aligning again" in aligner.describe()
    outs = [aligner.observe(base + k * PERIOD, base + k * PERIOD - PERIOD + 3_000_000) for k in range(1, 33)]
    new = [o for o in outs if o is not None]
    assert len(new) == 1 and aligner.alignments == 2 and not aligner.realigning
    assert "(alignment 2)" in aligner.describe()


def test_without_realign_after_the_alignment_is_once():
    aligner = PhaseAligner(PERIOD, settle_ticks=0, samples=16)
    _feed(aligner, [1_000_000] * 16)
    for k in range(100):  # every sample off its phase: nothing happens
        assert aligner.observe((50 + k) * PERIOD, (50 + k) * PERIOD + 5_000_000) is None
    assert aligner.alignments == 1 and not aligner.realigning
    with pytest.raises(AutopilotError, match="realign_after"):
        PhaseAligner(PERIOD, settle_ticks=0, samples=16, realign_after=0)


@pytest.mark.slow
def test_a_low_cpu_flight_ticks_on_its_deadlines_with_one_wake_up_each(paper, list_recorder) -> None:
    from hil.sim import SimConfig, run_simulator_process

    scenario = parse_scenario_toml("name = 'hold'\nduration_s = 2.5\n", source="hold")
    config = FlyConfig(timing=TimingConfig(rate_hz=50.0, mode="low-cpu"), link=LinkConfig(heartbeat_wait_s=20.0))
    with run_simulator_process(SimConfig(turbulence="off", sensor_noise=False)) as sim:
        bridge = Bridge(paper.controller, scenario, config)
        with MavlinkLink(sim.connect_url) as link:
            result = fly(bridge, link, list_recorder, duration_s=scenario.duration_s)
    assert result.ended == "duration" and result.ticks >= 100
    timing = [p for _, p in list_recorder.topic("/loop_timing")]
    assert not any(p["early"] for p in timing)  # no tick on the telemetry's arrival
    assert all(p["wake_mono_ns"] >= p["deadline_mono_ns"] for p in timing)  # never woke before its deadline
    events = [p["message"] for _, p in list_recorder.topic("/events") if p["name"] == "realtime"]
    assert "timing mode low-cpu: no spin, one wake-up per tick at its deadline" in events
    assert not any(m.startswith("spin margin") for m in events)  # nothing learned: nothing spun
    engaged = [p for _, p in list_recorder.topic("/command") if p.get("engaged")]
    assert engaged  # it flew the law, not only the failsafe
