"""The loop thread's real-time settings (``enter_realtime``): what is taken, what is refused, and the undo.

Each case runs in a thread of its own (policy, timer slack and affinity are
per thread, so the test runner's thread is never touched) and reads the
kernel's view back (``sched_getscheduler``, ``PR_GET_TIMERSLACK``,
``sched_getaffinity``, ``VmLck`` in /proc/self/status). The refusals are
real ones: as root, the case runs in a child process as user ``nobody``
(``setpriv``), which has neither CAP_SYS_NICE, nor a real-time priority
limit, nor CAP_IPC_LOCK.
"""

from __future__ import annotations

import gzip
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from autopilot.errors import AutopilotError
from autopilot.realtime_os import (
    LEVEL_WARNING,
    RealtimeRequest,
    enter_realtime,
    get_timer_slack_ns,
    kernel_preemption,
    memory_lock_permitted,
    preemption_note,
    probe_realtime,
)

REPO = Path(__file__).resolve().parents[2]
linux_only = pytest.mark.skipif(sys.platform != "linux", reason="the real-time settings are Linux calls")


def _in_thread(body):
    """Run ``body()`` in a fresh thread; return its result or raise its exception."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = body()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            out["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(timeout=30)
    assert not thread.is_alive()
    if "error" in out:
        raise out["error"]
    return out["value"]


def _locked_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    raise AssertionError("no VmLck in /proc/self/status")


def _fifo_permitted() -> bool:
    def probe() -> bool:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            return False
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True

    return _in_thread(probe)


@linux_only
def test_timer_slack_is_one_ns_inside_and_restored_after() -> None:
    def body():
        before = get_timer_slack_ns()
        state = enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=False))
        inside = get_timer_slack_ns()
        state.restore()
        return before, inside, get_timer_slack_ns(), state

    before, inside, after, state = _in_thread(body)
    assert inside == 1 and state.timer_slack_ns == 1
    assert after == before and before > 1
    assert state.policy == "SCHED_OTHER"
    assert state.messages()[0][1].startswith("real-time loop thread: SCHED_OTHER, timer slack 1 ns")


@linux_only
def test_policy_other_never_takes_fifo() -> None:
    def body():
        state = enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=False))
        policy = os.sched_getscheduler(0)
        state.restore()
        return policy, state

    policy, state = _in_thread(body)
    assert policy == os.SCHED_OTHER
    assert all(level < LEVEL_WARNING for level, _ in state.messages())


@linux_only
def test_auto_takes_fifo_when_permitted_and_gives_it_back() -> None:
    if not _fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here; the refusal is tested below")

    def body():
        state = enter_realtime(RealtimeRequest(sched_policy="auto", sched_priority=7, lock_memory=False))
        inside = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        state.restore()
        return inside, os.sched_getscheduler(0), state

    inside, after, state = _in_thread(body)
    assert inside == (os.SCHED_FIFO, 7)
    assert after == os.SCHED_OTHER
    assert state.policy == "SCHED_FIFO 7" and state.notes == []


@linux_only
def test_fifo_already_held_is_kept_and_left_as_found() -> None:
    if not _fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here")

    def body():
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        state = enter_realtime(RealtimeRequest(sched_policy="fifo", sched_priority=10, lock_memory=False))
        state.restore()
        return (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority), state

    after, state = _in_thread(body)
    assert after == (os.SCHED_FIFO, 20)
    assert state.policy == "SCHED_FIFO 20"


@linux_only
def test_memory_is_locked_when_permitted_and_unlocked_after() -> None:
    permitted, why = memory_lock_permitted()
    if not permitted:
        pytest.skip(f"memory locking not permitted here: {why}")
    assert _locked_kb() == 0
    state = enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=True, timer_slack_ns=None))
    try:
        assert state.memory_locked and _locked_kb() > 0
        assert "memory locked" in state.messages()[0][1]
    finally:
        state.restore()
    assert _locked_kb() == 0


@linux_only
def test_cpu_affinity_is_applied_and_restored() -> None:
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)

    def body():
        state = enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=False, cpus=(cpu,)))
        inside = os.sched_getaffinity(0)
        state.restore()
        return inside, os.sched_getaffinity(0), state

    inside, after, state = _in_thread(body)
    assert inside == {cpu} and after == allowed
    assert state.cpus == (cpu,) and f"CPUs [{cpu}]" in state.messages()[0][1]


@linux_only
def test_a_cpu_the_process_may_not_use_is_refused_and_nothing_is_left_changed() -> None:
    missing = max(os.sched_getaffinity(0)) + 1000

    def body():
        before = get_timer_slack_ns()
        try:
            enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=False, cpus=(missing,)))
        except AutopilotError as exc:
            return str(exc), before, get_timer_slack_ns()
        raise AssertionError("an unusable CPU was accepted")

    message, before, after = _in_thread(body)
    assert "cpu_affinity" in message and str(missing) in message and "allowed" in message
    assert after == before


@pytest.mark.parametrize(
    "field, value",
    [("sched_policy", "rt"), ("sched_priority", 0), ("sched_priority", 100), ("cpus", ()), ("cpus", (-1,)), ("timer_slack_ns", 0),
     ("cpu_dma_latency_us", -1)],
)
def test_bad_requests_are_refused(field, value) -> None:
    with pytest.raises(AutopilotError, match=field.replace("cpus", "cpu_affinity").replace("timer_slack_ns", "timer slack")):
        RealtimeRequest(**{field: value})


_UNPRIVILEGED_PROBE = """
import json, sys
from autopilot.errors import AutopilotError
from autopilot.realtime_os import RealtimeRequest, enter_realtime
out = {}
state = enter_realtime(RealtimeRequest(sched_policy="auto"))
out["auto"] = {"policy": state.policy, "locked": state.memory_locked, "notes": state.notes}
state.restore()
try:
    enter_realtime(RealtimeRequest(sched_policy="fifo"))
    out["fifo"] = None
