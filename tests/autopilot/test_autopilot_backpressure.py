"""Lockstep waits for a log writer that fell behind; it never waits for one that keeps up."""

from __future__ import annotations

from autopilot.lockstep_loop import let_the_recorder_catch_up
from autopilot.recording import FanoutRecorder, NullRecorder


class _Backlog(NullRecorder):
    """A recorder whose writer takes 100 records per poll of ``queued``."""

    __slots__ = ("left",)

    def __init__(self, left: int) -> None:
        self.left = left

    @property
    def queued(self) -> int:
        self.left = max(0, self.left - 100)
        return self.left


def test_a_backlog_above_the_high_water_mark_is_waited_down_to_half() -> None:
    recorder = _Backlog(10_000)
    naps: list[float] = []
    let_the_recorder_catch_up(recorder, high_water=4096, sleep=naps.append)
    assert naps and recorder.left <= 2048


def test_a_recorder_that_keeps_up_or_reports_nothing_is_not_waited_for() -> None:
    naps: list[float] = []
    assert let_the_recorder_catch_up(_Backlog(3000), high_water=4096, sleep=naps.append) == 0.0
    assert let_the_recorder_catch_up(NullRecorder(), high_water=0, sleep=naps.append) == 0.0
    assert naps == []


def test_the_wait_is_bounded_when_the_writer_is_stuck() -> None:
    class Stuck(NullRecorder):
        __slots__ = ()
        queued = 10_000

    waited = let_the_recorder_catch_up(Stuck(), high_water=4096, max_wait_s=0.05, sleep=lambda _s: None)
    assert 0.05 <= waited < 1.0


def test_fanout_reports_the_largest_backlog() -> None:
    assert FanoutRecorder(NullRecorder(), _Backlog(1000)).queued == 900
    assert FanoutRecorder(NullRecorder()).queued == 0
