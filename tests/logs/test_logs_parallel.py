"""Decoding in forked workers (``Run.arrays_many(workers=...)``) gives what one process gives, errors included.

The forked path runs only while this process has no other Python thread
(``logs.workers.can_fork``). A test of it that finds another thread alive
(left by an earlier test of the session) runs itself again alone, in a fresh
pytest process, and passes only if it passes there
(:func:`in_a_process_without_threads`): it never skips for that reason.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import logs.workers as forking
from logs import channels
from logs.errors import LogFormatError
from logs.reader import open_run

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "tests" / "data" / "sample_run.mcap"
#: Set in the fresh process a test re-runs itself in (it must not re-run itself again there).
_ISOLATED = "LOGS_TEST_FORK_ISOLATED"


def in_a_process_without_threads(test: Callable[..., None]) -> Callable[..., None]:
    """Run ``test`` here when ``os.fork`` is safe here, else alone in a fresh pytest process, where it is."""

    @functools.wraps(test)
    def run(*args: Any, **kwargs: Any) -> None:
        if sys.platform != "linux":
            pytest.skip("the forked workers run on Linux only")
        if forking.can_fork():
            test(*args, **kwargs)
            return
        if os.environ.get(_ISOLATED):
            pytest.fail(f"a fresh process has other Python threads too: {threading.enumerate()}")
        node_id = os.environ["PYTEST_CURRENT_TEST"].rsplit(" ", 1)[0]
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", node_id],
            cwd=ROOT, env={**os.environ, _ISOLATED: "1"}, capture_output=True, text=True, timeout=300,
        )
        assert done.returncode == 0 and "1 passed" in done.stdout, done.stdout + done.stderr

    return run


@pytest.fixture
def forks(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int]]:
    """The ranges handed to forked children (the test needs the forked path, not the sequential fallback)."""
    ranges: list[tuple[int, int]] = []
    original = forking._fork_worker

    def counting(work, lo, hi):
        ranges.append((lo, hi))
        pid, fd = original(work, lo, hi)
        PIDS.append(pid)
        return pid, fd

    monkeypatch.setattr(forking, "_fork_worker", counting)
    PIDS.clear()
    return ranges


PIDS: list[int] = []  # the children forked in the current test


def _assert_all_reaped() -> None:
    for pid in PIDS:
        with pytest.raises(ChildProcessError):  # already waited for: no zombie, nothing left running
            os.waitpid(pid, os.WNOHANG)


def _assert_same(a: dict[str, dict[str, np.ndarray]], b: dict[str, dict[str, np.ndarray]]) -> None:
    assert a.keys() == b.keys()
    for topic in a:
        assert a[topic].keys() == b[topic].keys(), topic
        for column in a[topic]:
            x, y = a[topic][column], b[topic][column]
            assert x.dtype == y.dtype and x.shape == y.shape, (topic, column)
            if x.dtype == object:
                assert x.tolist() == y.tolist(), (topic, column)
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"{topic} {column}")


@pytest.mark.parametrize("workers", [2, 3, 5])
@in_a_process_without_threads
def test_forked_workers_give_the_same_arrays(forks: list[tuple[int, int]], workers: int) -> None:
    run = open_run(SAMPLE)
    alone = run.arrays_many(run.topics, workers=1)
    assert not forks
    together = run.arrays_many(run.topics, workers=workers)
    assert len(forks) == workers - 1 and forks[-1][1] == len(run._scan.chunks)
    _assert_same(alone, together)
    _assert_all_reaped()
    assert len(together[channels.SETPOINT.topic]["tick"]) == run.counts[channels.SETPOINT.topic]


@in_a_process_without_threads
def test_small_runs_stay_in_one_process(forks: list[tuple[int, int]]) -> None:
    run = open_run(SAMPLE)
    assert run.message_count < forking.PARALLEL_MIN_MESSAGES
    run.arrays_many(run.topics)
    assert not forks


@in_a_process_without_threads
def test_a_damaged_chunk_in_a_childs_share_raises_the_same_error(tmp_path: Path, forks: list[tuple[int, int]]) -> None:
    run = open_run(SAMPLE)
    last = run._scan.chunks[-1]
    data = bytearray(SAMPLE.read_bytes())
    data[last.body_offset + last.body_size // 2] ^= 0xFF  # inside the last chunk's zstd stream: a child's share
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    damaged = open_run(bad)
    with pytest.raises(LogFormatError) as alone:
        damaged.arrays_many(damaged.topics, workers=1)
    with pytest.raises(LogFormatError) as together:
        damaged.arrays_many(damaged.topics, workers=2)
    assert forks and str(together.value) == str(alone.value)
    assert f"chunk at byte {last.offset}" in str(alone.value)


@in_a_process_without_threads
def test_a_damaged_chunk_in_this_processs_share_stops_the_children(tmp_path: Path, forks: list[tuple[int, int]]) -> None:
    run = open_run(SAMPLE)
    first = run._scan.chunks[0]
    data = bytearray(SAMPLE.read_bytes())
    data[first.body_offset + first.body_size // 2] ^= 0xFF
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    damaged = open_run(bad)
    with pytest.raises(LogFormatError, match=f"chunk at byte {first.offset}"):
        damaged.arrays_many(damaged.topics, workers=3)
    assert len(forks) == 2
    _assert_all_reaped()


def test_split_evenly_covers_every_chunk_once() -> None:
    for n in (0, 1, 2, 7, 3600):
        for parts in (1, 2, 3, 4):
            ranges = forking.split_evenly(n, parts)
            covered = [k for lo, hi in ranges for k in range(lo, hi)]
            assert covered == list(range(n)), (n, parts, ranges)
            if n == 0:
                assert ranges == [(0, 0)], ranges  # one empty share: nothing to decode, nothing forked
            else:
                assert len(ranges) == min(parts, n) and all(hi > lo for lo, hi in ranges), (n, parts, ranges)


@in_a_process_without_threads
def test_verify_in_workers_reports_the_first_damaged_chunk(tmp_path: Path, forks: list[tuple[int, int]]) -> None:
    run = open_run(SAMPLE)
    assert run.verify(workers=3) == run.verify(workers=1) == len(run._scan.chunks)
    data = bytearray(SAMPLE.read_bytes())
    for chunk in (run._scan.chunks[-1], run._scan.chunks[6]):  # in the second and third shares: the earlier is reported
        data[chunk.body_offset + chunk.body_size // 2] ^= 0xFF
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    damaged = open_run(bad)
    with pytest.raises(LogFormatError) as alone:
        damaged.verify(workers=1)
    forks.clear()
    with pytest.raises(LogFormatError) as together:
        damaged.verify(workers=3)
    assert len(forks) == 2 and str(together.value) == str(alone.value)
    assert f"chunk at byte {run._scan.chunks[6].offset}" in str(alone.value)