except AutopilotError as exc:
    out["fifo"] = str(exc)
print(json.dumps(out))
"""


def _unprivileged(code: str) -> dict:
    """Run ``code`` without the privileges (as ``nobody`` when root); its JSON output."""
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("root without setpriv: cannot run a case without the privileges")
        prefix = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
    else:
        prefix = []
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([*prefix, sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60, cwd="/")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@linux_only
def test_without_the_privileges_auto_warns_and_fifo_refuses() -> None:
    out = _unprivileged(_UNPRIVILEGED_PROBE)
    if out["fifo"] is None:
        pytest.skip("this user may take SCHED_FIFO (RLIMIT_RTPRIO or CAP_SYS_NICE): no refusal to test")
    auto = out["auto"]
    assert auto["policy"] == "SCHED_OTHER"
    warnings = [text for level, text in auto["notes"] if level >= LEVEL_WARNING]
    assert len(warnings) == 1
    assert "SCHED_FIFO 50 not permitted" in warnings[0] and "LimitRTPRIO=50" in warnings[0]
    assert "RLIMIT_RTPRIO is" in warnings[0]
    assert out["fifo"].startswith('sched_policy = "fifo": SCHED_FIFO 50 not permitted')
    if not auto["locked"]:
        assert any("memory not locked" in text and "LimitMEMLOCK=infinity" in text for _, text in auto["notes"])


@linux_only
def test_probe_leaves_the_thread_as_it_found_it() -> None:
    def body():
        before = (os.sched_getscheduler(0), get_timer_slack_ns(), os.sched_getaffinity(0), _locked_kb())
        state = probe_realtime(RealtimeRequest(sched_policy="auto"))
        return before, (os.sched_getscheduler(0), get_timer_slack_ns(), os.sched_getaffinity(0), _locked_kb()), state

    before, after, state = _in_thread(body)
    assert after == before
    assert state.messages()[0][1].startswith("real-time loop thread: ")


def _cpu_dma_latency_us() -> int:
    with open("/dev/cpu_dma_latency", "rb") as device:
        return struct.unpack("i", device.read(4))[0]


@linux_only
def test_cpu_dma_latency_is_held_while_inside_and_released_after() -> None:
    if not os.access("/dev/cpu_dma_latency", os.R_OK | os.W_OK):
        pytest.skip("/dev/cpu_dma_latency is not writable here (root only)")
    before = _cpu_dma_latency_us()
    state = enter_realtime(RealtimeRequest(sched_policy="other", lock_memory=False, cpu_dma_latency_us=7))
    try:
        held = _cpu_dma_latency_us()
    finally:
        state.restore()
    assert held <= 7 < before  # the machine's bound is the lowest request (another process may ask lower)
    assert state.cpu_dma_latency_us == 7 and "CPU idle wake-up <= 7 µs" in state.messages()[0][1]
    assert _cpu_dma_latency_us() == before


def test_cpu_dma_latency_refused_is_a_warning() -> None:
    out = _unprivileged(
        "import json\nfrom autopilot.realtime_os import RealtimeRequest, enter_realtime\n"
        "s = enter_realtime(RealtimeRequest(sched_policy='other', lock_memory=False, cpu_dma_latency_us=0))\n"
        "print(json.dumps({'held': s.cpu_dma_latency_us, 'notes': s.notes}))\n"
    )
    if out["held"] is not None:
        pytest.skip("this user may write /dev/cpu_dma_latency")
    assert [level for level, _ in out["notes"]] == [LEVEL_WARNING]
    assert "cpu_dma_latency_us 0 not applied" in out["notes"][0][1]


@linux_only
def test_kernel_preemption_is_read_from_the_kernel() -> None:
    mode, source = kernel_preemption()
    assert mode in ("none", "voluntary", "full", "lazy", "rt", "unknown") and source
    sources = (Path("/sys/kernel/realtime"), Path("/sys/kernel/debug/sched/preempt"))
    cmdline = Path("/proc/cmdline").read_text().split()
    if any(p.exists() for p in sources) or any(w.startswith("preempt=") for w in cmdline):
        return
    if "PREEMPT_DYNAMIC" in platform.version() and Path("/proc/config.gz").exists():
        # Independent reading of the build default.
        with gzip.open("/proc/config.gz", "rt") as config:
            options = {line.strip() for line in config}
        expected = next(
            m for m, o in (("none", "CONFIG_PREEMPT_NONE=y"), ("voluntary", "CONFIG_PREEMPT_VOLUNTARY=y"),
                           ("lazy", "CONFIG_PREEMPT_LAZY=y"), ("full", "CONFIG_PREEMPT=y")) if o in options
        )
        assert mode == expected and "/proc/config.gz" in source


@pytest.mark.parametrize("mode, warned", [("none", True), ("voluntary", True), ("full", False), ("rt", False), ("unknown", False)])
def test_preemption_note_warns_when_kernel_work_is_not_preempted(monkeypatch, mode, warned) -> None:
    import autopilot.realtime_os as scheduler

    monkeypatch.setattr(scheduler, "kernel_preemption", lambda: (mode, "test"))
    level, text = preemption_note()
    assert (level >= LEVEL_WARNING) == warned
    assert text.startswith(f"kernel preemption {mode} (test)")
    assert ("preempt=full" in text) == warned
