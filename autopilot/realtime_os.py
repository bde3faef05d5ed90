"""The loop thread's real-time settings on Linux, and what the kernel permits.

:func:`enter_realtime` (undone by :meth:`RealtimeThread.restore`) applies a 1
ns timer slack (``PR_SET_TIMERSLACK``; Linux otherwise lets a sleep end up to
50 µs late to batch wake-ups), the ``SCHED_FIFO`` policy when permitted (a
waking FIFO thread preempts every normal task at once; a normal one may wait
for the running task's time slice), memory locked when permitted
(``mlockall``, no page of the process paged out under memory pressure), an
optional CPU affinity, and on request a bound on the CPUs' idle wake-up
latency (``/dev/cpu_dma_latency``). Only the calling thread's policy, slack
and affinity change; other threads (a log writer) keep theirs.
:func:`kernel_preemption` reads the kernel's preemption model (``/sys``,
``/proc/cmdline``, ``/proc/config.gz``). The deadline arithmetic is in
:mod:`autopilot.timing`.
"""

from __future__ import annotations

import ctypes
import gzip
import os
import platform
import resource
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from autopilot.errors import AutopilotError


class SchedPolicy(StrEnum):
    """The loop thread's ``sched_policy``: ``auto`` takes SCHED_FIFO when permitted (a warning otherwise),
    ``fifo`` requires it, ``other`` never takes it."""

    AUTO = "auto"
    FIFO = "fifo"
    OTHER = "other"


SCHED_POLICIES = tuple(p.value for p in SchedPolicy)

#: Event levels of :meth:`RealtimeThread.messages` (those of ``logs.channels``).
LEVEL_INFO, LEVEL_WARNING = 2, 3

_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
#: ``mlockall`` flags of the architectures that use asm-generic/mman.h (x86, ARM, RISC-V).
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_GENERIC_MMAN_MACHINES = ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv6l", "armv7l", "armv8l", "riscv64")
_CAP_IPC_LOCK = 14
_CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
#: The largest ``cpu_dma_latency_us`` (10 s: no bound in practice).
CPU_DMA_LATENCY_MAX_US = 10_000_000


def split_cpus_for_simulator(allowed: set[int] | frozenset[int]) -> tuple[int, tuple[int, ...]] | None:
    """The CPU for a simulator on this machine and the loop's CPUs: the last allowed one, and the rest.

    ``None`` with fewer than two CPUs. A spinning SCHED_FIFO loop keeps its CPU; a simulator that shares it
    cannot send its next sample on time (see the README, "The simulator on the same machine").
    """
    cpus = sorted(allowed)
    if len(cpus) < 2:
        return None
    return cpus[-1], tuple(cpus[:-1])


@dataclass(frozen=True)
class RealtimeRequest:
    """What the real-time loop thread asks for (from the ``FlyConfig``).

    ``sched_policy``: ``auto`` (SCHED_FIFO at ``sched_priority`` when
    permitted, otherwise the normal policy and a warning), ``fifo`` (SCHED_FIFO
    or :class:`~autopilot.errors.AutopilotError`), ``other`` (never).
    ``lock_memory``: ``mlockall`` when permitted (CAP_IPC_LOCK or an
    unlimited RLIMIT_MEMLOCK: a finite limit would make later allocations
    fail). ``cpus``: the CPUs to run on (``None``: leave the affinity).
    ``timer_slack_ns``: the thread's timer slack (``None``: leave it).
    ``cpu_dma_latency_us``: while the loop runs, no CPU of the machine
    enters an idle state slower than this to wake from (``0``: none, idle
    CPUs poll), through ``/dev/cpu_dma_latency`` (root); ``None``: leave
    idle alone. Machine-wide and costly in power, hence never by default.
    """

    sched_policy: str = "auto"
    sched_priority: int = 50
    lock_memory: bool = True
    cpus: tuple[int, ...] | None = None
    timer_slack_ns: int | None = 1
    cpu_dma_latency_us: int | None = None

    def __post_init__(self) -> None:
        if self.sched_policy not in SCHED_POLICIES:
            raise AutopilotError(f"sched_policy: got {self.sched_policy!r}, allowed: {', '.join(SCHED_POLICIES)}")
        if not 1 <= self.sched_priority <= 99:
            raise AutopilotError(f"sched_priority: got {self.sched_priority!r}, allowed: 1 to 99")
        if self.cpus is not None and (not self.cpus or any(c < 0 for c in self.cpus)):
            raise AutopilotError(f"cpu_affinity: got {self.cpus!r}, allowed: a non-empty list of CPU numbers >= 0")
        if self.timer_slack_ns is not None and self.timer_slack_ns < 1:
            raise AutopilotError(f"timer slack: got {self.timer_slack_ns!r} ns, allowed: >= 1 ns")
        if self.cpu_dma_latency_us is not None and not 0 <= self.cpu_dma_latency_us <= CPU_DMA_LATENCY_MAX_US:
            raise AutopilotError(
                f"cpu_dma_latency_us: got {self.cpu_dma_latency_us!r}, allowed: 0 to {CPU_DMA_LATENCY_MAX_US}"
            )


