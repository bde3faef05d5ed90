"""Absolute deadlines on a fixed grid, and the sleep-then-spin wait for each.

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
input is in; aligned to the telemetry (:class:`~autopilot.timing.phase.PhaseAligner`)
it starts where the arrivals are expected (``window_ns``). With no spin
(``spin_ns = quiet_ns = 0``, the low-CPU mode) the caller's ``sleep`` runs
up to the deadline itself.

A tick that ends after the next deadline is an overrun: the missed deadlines
are skipped (counted in ``overruns``), never run late in a burst.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from autopilot.timing.spin import SpinMargin

#: The learned spin margin never exceeds this share of the period (:func:`loop_deadlines`).
SPIN_MAX_PERIOD_SHARE = 0.2
#: The ``timing.mode`` that never spins (:class:`autopilot.config.TimingMode`).
LOW_CPU = "low-cpu"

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
        "_clock",
        "index",
        "margin",
        "overruns",
        "period_ns",
        "poll_stop_ns",
        "quiet_ns",
        "spin_ns",
        "start_ns",
        "window_ns",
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
    ) -> int:
        """Wait for the current deadline; return the wake-up instant.

        ``sleep(seconds)`` is called while more than ``quiet_ns + spin_ns``
        (plus ``window_ns``) remain (it may return early, e.g. when a packet
        arrives); then ``time.sleep`` to that spin start (its overshoot is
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


def loop_deadlines(config: Any, clock: Callable[[], int] = time.monotonic_ns) -> DeadlineClock:
    """The :class:`DeadlineClock` of a ``FlyConfig``: its period, ``spin_us``, and the learned margin if asked.

    The learned margin is at most ``spin_max_us`` and a fifth of the period
    (:data:`SPIN_MAX_PERIOD_SHARE`), at least 50 µs (or that cap if lower).
    In the ``low-cpu`` mode there is no spin and no quiet stretch: the
    caller's ``sleep`` (``select`` on the link) runs up to the deadline.
    """
    if config.timing.mode == LOW_CPU:
        return DeadlineClock(config.timing.period_ns, spin_ns=0, quiet_ns=0, clock=clock)
    spin_ns = round(config.timing.spin_us * 1000)
    margin = None
    if config.timing.spin_adaptive:
        max_ns = min(round(config.timing.spin_max_us * 1000), round(SPIN_MAX_PERIOD_SHARE * config.timing.period_ns))
        margin = SpinMargin(initial_ns=spin_ns, max_ns=max_ns, min_ns=min(50_000, max_ns))
    return DeadlineClock(config.timing.period_ns, spin_ns=spin_ns, margin=margin, clock=clock)
