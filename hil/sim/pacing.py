"""Real time: when to wake before a telemetry instant, and how late frames went out.

The real-time loop builds a telemetry frame ahead of its instant and then
polls its socket until the instant comes, so what the peer sees is the
instant itself, not the instant plus a wake-up and the physics and encoding
done after it (together 0.3-0.6 ms, scattered, on a virtual machine).

:class:`SendLead` is how far ahead it wakes. It starts at the configured
maximum and then follows what was needed: the time from the planned wake to
the frame being ready (the wake-up's lateness plus the work), its 99.5th
percentile over the last :data:`WINDOW` frames plus :data:`GUARD_S`, within
``[MIN_LEAD_S, maximum]``. A lead too short shows as frames sent late.

:class:`SendTiming` keeps the send lateness (sent minus due) of the last
:data:`WINDOW` frames for :meth:`hil.sim.simulator.Simulator.stats`.
"""

from __future__ import annotations

from collections import deque
from typing import Any

#: Frames remembered for the lead and the lateness figures.
WINDOW = 1024
#: The lead is recomputed every this many frames.
UPDATE_EVERY = 128
#: The quantile of the needed leads the lead covers.
QUANTILE = 0.995
#: Margin above that quantile.
GUARD_S = 100e-6
#: The shortest lead (a wake-up alone takes about this long on a virtual machine).
MIN_LEAD_S = 200e-6
#: A frame sent more than this after its instant counts as late.
LATE_S = 50e-6


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class SendLead:
    """How many seconds before a telemetry instant to wake (see the module docstring)."""

    __slots__ = ("_count", "_needed", "lead_s", "maximum_s")

    def __init__(self, maximum_s: float) -> None:
        self.maximum_s = maximum_s
        self.lead_s = maximum_s
        self._needed: deque[float] = deque(maxlen=WINDOW)
        self._count = 0

    def observe(self, needed_s: float) -> None:
        """One frame: seconds from its planned wake (instant minus lead) to the frame being ready."""
        self._needed.append(needed_s)
        self._count += 1
        if self._count % UPDATE_EVERY == 0 and len(self._needed) >= UPDATE_EVERY:
            wanted = _quantile(list(self._needed), QUANTILE) + GUARD_S
            self.lead_s = min(self.maximum_s, max(MIN_LEAD_S, min(wanted, self.maximum_s)))


class SendTiming:
    """Lateness of the real-time telemetry frames: sent minus due, in seconds."""

    __slots__ = ("_lateness", "late", "sent")

    def __init__(self) -> None:
        self._lateness: deque[float] = deque(maxlen=WINDOW)
        self.sent = 0
        self.late = 0

    def observe(self, lateness_s: float) -> None:
        self._lateness.append(lateness_s)
        self.sent += 1
        if lateness_s > LATE_S:
            self.late += 1

    def report(self, lead: SendLead | None) -> dict[str, Any]:
        """Counts, the lead, and p50/p99/max lateness in µs over the last :data:`WINDOW` frames."""
        out: dict[str, Any] = {
            "frames": self.sent,
            "late_frames": self.late,
            "lead_us": None if lead is None else round(lead.lead_s * 1e6, 1),
        }
        values = list(self._lateness)
        for name, q in (("p50", 0.5), ("p99", 0.99)):
            out[f"lateness_{name}_us"] = round(_quantile(values, q) * 1e6, 1) if values else None
        out["lateness_max_us"] = round(max(values) * 1e6, 1) if values else None
        return out
