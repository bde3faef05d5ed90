"""Real-time settings of a deployment: what ``autopilot check`` reports, and that the shipped unit permits them.

``realtime_check`` probes the settings for real (takes and releases them in
this process). The refusal is a real one: as root, ``autopilot check`` is
run as user ``nobody`` (``setpriv``), which may not take SCHED_FIFO.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest
from unit_file import unit_entries

from autopilot.config import FlyConfig, LinkConfig, TimingConfig, config_from_mapping
from autopilot.deployment import FAIL, OK, WARN, check_files, realtime_check
from autopilot.realtime_os import RealtimeRequest, kernel_preemption, probe_realtime


def test_the_shipped_unit_permits_what_the_shipped_config_asks(repo_root) -> None:
    unit = unit_entries(repo_root)
    config = config_from_mapping(
        tomllib.loads((repo_root / "autopilot/deploy/companion.toml").read_text(encoding="utf-8")), source="companion.toml"
    )
    assert config.timing.sched_policy == "fifo" and not config.timing.lockstep
    assert int(unit["LimitRTPRIO"][0]) >= config.timing.sched_priority
    if config.timing.lock_memory:
        assert unit["LimitMEMLOCK"] == ["infinity"]
    # The loop raises its own thread only; a unit-wide policy would make the log writer FIFO too.
    assert "CPUSchedulingPolicy" not in unit
    assert unit.get("RestrictRealtime", ["no"]) == ["no"]


def test_check_reports_the_loop_threads_settings(tmp_path) -> None:
    config = FlyConfig(link=LinkConfig(connect="/dev/ttyAMA0:921600"))
    check = realtime_check(config)
    assert check.name == "realtime" and check.status in (OK, WARN)
    expected = probe_realtime(RealtimeRequest()).messages()[0][1]
    assert check.detail.startswith(expected)
    assert check.detail.endswith("(as this process runs)")
    checks, _ = check_files(config)
    assert [c.name for c in checks].count("realtime") == 1


def test_check_names_the_kernels_preemption_model() -> None:
    checks, _ = check_files(FlyConfig(link=LinkConfig(connect="/dev/ttyAMA0:921600")))
    line = next(c for c in checks if c.name == "kernel preemption")
    mode = kernel_preemption()[0]
    assert line.detail.startswith(f"kernel preemption {mode} (")
    assert line.status == (WARN if mode in ("none", "voluntary") else OK)
    lockstep, _ = check_files(FlyConfig(
        link=LinkConfig(connect="/dev/ttyAMA0:921600"),
        timing=TimingConfig(lockstep=True),
    ))
    assert "kernel preemption" not in [c.name for c in lockstep]


def test_check_of_lockstep_takes_nothing() -> None:
    check = realtime_check(FlyConfig(timing=TimingConfig(lockstep=True, sched_policy="fifo", cpu_affinity=(10_000,))))
    assert (check.status, check.name) == (OK, "realtime") and "lockstep" in check.detail


def test_check_fails_a_cpu_the_process_may_not_use() -> None:
    missing = max(os.sched_getaffinity(0)) + 1000
    check = realtime_check(FlyConfig(timing=TimingConfig(cpu_affinity=(missing,))))
    assert check.status == FAIL and "cpu_affinity" in check.detail and str(missing) in check.detail


@pytest.mark.skipif(sys.platform != "linux", reason="the real-time settings are Linux calls")
def test_check_fails_fifo_that_this_user_may_not_take(repo_root) -> None:
    # In a folder of its own under the system temp folder: pytest's are private to root.
    folder = Path(tempfile.mkdtemp(prefix="deploy-sched-"))
    try:
        _check_as_unprivileged(repo_root, folder)
    finally:
        shutil.rmtree(folder)


def _check_as_unprivileged(repo_root: Path, folder: Path) -> None:
    os.chmod(folder, 0o755)
    config = folder / "fifo.toml"
    config.write_text('[link]\nconnect = "/dev/ttyAMA0:921600"\n[timing]\nsched_policy = "fifo"\n', encoding="utf-8")
    os.chmod(config, 0o644)
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("root without setpriv: cannot check as a user without the privileges")
        prefix = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
    env = dict(os.environ, PYTHONPATH=str(repo_root), XDG_CONFIG_HOME=str(folder / "xdg"))
    done = subprocess.run(
        [*prefix, sys.executable, "-m", "autopilot", "check", "--config", str(config), "--no-link"],
        capture_output=True, text=True, env=env, timeout=120, cwd="/",
    )
    lines = {line.split()[1]: line for line in done.stdout.splitlines() if line.startswith("  ")}
    assert "realtime" in lines, done.stdout + done.stderr
    if lines["realtime"].split()[0] == OK:
        pytest.skip("this user may take SCHED_FIFO (RLIMIT_RTPRIO or CAP_SYS_NICE): no refusal to check")
    assert done.returncode == 1, done.stdout + done.stderr
    assert lines["realtime"].split()[0] == FAIL
    assert 'sched_policy = "fifo": SCHED_FIFO 50 not permitted' in lines["realtime"]
    assert "LimitRTPRIO=50" in lines["realtime"]


def test_the_shipped_config_picks_the_low_cpu_mode_and_says_why(repo_root) -> None:
    text = (repo_root / "autopilot/deploy/companion.toml").read_text(encoding="utf-8")
    config = config_from_mapping(tomllib.loads(text), source="companion.toml")
    assert config.timing.mode == "low-cpu"
    comment = text[text.index("[timing]"): text.index('mode = "low-cpu"')]
    assert "battery" in comment and "low-latency" in comment  # which mode, and why not the other
