"""Python's garbage collector, run between ticks instead of inside them.

CPython collects its youngest generation whenever enough container objects
have been allocated, wherever that happens: inside the read of a measurement,
or between it and the command. Measured here in a 100 Hz flight, those
collections took 30 µs at the median, the middle generation's 1-2 ms.
While flying, :class:`SlackCollector` turns the automatic collection off,
freezes the objects of the setup (``gc.freeze``: they are never traversed
again), and the loops call :meth:`SlackCollector.collect` once per tick,
after the tick's work and before its wait, which collects what CPython's own
thresholds say is due at that point. The same generations are collected,
only at a time the loop has to spare; garbage cycles left from the setup
are collected after the flight, once unfrozen.
"""

from __future__ import annotations

import gc
import time
from types import TracebackType


class SlackCollector:
    """Automatic collection off for a flight; :meth:`collect` at the loop's slack point (module docstring).

    ``collections`` counts the collections per generation, ``longest_ns`` is
    the longest one. On exit the frozen objects are unfrozen and automatic
    collection is as it was.
    """

    __slots__ = ("_active", "_was_enabled", "collections", "longest_ns")

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        self.longest_ns = 0
        self._was_enabled = False
        self._active = False

    def __enter__(self) -> SlackCollector:
        self._was_enabled = gc.isenabled()
        gc.disable()
        gc.freeze()  # without a collection first: that could take 0.1 s in a big process; cycles of the setup wait
        self._active = True
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()

    def collect(self) -> int | None:
        """Collect the oldest generation whose count has reached its threshold; which one (``None``: none due)."""
        if not self._active:
            return None
        counts, thresholds = gc.get_count(), gc.get_threshold()
        if not thresholds[0] or counts[0] < thresholds[0]:  # as in CPython, young allocations drive every collection
            return None
        generation = max(g for g in range(3) if counts[g] >= thresholds[g])
        start = time.monotonic_ns()
        gc.collect(generation)
        self.longest_ns = max(self.longest_ns, time.monotonic_ns() - start)
        self.collections[generation] += 1
        return generation

    def describe(self) -> str:
        """One line for the run's events."""
        young, middle, old = self.collections
        return (
            f"garbage collection between ticks: {young} young, {middle} middle, {old} full collections, "
            f"longest {self.longest_ns / 1e3:.0f} µs"
        )