@dataclass
class RealtimeThread:
    """What :func:`enter_realtime` changed on the calling thread, and how to undo it.

    ``policy`` is what the thread runs under (``"SCHED_FIFO 50"``,
    ``"SCHED_OTHER"``); ``notes`` say what was not applied and why;
    ``kernel_preemption`` is :func:`kernel_preemption`'s mode.
    """

    policy: str
    timer_slack_ns: int | None
    memory_locked: bool
    cpus: tuple[int, ...] | None
    notes: list[tuple[int, str]] = field(default_factory=list)
    cpu_dma_latency_us: int | None = None
    kernel_preemption: str = "unknown"
    _undo: list[Callable[[], None]] = field(default_factory=list, repr=False)

    def messages(self) -> list[tuple[int, str]]:
        """``(level, text)`` lines for the run's events: what applies, then each refusal."""
        slack = "default timer slack" if self.timer_slack_ns is None else f"timer slack {self.timer_slack_ns} ns"
        memory = "memory locked" if self.memory_locked else "memory not locked"
        cpus = "any CPU" if self.cpus is None else f"CPUs {list(self.cpus)}"
        idle = "" if self.cpu_dma_latency_us is None else f", CPU idle wake-up <= {self.cpu_dma_latency_us} µs"
        line = f"real-time loop thread: {self.policy}, {slack}, {memory}, {cpus}{idle}; kernel preemption {self.kernel_preemption}"
        return [(LEVEL_INFO, line)] + self.notes

    def restore(self) -> None:
        """Undo every change, last first (each undo is attempted; none raises)."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except OSError:
                pass


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def get_timer_slack_ns() -> int | None:
    """The calling thread's timer slack in ns (``None`` where ``prctl`` is not available)."""
    if platform.system() != "Linux":
        return None
    return int(_libc().prctl(_PR_GET_TIMERSLACK, ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0)))


def set_timer_slack_ns(slack_ns: int) -> None:
    """Set the calling thread's timer slack (Linux ``PR_SET_TIMERSLACK``; no privilege needed)."""
    libc = _libc()
    if libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0)) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"prctl(PR_SET_TIMERSLACK, {slack_ns}): {os.strerror(errno)}")


def _policy_name(policy: int, priority: int) -> str:
    if policy == getattr(os, "SCHED_FIFO", -1):
        return f"SCHED_FIFO {priority}"
    if policy == getattr(os, "SCHED_RR", -1):
        return f"SCHED_RR {priority}"
    return "SCHED_OTHER" if policy == getattr(os, "SCHED_OTHER", 0) else f"policy {policy}"


def _rlimit_text(limit: int) -> str:
    return "unlimited" if limit == resource.RLIM_INFINITY else str(limit)


