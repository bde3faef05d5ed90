"""Absolute-deadline scheduling: sleep most of the way, spin the rest; the loop thread's real-time settings.

Deadline ``k`` is ``start_ns + k * period_ns`` on ``time.monotonic_ns()``:
integer nanoseconds on a fixed grid, so the rate never drifts whatever each
tick costs. Waiting for a deadline has three phases: until ``quiet_ns +
spin_ns`` before it, the caller's ``sleep`` (which waits on the link and
reads what arrives); then a plain ``time.sleep`` until ``spin_ns`` before it,
so that reading a burst of packets can never run into the deadline (what
arrives then is read right after the wake, before the tick's snapshot);
then a spin on the clock, because the host's timers wake a sleeper tens to
hundreds of microseconds late while a spin wakes within a microsecond. The
spin can read the link as it goes (``poll``) and end early when the tick's
input is in; aligned to the telemetry (:class:`PhaseAligner`) it starts
where the arrivals are expected (``window_ns``).

How late that ``time.sleep`` wakes depends on the machine (timer slack,
idle states, a hypervisor, other tasks), so the spin margin can be learned
(:class:`SpinMargin`): it spins for a high quantile of the overshoots seen,
within a share of the period.

A tick that ends after the next deadline is an overrun: the missed deadlines
are skipped (counted in ``overruns``), never run late in a burst.

The loop thread's settings (:func:`enter_realtime`, undone by
:meth:`RealtimeThread.restore`): a 1 ns timer slack (``PR_SET_TIMERSLACK``;
Linux otherwise lets a sleep end up to 50 µs late to batch wake-ups), the
``SCHED_FIFO`` policy when permitted (a waking FIFO thread preempts every
normal task at once; a normal one may wait for the running task's time
slice), memory locked when permitted (``mlockall``, no page of the process
paged out under memory pressure), an optional CPU affinity, and on request
a bound on the CPUs' idle wake-up latency (``/dev/cpu_dma_latency``). Only the
calling thread's policy, slack and affinity change; other threads (a log
writer) keep theirs.
"""

from __future__ import annotations

import ctypes
import gzip
import math
import os
import platform
import resource
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from autopilot.errors import AutopilotError

class SchedPolicy(StrEnum):
    """The loop thread's ``sched_policy``: ``auto`` takes SCHED_FIFO when permitted (a warning otherwise),
    ``fifo`` requires it, ``other`` never takes it."""

    AUTO = "auto"
    FIFO = "fifo"
    OTHER = "other"


SCHED_POLICIES = tuple(p.value for p in SchedPolicy)

#: The learned spin margin never exceeds this share of the period (:func:`loop_deadlines`).
SPIN_MAX_PERIOD_SHARE = 0.2

#: Event levels of :meth:`RealtimeThread.messages` (those of ``logs.channels``).
LEVEL_INFO, LEVEL_WARNING = 2, 3

_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
#: ``mlockall`` flags of the architectures that use asm-generic/mman.h (x86, ARM, RISC-V).
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_GENERIC_MMAN_MACHINES = ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv6l", "armv7l", "armv8l", "riscv64")
_CAP_IPC_LOCK = 14
_CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
#: The largest ``cpu_dma_latency_us`` (10 s: no bound in practice).
CPU_DMA_LATENCY_MAX_US = 10_000_000


