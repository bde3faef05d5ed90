"""Work split over forked processes: ``[work(lo, hi) for lo, hi in ranges]``, the same result as one pass.

``logs/reader.py`` decodes a long run's chunks in contiguous shares, one per
worker (:func:`default_workers`, :func:`split_evenly`), and
:func:`in_forked_workers` computes all shares but the first in forked child
processes whose results come back pickled through pipes, in range order. A
child that fails sends nothing and its share is computed again here, so an
error is raised exactly as a sequential pass raises it. It forks only on
Linux and only while this process runs no other Python thread
(:func:`can_fork`); otherwise it is that sequential pass.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import pickle
import signal
import struct
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

#: Most processes ``Run.arrays_many`` decodes with by default.
MAX_WORKERS = 4
#: Fewer wanted messages than this are decoded in this process alone (a fork costs a few ms).
PARALLEL_MIN_MESSAGES = 20_000

_T = TypeVar("_T")


def default_workers(messages: int) -> int:
    """Processes to decode ``messages`` wanted messages with: one per CPU usable here, at most ``MAX_WORKERS``.

    One alone below ``PARALLEL_MIN_MESSAGES``.
    """
    if messages < PARALLEL_MIN_MESSAGES:
        return 1
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, MAX_WORKERS))


def split_evenly(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ``(lo, hi)`` ranges covering ``range(n)`` (fewer when ``n`` is small)."""
    parts = max(1, min(parts, n))
    bounds = [round(k * n / parts) for k in range(parts + 1)]
    return [(lo, hi) for lo, hi in itertools.pairwise(bounds)]


def can_fork() -> bool:
    """``os.fork`` is safe here: Linux, and no other Python thread (its held locks would stay held in a child)."""
    return sys.platform == "linux" and threading.active_count() == 1


def in_forked_workers(work: Callable[[int, int], _T], ranges: list[tuple[int, int]]) -> list[_T]:
    """``[work(lo, hi) for lo, hi in ranges]``, all ranges but the first computed in forked child processes.

    Each child runs ``work`` on its range and sends the result back pickled
    through a pipe while this process works on the first range; results are
    returned in range order. A child that fails (an exception, a signal, a
    result that does not arrive whole) sends nothing and its range is
    computed again here, so an error is raised here, in range order, exactly
    as a sequential pass raises it. Without ``can_fork`` it is that
    sequential pass.
    """
    if len(ranges) < 2 or not can_fork():
        return [work(lo, hi) for lo, hi in ranges]
    children: dict[int, tuple[int, int]] = {}  # range index -> (pid, read end of its pipe), until reaped
    try:
        for n, (lo, hi) in enumerate(ranges[1:], start=1):
            try:
                children[n] = _fork_worker(work, lo, hi)
            except OSError:  # no more processes: the ranges left are computed here
                break
        results = [work(*ranges[0])]
        for n, (lo, hi) in enumerate(ranges[1:], start=1):
            ok, value = _child_result(*children.pop(n)) if n in children else (False, None)
            results.append(value if ok else work(lo, hi))
        return results
    finally:
        for pid, fd in children.values():  # left by an exception (an interrupt): stop and reap them
            with contextlib.suppress(OSError):
                os.close(fd)
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)


_F_SETPIPE_SZ = 1031  # Linux fcntl: a pipe's capacity (default 64 KiB)
_PIPE_BYTES = 1 << 20
_SIZES = struct.Struct("<QQ")  # pickle stream bytes, number of out-of-band buffers


def _fork_worker(work: Callable[[int, int], Any], lo: int, hi: int) -> tuple[int, int]:
    """Fork a child that sends ``work(lo, hi)`` back; return its pid and the read end of its pipe.

    The result goes as a protocol-5 pickle with out-of-band buffers (the
    numpy arrays' memory is written to the pipe as it is, not copied into
    the pickle first): sizes, pickle stream, then each buffer.
    """
    import fcntl  # POSIX only, as fork is

    read_fd, write_fd = os.pipe()
    with contextlib.suppress(OSError):
        fcntl.fcntl(write_fd, _F_SETPIPE_SZ, _PIPE_BYTES)
    pid = os.fork()
    if pid == 0:  # the child: compute, send, leave without running the parent's exit handlers
        status = 1
        try:
            os.close(read_fd)
            buffers: list[pickle.PickleBuffer] = []
            stream = pickle.dumps(work(lo, hi), protocol=5, buffer_callback=buffers.append)
            raws = [b.raw() for b in buffers]
            with os.fdopen(write_fd, "wb", buffering=0) as out:
                sizes = struct.pack(f"<{len(raws)}Q", *(r.nbytes for r in raws))
                for part in (_SIZES.pack(len(stream), len(raws)), sizes, stream, *raws):
                    view = memoryview(part)
                    while len(view):
                        view = view[out.write(view) :]
            status = 0
        except BaseException:  # noqa: BLE001 - the parent recomputes the range and raises the error itself
            pass
        finally:
            os._exit(status)
    os.close(write_fd)
    return pid, read_fd


def _read_exact(pipe: io.FileIO, size: int) -> bytearray | None:
    """``size`` bytes from ``pipe``, ``None`` if it ends first."""
    data = bytearray(size)
    view = memoryview(data)
    while len(view):
        got = pipe.readinto(view)
        if not got:
            return None
        view = view[got:]
    return data


def _child_result(pid: int, fd: int) -> tuple[bool, Any]:
    """``(True, result)`` of a child that finished, else ``(False, None)``; reaps it and closes ``fd``."""
    try:
        with os.fdopen(fd, "rb", buffering=0) as pipe:
            value = _receive(pipe)
    except BaseException:  # an interrupt while waiting: stop the child, reap it, go on with the interrupt
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    _, status = os.waitpid(pid, 0)
    return (True, value[0]) if status == 0 and value is not None else (False, None)


def _receive(pipe: io.FileIO) -> tuple[Any] | None:
    """What ``_fork_worker``'s child sent, as a 1-tuple; ``None`` if it did not arrive whole."""
    head = _read_exact(pipe, _SIZES.size)
    if head is None:
        return None
    stream_size, count = _SIZES.unpack(head)
    sizes = _read_exact(pipe, 8 * count)
    stream = _read_exact(pipe, stream_size) if sizes is not None else None
    if stream is None:
        return None
    buffers = [_read_exact(pipe, size) for size in struct.unpack(f"<{count}Q", sizes)]
    if any(b is None for b in buffers):
        return None
    try:
        return (pickle.loads(stream, buffers=buffers),)
    except Exception:  # noqa: BLE001 - a damaged payload: recompute
        return None

