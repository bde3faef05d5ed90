"""An `autopilot fly` run killed with SIGKILL leaves a file every command reads, missing at most the last second."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from logs import channels
from logs.errors import LogFormatError
from logs.reader import open_run

#: A flight killed with SIGKILL (about 7 s): slow; the fast suite reads damaged files in test_logs_damaged.
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
#: The issue's promise: a kill loses at most the last second (the recorder flushes every 0.5 s).
MAX_LOSS_NS = 1_000_000_000
#: Ticks the run log on disk must hold (flushed, as a reader of the killed file sees them) before the kill.
TICKS_BEFORE_KILL = 50
START_TIMEOUT_S = 60.0


def _ticks_logged(path: Path) -> int:
    try:
        return open_run(path).counts.get(channels.SETPOINT.topic, 0)
    except LogFormatError:
        return 0  # not yet a first chunk


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    tmp = tmp_path_factory.mktemp("kill")
    path = tmp / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": str(tmp / "config")}
    child = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "fly", "--no-lockstep", "--duration", "120", "--log", str(path),
         "--rerun", "off", "--quiet"],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    grandchildren: list[int] = []
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (path.exists() and _ticks_logged(path) > TICKS_BEFORE_KILL):
            assert child.poll() is None, "autopilot fly ended before flying"
            assert time.monotonic() < deadline, f"autopilot fly logged no {TICKS_BEFORE_KILL} ticks in time"
            time.sleep(0.2)
        grandchildren = _children(child.pid)
        killed_at_ns = time.monotonic_ns()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)
        for pid in grandchildren:  # the simulator exits when its parent dies; make sure of it
            for _ in range(50):
                if not Path(f"/proc/{pid}").exists():
                    break
                time.sleep(0.1)
            else:
                os.kill(pid, signal.SIGKILL)
    assert child.returncode == -signal.SIGKILL
    return path, killed_at_ns


def test_the_killed_file_is_recovered_missing_at_most_the_last_second(killed_run: tuple[Path, int]) -> None:
    path, killed_at_ns = killed_run
    run = open_run(path)
    assert run.recovered and not run.finished and run.run_end is None
    ticks = run.arrays(channels.SETPOINT.topic)
    assert len(ticks["tick"]) > TICKS_BEFORE_KILL and list(ticks["tick"]) == list(range(len(ticks["tick"])))
    last_tick_ns = int(ticks["tick_mono_ns"][-1])
    assert killed_at_ns - last_tick_ns <= MAX_LOSS_NS, (killed_at_ns - last_tick_ns) / 1e9
    assert run.recorder_stats()["dropped"] == 0


def test_every_command_reads_the_killed_file(killed_run: tuple[Path, int], capsys: pytest.CaptureFixture[str]) -> None:
    from autopilot.cli import main

    path, _ = killed_run
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "RECOVERED" in out and "never finished" in out
    assert main(["analyze", str(path)]) == 0
    assert "RECOVERED" in capsys.readouterr().out
    assert main(["replay", str(path)]) == 0
    assert "bit-identical" in capsys.readouterr().out