class SpinMargin:
    """The spin margin, learned from how late the sleep before the spin wakes.

    Each wait reports its overshoot (wake instant minus the instant the
    sleep was asked to end). The margin is

    .. math:: s = \\min(\\max(q_{p}(\\text{last } n \\text{ overshoots}) + g,\\ s_{min}),\\ s_{max})

    with ``p = quantile``, ``g = guard_ns``, over the last ``window``
    overshoots, recomputed every ``update_every`` of them once ``warmup``
    have been seen (``initial_ns`` until then). A wake later than the margin
    is a late tick, so ``1 - quantile`` bounds the share of ticks made late
    by the sleep itself (other causes, such as a host stall during the
    spin, come on top). The spin costs about ``s`` minus the mean overshoot
    of CPU per tick, hence the cap ``max_ns``.

    Overshoots are kept in a histogram of ``bin_ns`` bins up to ``max_ns``
    (one above it is counted in the last bin), so an update is a scan of at
    most ``max_ns / bin_ns`` bins and a report is two increments.

    Parameters
    ----------
    initial_ns:
        The margin before ``warmup`` overshoots were seen (clamped to the bounds).
    max_ns:
        The largest margin (the CPU budget of the spin).
    min_ns:
        The smallest margin (default 50 µs).
    quantile:
        The overshoot quantile to cover (default 0.995).
    guard_ns:
        Added to the quantile (default 30 µs): the time from the wake to the
        clock read, and the quantile's own sampling error.
    window, warmup, update_every:
        Overshoots kept (default 2048), needed before learning (256), and
        between updates (64).
    bin_ns:
        Histogram resolution (default 5 µs).
    """

    __slots__ = (
        "initial_ns", "min_ns", "max_ns", "quantile", "guard_ns", "window", "warmup", "update_every", "bin_ns",
        "spin_ns", "quantile_ns", "seen", "_ring", "_counts", "_since_update",
    )

    def __init__(
        self,
        *,
        initial_ns: int,
        max_ns: int,
        min_ns: int = 50_000,
        quantile: float = 0.995,
        guard_ns: int = 30_000,
        window: int = 2048,
        warmup: int = 256,
        update_every: int = 64,
        bin_ns: int = 5_000,
    ) -> None:
        if not 0 <= min_ns <= max_ns:
            raise AutopilotError(f"spin margin: min_ns {min_ns} and max_ns {max_ns}; allowed: 0 <= min_ns <= max_ns")
        if not 0.0 < quantile < 1.0:
            raise AutopilotError(f"spin margin: quantile {quantile!r}; allowed: strictly between 0 and 1")
        if guard_ns < 0 or bin_ns <= 0:
            raise AutopilotError(f"spin margin: guard_ns {guard_ns}, bin_ns {bin_ns}; allowed: guard_ns >= 0, bin_ns > 0")
        if not 1 <= warmup <= window or update_every < 1:
            raise AutopilotError(
                f"spin margin: window {window}, warmup {warmup}, update_every {update_every}; "
                "allowed: 1 <= warmup <= window, update_every >= 1"
            )
        self.initial_ns, self.min_ns, self.max_ns = int(initial_ns), int(min_ns), int(max_ns)
        self.quantile, self.guard_ns, self.bin_ns = float(quantile), int(guard_ns), int(bin_ns)
        self.window, self.warmup, self.update_every = int(window), int(warmup), int(update_every)
        self.spin_ns = min(max(self.initial_ns, self.min_ns), self.max_ns)
        self.quantile_ns: int | None = None
        self.seen = 0
        self._ring = [0] * self.window
        self._counts = [0] * (self.max_ns // self.bin_ns + 1)
        self._since_update = 0

    def observe(self, overshoot_ns: int) -> None:
        """Report one sleep's overshoot (negative: it woke early, counted as 0)."""
        top = len(self._counts) - 1
        b = min(max(overshoot_ns, 0) // self.bin_ns, top)
        slot = self.seen % self.window
        if self.seen >= self.window:
            self._counts[self._ring[slot]] -= 1
        self._ring[slot] = b
        self._counts[b] += 1
        self.seen += 1
        self._since_update += 1

    def update(self) -> int:
        """Recompute the margin if due (call it off the critical path); return it."""
        if self.seen < self.warmup or self._since_update < self.update_every:
            return self.spin_ns
        self._since_update = 0
        n = min(self.seen, self.window)
        needed = self.quantile * n
        total = 0
        for b, count in enumerate(self._counts):
            total += count
            if total >= needed:
                break
        self.quantile_ns = (b + 1) * self.bin_ns
        self.spin_ns = min(max(self.quantile_ns + self.guard_ns, self.min_ns), self.max_ns)
        return self.spin_ns

    def describe(self) -> str:
        """One line for the run's events: the margin, and what it was learned from."""
        if self.quantile_ns is None:
            return f"spin margin {self.spin_ns / 1e3:.0f} µs (not learned: {self.seen} sleeps, {self.warmup} needed)"
        beyond = " (beyond the cap)" if self.quantile_ns >= self.max_ns else ""
        return (
            f"spin margin {self.spin_ns / 1e3:.0f} µs learned from the last {min(self.seen, self.window)} of "
            f"{self.seen} sleeps: their p{100 * self.quantile:g} overshoot {self.quantile_ns / 1e3:.0f} µs{beyond}, "
            f"cap {self.max_ns / 1e3:.0f} µs"
        )


#: A spin stops polling the link this long before the deadline: reading and decoding a datagram takes
#: 50-150 µs with the caches cold after a sleep (virtual machine), and one started later would make the tick late.
POLL_STOP_NS = 150_000


class DeadlineClock:
    """Deadlines on a fixed grid with sleep-then-spin waits.

    Parameters
    ----------
    period_ns:
        The tick period.
    spin_ns:
        How long before a deadline to stop sleeping and spin (default 200 µs);
        with ``margin``, the margin's current value instead.
    quiet_ns:
        How long before the spin to stop reading the link (default 300 µs).

    ``window_ns`` (0 until set, by the telemetry alignment) lengthens the
    spin so that it covers the telemetry's expected arrivals;
    ``poll_stop_ns`` (default :data:`POLL_STOP_NS`) is how long before the
    deadline the spin stops reading the link (0 when the tick may run on its
    telemetry: the datagram must be decoded before the tick either way).
    margin:
        A :class:`SpinMargin` that learns ``spin_ns`` from the waits (optional).
    clock:
        The monotonic clock in nanoseconds (default ``time.monotonic_ns``).
    """

    __slots__ = (
        "period_ns", "spin_ns", "quiet_ns", "window_ns", "poll_stop_ns", "margin", "_clock", "start_ns", "index",
        "overruns",
    )

    def __init__(
        self,
        period_ns: int,
        *,
        spin_ns: int = 200_000,
        quiet_ns: int = 300_000,
        margin: SpinMargin | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.period_ns = int(period_ns)
        self.margin = margin
        self.spin_ns = int(spin_ns) if margin is None else margin.spin_ns
        self.quiet_ns = int(quiet_ns)
        self.window_ns = 0
        self.poll_stop_ns = POLL_STOP_NS
        self._clock = clock
        self.start_ns = 0
        self.index = 0
        self.overruns = 0

    def start(self, start_ns: int) -> None:
        """Put deadline 0 at ``start_ns``."""
        self.start_ns = int(start_ns)
        self.index = 0
        self.overruns = 0

    @property
    def deadline_ns(self) -> int:
        return self.start_ns + self.index * self.period_ns

    def delay(self, delay_ns: int) -> None:
        """Move the whole grid later by ``delay_ns`` (the next interval is that much longer)."""
        self.start_ns += int(delay_ns)

    def wait(
        self,
        sleep: Callable[[float], None],
        poll: Callable[[], bool] | None = None,
        warm: Callable[[], None] | None = None,
    ) -> int:
        """Wait for the current deadline; return the wake-up instant.

        ``sleep(seconds)`` is called while more than ``quiet_ns + spin_ns``
        (plus ``window_ns``) remain (it may return early, e.g. when a packet
        arrives); then ``warm()`` (if given, and the spin is still ahead) and
        ``time.sleep`` to that spin start (its overshoot is
        reported to the margin); the last stretch spins. While spinning,
        ``poll()`` (if given) is called until ``poll_stop_ns`` before
        the deadline: it reads at most one packet, and when it returns True
        the tick's input is complete and the wait ends at once, early.
        """
        deadline = self.deadline_ns
        clock = self._clock
        spin_ns = self.spin_ns + self.window_ns
        now = clock()
        busy_ns = self.quiet_ns + spin_ns
        while deadline - now > busy_ns:
            sleep((deadline - now - busy_ns) / 1e9)
            now = clock()
        if warm is not None and deadline - now > spin_ns:
            warm()
            now = clock()
        if deadline - now > spin_ns:
            time.sleep((deadline - now - spin_ns) / 1e9)
            now = clock()
            if self.margin is not None:
                self.margin.observe(now - (deadline - spin_ns))
        if poll is not None:
            last_poll = deadline - self.poll_stop_ns
            while now < last_poll:
                if poll():
                    return clock()
                now = clock()
        while now < deadline:
            now = clock()
        return now

    def advance(self) -> int:
        """Move to the next deadline not yet past; return how many were skipped (overruns).

        With a margin, its update (if due) happens here, after the tick's work.
        """
        if self.margin is not None:
            self.spin_ns = self.margin.update()
        self.index += 1
        now = self._clock()
        missed = 0
        if now > self.deadline_ns:
            missed = (now - self.deadline_ns) // self.period_ns + 1
            self.index += missed
            self.overruns += missed
        return missed


class PhaseAligner:
    """Delay the deadline grid to just after the telemetry's arrival phase (once, or again when it moves).

    A vehicle that streams its telemetry at the loop rate sends each sample at
    a fixed phase of its own clock; a loop on another grid waits, on every
    tick, from the sample's arrival to its next deadline. Against the
    built-in simulator that wait is nearly a whole period (its stream restarts
    when the loop's ``SET_MESSAGE_INTERVAL`` arrives, just after a tick).

    :meth:`observe` takes each tick's deadline and the arrival of the freshest
    measurement it used. From tick ``settle_ticks`` on it collects the phase
    of each new arrival after the grid, ``p = (arrival - deadline) mod
    period``; with ``samples`` of them it takes their circular mean ``μ`` and
    the ``quantile`` of their signed scatter ``e`` about it, and returns the
    one delay ``δ = (μ + q(e) + guard_ns) mod period`` (in ``[0, period)``)
    that puts the deadlines ``guard_ns`` after all but the latest
    ``1 - quantile`` of the samples. After that it returns ``None`` for ever.
    When ``q(|e|) + guard_ns`` exceeds a quarter of the period the stream has
    no stable phase (another rate, or too much scatter): the delay is 0 and
    :attr:`reason` says why.

    One interval of the loop is then ``δ`` longer; the grid is fixed again
    from there (no drift): an achieved rate is to be measured from
    :attr:`aligned_at_tick` on. :attr:`window_ns` is then the span from the
    earliest sample seen to the new deadlines, ``q(e) - min(e) + guard_ns``:
    where the arrivals are expected before each deadline.

    With ``realign_after``, it keeps watching: after that many new samples
    in a row outside ``[-(window_ns + guard_ns), 0]`` of their tick's
    deadline (the vehicle restarted its stream, its clock drifted, or its
    sends fell behind), :attr:`realigning` is set, it collects ``samples``
    phases again and returns one new delay (:attr:`alignments` counts them).
    """

    __slots__ = ("period_ns", "settle_ticks", "samples", "quantile", "guard_ns", "realign_after", "_phases",
                 "_last_arrival", "_ticks", "_misses", "aligned_at_tick", "alignments", "realigning", "delay_ns",
                 "scatter_ns", "window_ns", "reason")

    def __init__(
        self,
        period_ns: int,
        *,
        settle_ticks: int,
        samples: int,
        quantile: float = 0.99,
        guard_ns: int = 100_000,
        realign_after: int | None = None,
    ) -> None:
        if period_ns <= 0 or settle_ticks < 0 or samples < 4 or not 0.5 <= quantile < 1.0 or guard_ns < 0:
            raise AutopilotError(
                f"phase aligner: period_ns {period_ns} > 0, settle_ticks {settle_ticks} >= 0, samples {samples} >= 4, "
                f"quantile {quantile} in [0.5, 1), guard_ns {guard_ns} >= 0 required"
            )
        if realign_after is not None and realign_after < 1:
            raise AutopilotError(f"phase aligner: realign_after {realign_after} >= 1 (or None: align once) required")
        self.realign_after = realign_after
        self._misses = 0
        self.alignments = 0
        self.realigning = False
        self.period_ns = int(period_ns)
        self.settle_ticks = int(settle_ticks)
        self.samples = int(samples)
        self.quantile = float(quantile)
        self.guard_ns = int(guard_ns)
        self._phases: list[int] = []
        self._last_arrival: int | None = None
        self._ticks = 0
        self.aligned_at_tick: int | None = None
        self.delay_ns = 0
        self.scatter_ns = 0
        self.window_ns = 0
        self.reason = ""

    @property
    def done(self) -> bool:
        """Whether the aligner has given its answer."""
        return self.aligned_at_tick is not None

    def observe(self, deadline_ns: int, arrival_ns: int | None) -> int | None:
        """Note one tick; the grid's delay in ns when an alignment completes (``None`` otherwise)."""
        tick = self._ticks
        self._ticks += 1
        new = arrival_ns is not None and arrival_ns != self._last_arrival
        self._last_arrival = arrival_ns
        if self.aligned_at_tick is not None and not self.realigning:
            if new and not self.reason and self.realign_after is not None:
                self._track(arrival_ns - deadline_ns)
            return None
        if tick >= self.settle_ticks and new:
            self._phases.append((arrival_ns - deadline_ns) % self.period_ns)
        if len(self._phases) < self.samples:
            return None
        self.aligned_at_tick = tick + 1
        self.alignments += 1
        self.realigning = False
        period = self.period_ns
        angles = [2.0 * math.pi * p / period for p in self._phases]
        mean = math.atan2(sum(map(math.sin, angles)), sum(map(math.cos, angles))) % (2.0 * math.pi)
        mean_ns = mean / (2.0 * math.pi) * period
        scatter = sorted(((p - mean_ns + period / 2) % period) - period / 2 for p in self._phases)
        late_ns = scatter[min(len(scatter) - 1, int(self.quantile * len(scatter)))]
        spread_ns = max(abs(scatter[0]), abs(late_ns))
        self.scatter_ns = int(round(spread_ns))
        if spread_ns + self.guard_ns > period / 4:
            self.reason = (
                f"telemetry phase not stable enough to align to (scatter {spread_ns / 1e3:.0f} µs + guard "
                f"{self.guard_ns / 1e3:.0f} µs > a quarter period {period / 4e3:.0f} µs)"
            )
            return 0
        self.delay_ns = int(round(mean_ns + late_ns + self.guard_ns)) % period
        self.window_ns = int(round(late_ns - scatter[0] + self.guard_ns))
        return self.delay_ns

    def _track(self, offset_ns: int) -> None:
        """Aligned: a new sample ``offset_ns`` from its tick's deadline; lost after ``realign_after`` misses in a row.

        A sample belongs in ``[-(window_ns + guard_ns), 0]`` (the window before the deadline, with a guard); one
        after the deadline (a positive offset, once wrapped into half a period) or further ahead is a miss. Lost,
        the aligner collects ``samples`` phases again and returns one new delay.
        """
        period = self.period_ns
        offset = (offset_ns + period // 2) % period - period // 2
        if 0 < offset or offset < -(self.window_ns + self.guard_ns):
            self._misses += 1
        else:
            self._misses = 0
        if self._misses >= self.realign_after:
            self._misses = 0
            self._phases = []
            self.realigning = True

    def describe(self) -> str:
        """One line for the run's events."""
        if self.reason:
            return f"tick grid not aligned to the telemetry: {self.reason}"
        if self.realigning:
            return (
                f"telemetry off its aligned phase for {self.realign_after} samples in a row: aligning again "
                f"(from {self.samples} new samples)"
            )
        again = "" if self.alignments <= 1 else f" (alignment {self.alignments})"
        return (
            f"tick grid aligned to the telemetry{again} at tick {self.aligned_at_tick}: deadlines {self.delay_ns / 1e3:.0f} µs "
            f"later, {self.guard_ns / 1e3:.0f} µs after the {self.quantile:.0%} arrival (scatter {self.scatter_ns / 1e3:.0f} µs; "
            f"arrivals from {self.window_ns / 1e3:.0f} µs before a deadline)"
        )


#: The aligner's guard after the 99 % arrival: a deadline-driven tick needs little; one that runs on its
#: telemetry's arrival (``tick_on_telemetry``) needs room to read and decode it before the deadline
#: (50-120 µs for two datagrams with the caches cold after a sleep, on a virtual machine).
ALIGN_GUARD_NS = 100_000
ALIGN_GUARD_ON_TELEMETRY_NS = 250_000


def telemetry_aligner(config: Any) -> PhaseAligner:
    """The :class:`PhaseAligner` of a ``FlyConfig``: settle 1 s (the stream at the loop rate), then 0.5 s of samples;
    aligned again after a quarter second (at least 8 samples) of telemetry off its phase."""
    rate = config.timing.rate_hz
    guard_ns = ALIGN_GUARD_ON_TELEMETRY_NS if config.timing.tick_on_telemetry else ALIGN_GUARD_NS
    return PhaseAligner(
        config.timing.period_ns,
        settle_ticks=round(rate),
        samples=max(16, round(rate / 2)),
        guard_ns=guard_ns,
        realign_after=max(8, round(rate / 4)),
    )


def split_cpus_for_simulator(allowed: set[int] | frozenset[int]) -> tuple[int, tuple[int, ...]] | None:
    """The CPU for a simulator on this machine and the loop's CPUs: the last allowed one, and the rest.

    ``None`` with fewer than two CPUs. A spinning SCHED_FIFO loop keeps its CPU; a simulator that shares it
    cannot send its next sample on time (see the README, "The simulator on the same machine").
    """
    cpus = sorted(allowed)
    if len(cpus) < 2:
        return None
    return cpus[-1], tuple(cpus[:-1])


# ------------------------------------------------------------------ the loop thread's settings


@dataclass(frozen=True)
class RealtimeRequest:
    """What the real-time loop thread asks for (from the ``FlyConfig``).

    ``sched_policy``: ``auto`` (SCHED_FIFO at ``sched_priority`` when
    permitted, otherwise the normal policy and a warning), ``fifo`` (SCHED_FIFO
    or :class:`~autopilot.errors.AutopilotError`), ``other`` (never).
    ``lock_memory``: ``mlockall`` when permitted (CAP_IPC_LOCK or an
    unlimited RLIMIT_MEMLOCK: a finite limit would make later allocations
    fail). ``cpus``: the CPUs to run on (``None``: leave the affinity).
    ``timer_slack_ns``: the thread's timer slack (``None``: leave it).
    ``cpu_dma_latency_us``: while the loop runs, no CPU of the machine
    enters an idle state slower than this to wake from (``0``: none, idle
    CPUs poll), through ``/dev/cpu_dma_latency`` (root); ``None``: leave
    idle alone. Machine-wide and costly in power, hence never by default.
    """

    sched_policy: str = "auto"
    sched_priority: int = 50
    lock_memory: bool = True
    cpus: tuple[int, ...] | None = None
    timer_slack_ns: int | None = 1
    cpu_dma_latency_us: int | None = None

    def __post_init__(self) -> None:
        if self.sched_policy not in SCHED_POLICIES:
            raise AutopilotError(f"sched_policy: got {self.sched_policy!r}, allowed: {', '.join(SCHED_POLICIES)}")
        if not 1 <= self.sched_priority <= 99:
            raise AutopilotError(f"sched_priority: got {self.sched_priority!r}, allowed: 1 to 99")
        if self.cpus is not None and (not self.cpus or any(c < 0 for c in self.cpus)):
            raise AutopilotError(f"cpu_affinity: got {self.cpus!r}, allowed: a non-empty list of CPU numbers >= 0")
        if self.timer_slack_ns is not None and self.timer_slack_ns < 1:
            raise AutopilotError(f"timer slack: got {self.timer_slack_ns!r} ns, allowed: >= 1 ns")
        if self.cpu_dma_latency_us is not None and not 0 <= self.cpu_dma_latency_us <= CPU_DMA_LATENCY_MAX_US:
            raise AutopilotError(
                f"cpu_dma_latency_us: got {self.cpu_dma_latency_us!r}, allowed: 0 to {CPU_DMA_LATENCY_MAX_US}"
            )


@dataclass
class RealtimeThread:
    """What :func:`enter_realtime` changed on the calling thread, and how to undo it.

    ``policy`` is what the thread runs under (``"SCHED_FIFO 50"``,
    ``"SCHED_OTHER"``); ``notes`` say what was not applied and why;
    ``kernel_preemption`` is :func:`kernel_preemption`'s mode.
    """

    policy: str
    timer_slack_ns: int | None
    memory_locked: bool
    cpus: tuple[int, ...] | None
    notes: list[tuple[int, str]] = field(default_factory=list)
    cpu_dma_latency_us: int | None = None
    kernel_preemption: str = "unknown"
    _undo: list[Callable[[], None]] = field(default_factory=list, repr=False)

    def messages(self) -> list[tuple[int, str]]:
        """``(level, text)`` lines for the run's events: what applies, then each refusal."""
        slack = "default timer slack" if self.timer_slack_ns is None else f"timer slack {self.timer_slack_ns} ns"
        memory = "memory locked" if self.memory_locked else "memory not locked"
        cpus = "any CPU" if self.cpus is None else f"CPUs {list(self.cpus)}"
        idle = "" if self.cpu_dma_latency_us is None else f", CPU idle wake-up <= {self.cpu_dma_latency_us} µs"
        line = f"real-time loop thread: {self.policy}, {slack}, {memory}, {cpus}{idle}; kernel preemption {self.kernel_preemption}"
        return [(LEVEL_INFO, line)] + self.notes

    def restore(self) -> None:
        """Undo every change, last first (each undo is attempted; none raises)."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except OSError:
                pass


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def get_timer_slack_ns() -> int | None:
    """The calling thread's timer slack in ns (``None`` where ``prctl`` is not available)."""
    if platform.system() != "Linux":
        return None
    return int(_libc().prctl(_PR_GET_TIMERSLACK, ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0)))


def set_timer_slack_ns(slack_ns: int) -> None:
    """Set the calling thread's timer slack (Linux ``PR_SET_TIMERSLACK``; no privilege needed)."""
    libc = _libc()
    if libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0)) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"prctl(PR_SET_TIMERSLACK, {slack_ns}): {os.strerror(errno)}")