def fifo_refusal_hint(priority: int) -> str:
    """Why SCHED_FIFO at ``priority`` may be refused here, and the ways to permit it."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return (
        f"RLIMIT_RTPRIO is {_rlimit_text(soft)}; permit it with LimitRTPRIO={priority} or more in the systemd unit, "
        f"`ulimit -r {priority}` (limits.conf rtprio), CAP_SYS_NICE or root (a container or a cgroup without "
        "real-time runtime refuses it even to root)"
    )


def _status_field(name: str) -> str | None:
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith(name + ":"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        return None
    return None


def memory_lock_permitted() -> tuple[bool, str]:
    """Whether ``mlockall`` of everything, now and later, can be done safely here, and why not."""
    if platform.system() != "Linux" or platform.machine().lower() not in _GENERIC_MMAN_MACHINES:
        return False, f"not supported on {platform.system()} {platform.machine()}"
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft == resource.RLIM_INFINITY:
        return True, "RLIMIT_MEMLOCK unlimited"
    caps = _status_field("CapEff")
    if caps is not None and int(caps, 16) >> _CAP_IPC_LOCK & 1:
        return True, "CAP_IPC_LOCK"
    return False, (
        f"RLIMIT_MEMLOCK is {_rlimit_text(soft)} bytes without CAP_IPC_LOCK (allocations beyond it would fail "
        "in flight); permit it with LimitMEMLOCK=infinity in the systemd unit or `ulimit -l unlimited`"
    )


def _lock_memory(state: RealtimeThread) -> None:
    permitted, why = memory_lock_permitted()
    if not permitted:
        state.notes.append((LEVEL_INFO, f"memory not locked: {why}"))
        return
    locked = _status_field("VmLck")
    if locked is not None and locked.split()[0] != "0":
        state.notes.append((LEVEL_INFO, f"memory not locked by the loop: the process already holds {locked} locked"))
        return
    libc = _libc()
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) != 0:
        errno = ctypes.get_errno()
        state.notes.append((LEVEL_INFO, f"memory not locked: mlockall: {os.strerror(errno)}"))
        return
    state.memory_locked = True

    def unlock() -> None:
        libc.munlockall()

    state._undo.append(unlock)


def _take_fifo(request: RealtimeRequest, state: RealtimeThread) -> None:
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    if policy == os.SCHED_FIFO and priority >= request.sched_priority:
        state.policy = _policy_name(policy, priority)
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.sched_priority))
    except OSError as exc:
        text = (
            f"SCHED_FIFO {request.sched_priority} not permitted ({exc.strerror}): the loop runs "
            f"{_policy_name(policy, priority)}, where a wake-up can wait for another task's time slice "
            f"(ms late under load); {fifo_refusal_hint(request.sched_priority)}; sched_policy = \"other\" "
            "silences this"
        )
        if request.sched_policy == "fifo":
            raise AutopilotError(f"sched_policy = \"fifo\": {text}") from exc
        state.notes.append((LEVEL_WARNING, text))
        return
    state.policy = _policy_name(os.SCHED_FIFO, request.sched_priority)

    def back() -> None:
        os.sched_setscheduler(0, policy, os.sched_param(priority))

    state._undo.append(back)


def _hold_cpu_dma_latency(latency_us: int, state: RealtimeThread) -> None:
    try:
        fd = os.open(_CPU_DMA_LATENCY, os.O_WRONLY)
    except OSError as exc:
        state.notes.append((LEVEL_WARNING, f"cpu_dma_latency_us {latency_us} not applied: {_CPU_DMA_LATENCY}: {exc.strerror}"))
        return
    try:
        os.write(fd, struct.pack("i", latency_us))
    except OSError as exc:
        os.close(fd)
        state.notes.append((LEVEL_WARNING, f"cpu_dma_latency_us {latency_us} not applied: {exc.strerror}"))
        return
    state.cpu_dma_latency_us = latency_us
    state._undo.append(lambda: os.close(fd))  # the kernel drops the request with the descriptor


def kernel_preemption() -> tuple[str, str]:
    """The kernel's preemption model (``none``, ``voluntary``, ``full``, ``lazy``, ``rt`` or ``unknown``) and how it was found.

    Under ``none`` and ``voluntary`` a waking SCHED_FIFO thread still waits
    for the kernel work another task is doing (a system call, a page fault,
    freeing memory) to reach a scheduling point: milliseconds under load.
    Read, in order, from ``/sys/kernel/realtime`` (PREEMPT_RT),
    ``/sys/kernel/debug/sched/preempt`` (root, debugfs), the ``preempt=``
    boot parameter, the kernel version string, and the build default in
    ``/proc/config.gz``.
    """
    try:
        if Path("/sys/kernel/realtime").read_text(encoding="ascii").strip() == "1":
            return "rt", "PREEMPT_RT kernel (/sys/kernel/realtime)"
    except OSError:
        pass
    try:
        modes = Path("/sys/kernel/debug/sched/preempt").read_text(encoding="ascii").split()
        current = next(m.strip("()") for m in modes if m.startswith("("))
        return current, "/sys/kernel/debug/sched/preempt"
    except (OSError, StopIteration):
        pass
    try:
        for word in Path("/proc/cmdline").read_text(encoding="ascii").split():
            if word.startswith("preempt="):
                return word.partition("=")[2], "boot parameter " + word
    except OSError:
        pass
    version = platform.version()
    if "PREEMPT_RT" in version:
        return "rt", "kernel version " + version
    if "PREEMPT_DYNAMIC" not in version:
        return ("full", "kernel version " + version) if "PREEMPT" in version else ("unknown", "kernel version " + version)
    try:
        with gzip.open("/proc/config.gz", "rt", encoding="ascii") as config:
            for line in config:
                for mode, option in (("none", "CONFIG_PREEMPT_NONE=y"), ("voluntary", "CONFIG_PREEMPT_VOLUNTARY=y"),
                                     ("lazy", "CONFIG_PREEMPT_LAZY=y"), ("full", "CONFIG_PREEMPT=y")):
                    if line.strip() == option:
                        return mode, f"default of this PREEMPT_DYNAMIC kernel ({option}, /proc/config.gz)"
    except OSError:
        pass
    return "unknown", "PREEMPT_DYNAMIC kernel, mode not readable (mount debugfs to see it)"


def preemption_note() -> tuple[int, str]:
    """``(level, text)``: the kernel's preemption model, a warning when wake-ups may wait for kernel work."""
    mode, source = kernel_preemption()
    if mode in ("none", "voluntary"):
        return LEVEL_WARNING, (
            f"kernel preemption {mode} ({source}): even a SCHED_FIFO wake-up waits for kernel work of other "
            "tasks to reach a scheduling point (ms under load); boot with preempt=full or use a PREEMPT_RT kernel"
        )
    return LEVEL_INFO, f"kernel preemption {mode} ({source})"


