"""Python's garbage collection between ticks (autopilot.collector)."""

from __future__ import annotations

import gc
import weakref

from autopilot.collector import SlackCollector


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref:
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_inside_nothing_is_collected_until_collect_and_then_the_due_generation_is() -> None:
    was = gc.isenabled()
    threshold = gc.get_threshold()
    gc.set_threshold(50, 10, 10)
    try:
        with SlackCollector() as collector:
            assert not gc.isenabled()
            ref = _cycle()
            alive = [[] for _ in range(200)]  # allocations past the young threshold: no automatic collection runs
            assert gc.get_count()[0] >= 50
            assert ref() is not None
            assert collector.collect() == 0
            assert ref() is None  # the cycle was young garbage
            assert collector.collect() is None  # nothing due right after a collection
            assert collector.collections == [1, 0, 0] and collector.longest_ns > 0
            for _ in range(10):  # ten young collections make the middle generation due
                alive.extend([] for _ in range(60))
                collector.collect()
            assert collector.collections[1] >= 1
            assert "young" in collector.describe() and "longest" in collector.describe()
        assert gc.isenabled() == was and gc.get_freeze_count() == 0
    finally:
        gc.set_threshold(*threshold)


def test_a_collector_that_was_disabled_stays_disabled_and_collect_outside_does_nothing() -> None:
    collector = SlackCollector()
    assert collector.collect() is None
    gc.disable()
    try:
        with collector:
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