def _policy_name(policy: int, priority: int) -> str:
    if policy == getattr(os, "SCHED_FIFO", -1):
        return f"SCHED_FIFO {priority}"
    if policy == getattr(os, "SCHED_RR", -1):
        return f"SCHED_RR {priority}"
    return "SCHED_OTHER" if policy == getattr(os, "SCHED_OTHER", 0) else f"policy {policy}"


def _rlimit_text(limit: int) -> str:
    return "unlimited" if limit == resource.RLIM_INFINITY else str(limit)


def fifo_refusal_hint(priority: int) -> str:
    """Why SCHED_FIFO at ``priority`` may be refused here, and the ways to permit it."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return (
        f"RLIMIT_RTPRIO is {_rlimit_text(soft)}; permit it with LimitRTPRIO={priority} or more in the systemd unit, "
        f"`ulimit -r {priority}` (limits.conf rtprio), CAP_SYS_NICE or root (a container or a cgroup without "
        "real-time runtime refuses it even to root)"
    )


def _status_field(name: str) -> str | None:
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith(name + ":"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        return None
    return None


def memory_lock_permitted() -> tuple[bool, str]:
    """Whether ``mlockall`` of everything, now and later, can be done safely here, and why not."""
    if platform.system() != "Linux" or platform.machine().lower() not in _GENERIC_MMAN_MACHINES:
        return False, f"not supported on {platform.system()} {platform.machine()}"
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft == resource.RLIM_INFINITY:
        return True, "RLIMIT_MEMLOCK unlimited"
    caps = _status_field("CapEff")
    if caps is not None and int(caps, 16) >> _CAP_IPC_LOCK & 1:
        return True, "CAP_IPC_LOCK"
    return False, (
        f"RLIMIT_MEMLOCK is {_rlimit_text(soft)} bytes without CAP_IPC_LOCK (allocations beyond it would fail "
        "in flight); permit it with LimitMEMLOCK=infinity in the systemd unit or `ulimit -l unlimited`"
    )


def _lock_memory(state: RealtimeThread) -> None:
    permitted, why = memory_lock_permitted()
    if not permitted:
        state.notes.append((LEVEL_INFO, f"memory not locked: {why}"))
        return
    locked = _status_field("VmLck")
    if locked is not None and locked.split()[0] != "0":
        state.notes.append((LEVEL_INFO, f"memory not locked by the loop: the process already holds {locked} locked"))
        return
    libc = _libc()
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) != 0:
        errno = ctypes.get_errno()
        state.notes.append((LEVEL_INFO, f"memory not locked: mlockall: {os.strerror(errno)}"))
        return
    state.memory_locked = True

    def unlock() -> None:
        libc.munlockall()

    state._undo.append(unlock)


def _take_fifo(request: RealtimeRequest, state: RealtimeThread) -> None:
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    if policy == os.SCHED_FIFO and priority >= request.sched_priority:
        state.policy = _policy_name(policy, priority)
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.sched_priority))
    except OSError as exc:
        text = (
            f"SCHED_FIFO {request.sched_priority} not permitted ({exc.strerror}): the loop runs "
            f"{_policy_name(policy, priority)}, where a wake-up can wait for another task's time slice "
            f"(ms late under load); {fifo_refusal_hint(request.sched_priority)}; sched_policy = \"other\" "
            "silences this"
        )
        if request.sched_policy == "fifo":
            raise AutopilotError(f"sched_policy = \"fifo\": {text}") from exc
        state.notes.append((LEVEL_WARNING, text))
        return
    state.policy = _policy_name(os.SCHED_FIFO, request.sched_priority)

    def back() -> None:
        os.sched_setscheduler(0, policy, os.sched_param(priority))

    state._undo.append(back)


def _hold_cpu_dma_latency(latency_us: int, state: RealtimeThread) -> None:
    try:
        fd = os.open(_CPU_DMA_LATENCY, os.O_WRONLY)
    except OSError as exc:
        state.notes.append((LEVEL_WARNING, f"cpu_dma_latency_us {latency_us} not applied: {_CPU_DMA_LATENCY}: {exc.strerror}"))
        return
    try:
        os.write(fd, struct.pack("i", latency_us))
    except OSError as exc:
        os.close(fd)
        state.notes.append((LEVEL_WARNING, f"cpu_dma_latency_us {latency_us} not applied: {exc.strerror}"))
        return
    state.cpu_dma_latency_us = latency_us
    state._undo.append(lambda: os.close(fd))  # the kernel drops the request with the descriptor


def kernel_preemption() -> tuple[str, str]:
    """The kernel's preemption model (``none``, ``voluntary``, ``full``, ``lazy``, ``rt`` or ``unknown``) and how it was found.

    Under ``none`` and ``voluntary`` a waking SCHED_FIFO thread still waits
    for the kernel work another task is doing (a system call, a page fault,
    freeing memory) to reach a scheduling point: milliseconds under load.
    Read, in order, from ``/sys/kernel/realtime`` (PREEMPT_RT),
    ``/sys/kernel/debug/sched/preempt`` (root, debugfs), the ``preempt=``
    boot parameter, the kernel version string, and the build default in
    ``/proc/config.gz``.
    """
    try:
        if Path("/sys/kernel/realtime").read_text(encoding="ascii").strip() == "1":
            return "rt", "PREEMPT_RT kernel (/sys/kernel/realtime)"
    except OSError:
        pass
    try:
        modes = Path("/sys/kernel/debug/sched/preempt").read_text(encoding="ascii").split()
        current = next(m.strip("()") for m in modes if m.startswith("("))
        return current, "/sys/kernel/debug/sched/preempt"
    except (OSError, StopIteration):
        pass
    try:
        for word in Path("/proc/cmdline").read_text(encoding="ascii").split():
            if word.startswith("preempt="):
                return word.partition("=")[2], "boot parameter " + word
    except OSError:
        pass
    version = platform.version()
    if "PREEMPT_RT" in version:
        return "rt", "kernel version " + version
    if "PREEMPT_DYNAMIC" not in version:
        return ("full", "kernel version " + version) if "PREEMPT" in version else ("unknown", "kernel version " + version)
    try:
        with gzip.open("/proc/config.gz", "rt", encoding="ascii") as config:
            for line in config:
                for mode, option in (("none", "CONFIG_PREEMPT_NONE=y"), ("voluntary", "CONFIG_PREEMPT_VOLUNTARY=y"),
                                     ("lazy", "CONFIG_PREEMPT_LAZY=y"), ("full", "CONFIG_PREEMPT=y")):
                    if line.strip() == option:
                        return mode, f"default of this PREEMPT_DYNAMIC kernel ({option}, /proc/config.gz)"
    except OSError:
        pass
    return "unknown", "PREEMPT_DYNAMIC kernel, mode not readable (mount debugfs to see it)"


def preemption_note() -> tuple[int, str]:
    """``(level, text)``: the kernel's preemption model, a warning when wake-ups may wait for kernel work."""
    mode, source = kernel_preemption()
    if mode in ("none", "voluntary"):
        return LEVEL_WARNING, (
            f"kernel preemption {mode} ({source}): even a SCHED_FIFO wake-up waits for kernel work of other "
            "tasks to reach a scheduling point (ms under load); boot with preempt=full or use a PREEMPT_RT kernel"
        )
    return LEVEL_INFO, f"kernel preemption {mode} ({source})"


