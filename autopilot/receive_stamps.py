"""The kernel's receive timestamp of a UDP datagram, as an age: how long before the read it arrived.

A user-space stamp taken when the loop reads a datagram is late by however
long the datagram waited in the socket: the loop's wake-up from ``select``
(0.1-0.3 ms on a virtual machine), or the rest of a spin or a tick that was
running when it came. The telemetry-to-command latency and the alignment of
the tick grid to the telemetry (:class:`autopilot.timing.PhaseAligner`)
both need the arrival itself. Linux stamps every datagram as the kernel
receives it when the socket has ``SO_TIMESTAMPNS`` on, and hands the stamp
(``CLOCK_REALTIME``) with the data to ``recvmsg``.

:func:`receive` returns the datagram with its *age* in nanoseconds, the
wall clock just after the read minus the kernel's stamp, so a caller turns
it into an arrival on any monotonic clock as ``now - age`` (a wall-clock
step between the two readings gives one wrong age; ages outside
``[0, MAX_AGE_NS]`` are reported as 0, unknown). Python's :mod:`socket` does
not name the option; its value (35) is the one in ``asm-generic`` that x86,
ARM, arm64 and RISC-V Linux use. Elsewhere :func:`enable` returns ``False``
and the caller stamps at the read.
"""

from __future__ import annotations

import platform
import socket
import struct
import sys
import time

#: ``SO_TIMESTAMPNS`` (== ``SCM_TIMESTAMPNS``) in Linux's asm-generic socket.h.
SO_TIMESTAMPNS = 35
_GENERIC_MACHINES = ("x86_64", "i686", "i386", "aarch64", "arm64", "armv7l", "armv6l", "riscv64")
#: Room for one ancillary timespec (two 64-bit fields plus the cmsg header).
ANCILLARY_BYTES = socket.CMSG_SPACE(16) if hasattr(socket, "CMSG_SPACE") else 64
#: Ages beyond this are not believed (a wall-clock step), reported as 0.
MAX_AGE_NS = 10_000_000_000
_TIMESPEC64 = struct.Struct("@qq")
_TIMESPEC32 = struct.Struct("@ii")


def enable(sock: socket.socket) -> bool:
    """Turn the kernel's receive stamps on for ``sock``; ``False`` where that is not available."""
    if not sys.platform.startswith("linux") or platform.machine() not in _GENERIC_MACHINES:
        return False
    if sock.type != socket.SOCK_DGRAM:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive(sock: socket.socket, nbytes: int) -> tuple[bytes, object, int]:
    """One ``recvmsg``: ``(data, sender address, age_ns)``; ``age_ns`` is 0 when the stamp is missing.

    Raises what ``recvmsg`` raises (``BlockingIOError`` when nothing is waiting).
    """
    data, ancillary, _flags, address = sock.recvmsg(nbytes, ANCILLARY_BYTES)
    now_ns = time.time_ns()
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            layout = _TIMESPEC64 if len(payload) >= _TIMESPEC64.size else _TIMESPEC32
            seconds, nanoseconds = layout.unpack_from(payload)
            age_ns = now_ns - (seconds * 1_000_000_000 + nanoseconds)
            return data, address, age_ns if 0 <= age_ns <= MAX_AGE_NS else 0
    return data, address, 0