def _set_cpus(cpus: tuple[int, ...], state: RealtimeThread) -> None:
    allowed = os.sched_getaffinity(0)
    if not set(cpus) <= allowed:
        raise AutopilotError(f"cpu_affinity: got {list(cpus)}, allowed: CPUs this process may use, {sorted(allowed)}")
    os.sched_setaffinity(0, cpus)
    state.cpus = tuple(sorted(cpus))
    state._undo.append(lambda: os.sched_setaffinity(0, allowed))


def enter_realtime(request: RealtimeRequest) -> RealtimeThread:
    """Apply ``request`` to the calling thread; undo with :meth:`RealtimeThread.restore`.

    Raises :class:`~autopilot.errors.AutopilotError` (after undoing what was
    done) when ``sched_policy`` is ``fifo`` and SCHED_FIFO is refused, or
    when ``cpus`` names a CPU this process may not use. Anything else that
    is not permitted is skipped and said in :meth:`RealtimeThread.messages`.
    On a platform without these calls (not Linux) nothing is changed.
    """
    if not hasattr(os, "sched_setscheduler"):
        if request.sched_policy == "fifo":
            raise AutopilotError("sched_policy = \"fifo\": this platform has no sched_setscheduler")
        return RealtimeThread("platform default", None, False, None, [(LEVEL_INFO, "no real-time settings on this platform")])
    state = RealtimeThread(_policy_name(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority), None, False, None)
    state.kernel_preemption = kernel_preemption()[0]
    try:
        if request.timer_slack_ns is not None and platform.system() == "Linux":
            previous = get_timer_slack_ns()
            set_timer_slack_ns(request.timer_slack_ns)
            state.timer_slack_ns = request.timer_slack_ns
            if previous is not None and previous > 0:
                state._undo.append(lambda: set_timer_slack_ns(previous))
        if request.cpus is not None:
            _set_cpus(request.cpus, state)
        if request.lock_memory:
            _lock_memory(state)
        if request.cpu_dma_latency_us is not None:
            _hold_cpu_dma_latency(request.cpu_dma_latency_us, state)
        if request.sched_policy != "other":
            _take_fifo(request, state)
    except BaseException:
        state.restore()
        raise
    return state


def probe_realtime(request: RealtimeRequest) -> RealtimeThread:
    """What :func:`enter_realtime` would do here, found by doing it and undoing it at once."""
    state = enter_realtime(request)
    state.restore()
    return state


def realtime_request(config: Any) -> RealtimeRequest:
    """The :class:`RealtimeRequest` of a ``FlyConfig``."""
    return RealtimeRequest(
        config.timing.sched_policy, config.timing.sched_priority, config.timing.lock_memory, config.timing.cpu_affinity,
        cpu_dma_latency_us=config.timing.cpu_dma_latency_us,
    )