def _set_cpus(cpus: tuple[int, ...], state: RealtimeThread) -> None:
    allowed = os.sched_getaffinity(0)
    if not set(cpus) <= allowed:
        raise AutopilotError(f"cpu_affinity: got {list(cpus)}, allowed: CPUs this process may use, {sorted(allowed)}")
    os.sched_setaffinity(0, cpus)
    state.cpus = tuple(sorted(cpus))
    state._undo.append(lambda: os.sched_setaffinity(0, allowed))


def enter_realtime(request: RealtimeRequest) -> RealtimeThread:
    """Apply ``request`` to the calling thread; undo with :meth:`RealtimeThread.restore`.

    Raises :class:`~autopilot.errors.AutopilotError` (after undoing what was
    done) when ``sched_policy`` is ``fifo`` and SCHED_FIFO is refused, or
    when ``cpus`` names a CPU this process may not use. Anything else that
    is not permitted is skipped and said in :meth:`RealtimeThread.messages`.
    On a platform without these calls (not Linux) nothing is changed.
    """
    if not hasattr(os, "sched_setscheduler"):
        if request.sched_policy == "fifo":
            raise AutopilotError("sched_policy = \"fifo\": this platform has no sched_setscheduler")
        return RealtimeThread("platform default", None, False, None, [(LEVEL_INFO, "no real-time settings on this platform")])
    state = RealtimeThread(_policy_name(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority), None, False, None)
    state.kernel_preemption = kernel_preemption()[0]
    try:
        if request.timer_slack_ns is not None and platform.system() == "Linux":
            previous = get_timer_slack_ns()
            set_timer_slack_ns(request.timer_slack_ns)
            state.timer_slack_ns = request.timer_slack_ns
            if previous is not None and previous > 0:
                state._undo.append(lambda: set_timer_slack_ns(previous))
        if request.cpus is not None:
            _set_cpus(request.cpus, state)
        if request.lock_memory:
            _lock_memory(state)
        if request.cpu_dma_latency_us is not None:
            _hold_cpu_dma_latency(request.cpu_dma_latency_us, state)
        if request.sched_policy != "other":
            _take_fifo(request, state)
    except BaseException:
        state.restore()
        raise
    return state


