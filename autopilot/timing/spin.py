"""The spin margin before a deadline, learned from how late the sleep before it wakes.

How late a ``time.sleep`` wakes depends on the machine (timer slack, idle
states, a hypervisor, other tasks): :class:`SpinMargin` spins for a high
quantile of the overshoots seen, within a share of the period. Pure
arithmetic on the overshoots it is told; no clock, no system call.
"""

from __future__ import annotations

from autopilot.errors import AutopilotError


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
        "_counts",
        "_ring",
        "_since_update",
        "bin_ns",
        "guard_ns",
        "initial_ns",
        "max_ns",
        "min_ns",
        "quantile",
        "quantile_ns",
        "seen",
        "spin_ns",
        "update_every",
        "warmup",
        "window",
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
        for b, count in enumerate(self._counts):  # noqa: B007 - b, the bin reached, is read after the loop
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
