"""The learned spin margin (``SpinMargin``) and how ``DeadlineClock`` feeds it.

The margin is checked against numpy's quantile of the same overshoots
(``method="inverted_cdf"``, the sample at or above the fraction), rounded up
to the histogram bin, plus the guard; the clock is driven by a fake clock
and a fake ``time.sleep`` that wakes a scripted overshoot late, so every
overshoot the margin sees is known exactly.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from autopilot.config import FlyConfig, TimingConfig
from autopilot.errors import AutopilotError
from autopilot.timing import POLL_STOP_NS, SPIN_MAX_PERIOD_SHARE, DeadlineClock, SpinMargin, loop_deadlines

BIN_NS = 5_000
GUARD_NS = 30_000


def _expected(samples_ns: list[int], quantile: float, *, min_ns: int, max_ns: int) -> int:
    """Independent figure: the quantile's sample, to the top of its bin, plus the guard, clamped."""
    q = int(np.quantile(np.clip(samples_ns, 0, None), quantile, method="inverted_cdf"))
    top = (min(q, max_ns) // BIN_NS + 1) * BIN_NS
    return min(max(top + GUARD_NS, min_ns), max_ns)


def _margin(**overrides) -> SpinMargin:
    options = dict(initial_ns=200_000, max_ns=1_000_000, min_ns=50_000, bin_ns=BIN_NS, guard_ns=GUARD_NS)
    options.update(overrides)
    return SpinMargin(**options)


@pytest.mark.parametrize(
    "case, samples_ns, quantile",
    [
        ("uniform 0-99 µs", [(k * 37) % 100_000 for k in range(1000)], 0.995),
        ("tight 40 µs with a 250 µs tail of 1 %", [40_000] * 990 + [250_000] * 10, 0.99),
        ("tight 40 µs with a 250 µs tail of 1 %, p99.5", [40_000] * 990 + [250_000] * 10, 0.995),
        ("early wakes count as 0", [-5_000] * 500 + [12_000] * 500, 0.995),
        ("beyond the cap", [3_000_000] * 600, 0.995),
    ],
)
def test_margin_is_the_quantile_plus_the_guard(case: str, samples_ns: list[int], quantile: float) -> None:
    margin = _margin(quantile=quantile, update_every=1)
    for sample in samples_ns:
        margin.observe(sample)
    assert margin.update() == _expected(samples_ns, quantile, min_ns=50_000, max_ns=1_000_000), case


def test_margin_keeps_its_initial_value_until_warm_and_updates_only_when_due() -> None:
    margin = _margin(initial_ns=180_000, warmup=100, update_every=50)
    for _ in range(99):
        margin.observe(400_000)
    assert margin.update() == 180_000
    margin.observe(400_000)
    # 100 seen, but only 100 since the start: due (update_every 50 <= 100).
    learned = margin.update()
    assert learned == _expected([400_000] * 100, 0.995, min_ns=50_000, max_ns=1_000_000)
    for _ in range(49):
        margin.observe(0)
    assert margin.update() == learned  # 49 new ones: not due yet


def test_margin_forgets_what_left_the_window() -> None:
    margin = _margin(window=512, warmup=512, update_every=1)
    for _ in range(512):
        margin.observe(600_000)
    assert margin.update() == _expected([600_000] * 512, 0.995, min_ns=50_000, max_ns=1_000_000)
    for _ in range(512):
        margin.observe(20_000)
    assert margin.update() == _expected([20_000] * 512, 0.995, min_ns=50_000, max_ns=1_000_000)


def test_margin_initial_value_is_clamped_to_its_bounds() -> None:
    assert _margin(initial_ns=5_000_000, max_ns=300_000).spin_ns == 300_000
    assert _margin(initial_ns=0, min_ns=50_000).spin_ns == 50_000


@pytest.mark.parametrize(
    "overrides, named",
    [
        ({"min_ns": 400_000, "max_ns": 300_000}, "min_ns"),
        ({"quantile": 1.0}, "quantile"),
        ({"quantile": 0.0}, "quantile"),
        ({"bin_ns": 0}, "bin_ns"),
        ({"guard_ns": -1}, "guard_ns"),
        ({"warmup": 5000, "window": 2048}, "warmup"),
        ({"update_every": 0}, "update_every"),
    ],
)
def test_margin_refuses_bad_parameters(overrides: dict, named: str) -> None:
    with pytest.raises(AutopilotError, match=named):
        _margin(**overrides)


class _FakeTime:
    """A monotonic clock in ns whose ``sleep`` wakes ``overshoots_ns[k]`` late on the k-th call."""

    def __init__(self, overshoots_ns: list[int]) -> None:
        self.now_ns = 1_000_000_000
        self.overshoots_ns = list(overshoots_ns)
        self.sleeps = 0

    def clock(self) -> int:
        self.now_ns += 100  # each read costs 100 ns, so spins end
        return self.now_ns

    def sleep(self, seconds: float) -> None:
        self.now_ns += math.ceil(seconds * 1e9) + self.overshoots_ns[self.sleeps % len(self.overshoots_ns)]
        self.sleeps += 1


def test_deadline_clock_reports_each_sleep_overshoot_and_never_wakes_before_the_deadline(monkeypatch) -> None:
    # Overshoots 1 µs into a 5 µs bin, so the clock reads' 100 ns never move one to the next bin.
    overshoots = [((k * 7_919) % 24) * BIN_NS + 1_000 for k in range(400)]
    fake = _FakeTime(overshoots)
    monkeypatch.setattr(time, "sleep", fake.sleep)
    margin = _margin(initial_ns=200_000, max_ns=500_000, warmup=64, update_every=16)
    clock = DeadlineClock(2_500_000, margin=margin, clock=fake.clock)
    clock.start(fake.clock() + 2_500_000)
    link_waits_s: list[float] = []

    def link_sleep(seconds: float) -> None:  # the link wakes on time: all the overshoot is time.sleep's
        link_waits_s.append(seconds)
        fake.now_ns += math.ceil(seconds * 1e9)

    spins = []
    for _ in range(len(overshoots)):
        deadline = clock.deadline_ns
        spins.append(clock.spin_ns)
        assert clock.wait(link_sleep) >= deadline
        clock.advance()
    assert len(link_waits_s) == len(overshoots) and all(0 < s < 2.5e-3 for s in link_waits_s)
    assert margin.seen == len(overshoots)
    assert margin.spin_ns == _expected(overshoots, 0.995, min_ns=50_000, max_ns=500_000)
    assert spins[0] == 200_000 and clock.spin_ns == margin.spin_ns != 200_000
    assert clock.overruns == 0


def test_deadline_clock_without_a_margin_keeps_its_spin() -> None:
    clock = DeadlineClock(10_000_000, spin_ns=123_000)
    clock.start(time.monotonic_ns() + 10_000_000)
    clock.wait(time.sleep)
    clock.advance()
    assert clock.spin_ns == 123_000 and clock.margin is None


@pytest.mark.parametrize("rate_hz, spin_max_us", [(100.0, 300.0), (400.0, 5000.0), (10.0, 5000.0)])
def test_loop_deadlines_caps_the_margin_by_spin_max_us_and_a_share_of_the_period(rate_hz, spin_max_us) -> None:
    config = FlyConfig(timing=TimingConfig(rate_hz=rate_hz, spin_max_us=spin_max_us))
    clock = loop_deadlines(config)
    assert clock.period_ns == config.timing.period_ns
    assert clock.margin.max_ns == min(round(spin_max_us * 1000), round(SPIN_MAX_PERIOD_SHARE * config.timing.period_ns))
    assert clock.spin_ns == min(round(config.timing.spin_us * 1000), clock.margin.max_ns)
    fixed = loop_deadlines(FlyConfig(timing=TimingConfig(rate_hz=rate_hz, spin_adaptive=False, spin_us=250.0)))
    assert fixed.margin is None and fixed.spin_ns == 250_000


def test_margin_describes_what_it_learned_from() -> None:
    margin = _margin(warmup=10, update_every=1, max_ns=300_000)
    assert "not learned: 0 sleeps, 10 needed" in margin.describe()
    for _ in range(20):
        margin.observe(61_000)
    margin.update()
    text = margin.describe()
    assert text.startswith(f"spin margin {margin.spin_ns / 1e3:.0f} µs learned from the last 20 of 20 sleeps")
    assert "p99.5 overshoot 65 µs" in text and "cap 300 µs" in text and "beyond" not in text
    for _ in range(2048):
        margin.observe(900_000)
    margin.update()
    assert margin.spin_ns == 300_000 and "(beyond the cap)" in margin.describe()


def test_deadline_clock_polls_through_the_spin_and_its_window_and_may_end_early(monkeypatch) -> None:
    fake = _FakeTime([0])
    monkeypatch.setattr(time, "sleep", fake.sleep)
    clock = DeadlineClock(10_000_000, spin_ns=100_000, quiet_ns=300_000, clock=fake.clock)
    clock.window_ns = 250_000
    clock.start(fake.clock() + 10_000_000)
    deadline = clock.deadline_ns
    polled: list[int] = []

    def poll() -> bool:  # the tick's telemetry is in 200 µs before the deadline
        polled.append(fake.now_ns)
        return fake.now_ns >= deadline - 200_000

    def link_sleep(seconds: float) -> None:
        fake.now_ns += math.ceil(seconds * 1e9)

    woke = clock.wait(link_sleep, poll)
    # polling began where the spin begins, window plus margin before the deadline, and ended the wait early
    assert deadline - 350_000 <= polled[0] <= deadline - 349_000
    assert deadline - 200_000 <= woke < deadline - 199_000
    clock.advance()
    deadline = clock.deadline_ns
    polled.clear()
    assert clock.wait(link_sleep, lambda: polled.append(fake.now_ns) is not None and False) >= deadline
    # never polled in the last POLL_STOP_NS (a read there could make the tick late)
    assert polled and max(polled) < deadline - POLL_STOP_NS


def test_the_low_cpu_mode_sleeps_up_to_each_deadline_and_never_spins(monkeypatch) -> None:
    fake = _FakeTime([0])
    monkeypatch.setattr(time, "sleep", lambda seconds: pytest.fail("the low-cpu wait sleeps in the caller's sleep"))
    clock = loop_deadlines(FlyConfig(timing=TimingConfig(rate_hz=50.0, mode="low-cpu")), fake.clock)
    assert (clock.spin_ns, clock.quiet_ns, clock.margin) == (0, 0, None)
    clock.start(fake.clock() + clock.period_ns)
    for _ in range(20):
        deadline = clock.deadline_ns
        reads_before = fake.now_ns
        asked: list[float] = []

        def sleep(seconds: float) -> None:  # wakes 40 µs late, as a timer does
            asked.append(seconds)  # noqa: B023 - called in this iteration only
            fake.sleep(seconds)
            fake.now_ns += 40_000

        woke = clock.wait(sleep, None)
        # one sleep, asked for all the way to the deadline; woke after it; a handful of clock reads, no spin
        assert len(asked) == 1 and abs(asked[0] * 1e9 - (deadline - reads_before)) < 1_000
        assert deadline <= woke <= deadline + 41_000
        assert (fake.now_ns - woke) < 1_000
        clock.advance()
        fake.now_ns = clock.deadline_ns - clock.period_ns + 3_000_000  # the tick's work took 3 ms