def probe_realtime(request: RealtimeRequest) -> RealtimeThread:
    """What :func:`enter_realtime` would do here, found by doing it and undoing it at once."""
    state = enter_realtime(request)
    state.restore()
    return state


def realtime_request(config: Any) -> RealtimeRequest:
    """The :class:`RealtimeRequest` of a ``FlyConfig``."""
    return RealtimeRequest(
        config.timing.sched_policy, config.timing.sched_priority, config.timing.lock_memory, config.timing.cpu_affinity,
        cpu_dma_latency_us=config.timing.cpu_dma_latency_us,
    )


def loop_deadlines(config: Any, clock: Callable[[], int] = time.monotonic_ns) -> DeadlineClock:
    """The :class:`DeadlineClock` of a ``FlyConfig``: its period, ``spin_us``, and the learned margin if asked.

    The learned margin is at most ``spin_max_us`` and a fifth of the period
    (:data:`SPIN_MAX_PERIOD_SHARE`), at least 50 µs (or that cap if lower).
    """
    spin_ns = round(config.timing.spin_us * 1000)
    margin = None
    if config.timing.spin_adaptive:
        max_ns = min(round(config.timing.spin_max_us * 1000), round(SPIN_MAX_PERIOD_SHARE * config.timing.period_ns))
        margin = SpinMargin(initial_ns=spin_ns, max_ns=max_ns, min_ns=min(50_000, max_ns))
    return DeadlineClock(config.timing.period_ns, spin_ns=spin_ns, margin=margin, clock=clock)
