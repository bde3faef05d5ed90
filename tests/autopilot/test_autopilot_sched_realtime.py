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

import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from autopilot.errors import AutopilotError
from autopilot.scheduler import (
    LEVEL_WARNING,
    RealtimeRequest,
    enter_realtime,
    get_timer_slack_ns,
    memory_lock_permitted,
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
    [("sched_policy", "rt"), ("sched_priority", 0), ("sched_priority", 100), ("cpus", ()), ("cpus", (-1,)), ("timer_slack_ns", 0)],
)
def test_bad_requests_are_refused(field, value) -> None:
    with pytest.raises(AutopilotError, match=field.replace("cpus", "cpu_affinity").replace("timer_slack_ns", "timer slack")):
        RealtimeRequest(**{field: value})


_UNPRIVILEGED_PROBE = """
import json, sys
from autopilot.errors import AutopilotError
from autopilot.scheduler import RealtimeRequest, enter_realtime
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
