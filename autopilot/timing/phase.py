"""The deadline grid's phase against the telemetry's arrivals: :class:`PhaseAligner`.

Pure arithmetic on the instants it is told (each tick's deadline and the
arrival of the measurement it used); the loop applies the delay it returns.
"""

from __future__ import annotations

import math
from typing import Any

from autopilot.errors import AutopilotError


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

    __slots__ = (
        "_last_arrival",
        "_misses",
        "_phases",
        "_ticks",
        "aligned_at_tick",
        "alignments",
        "delay_ns",
        "guard_ns",
        "period_ns",
        "quantile",
        "realign_after",
        "realigning",
        "reason",
        "samples",
        "scatter_ns",
        "settle_ticks",
        "window_ns",
    )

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
        if offset > 0 or offset < -(self.window_ns + self.guard_ns):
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
