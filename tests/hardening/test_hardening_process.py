"""The bridge process dies or is told to stop mid-flight: `autopilot fly` as a subprocess against a separate simulator.

* SIGKILL: nothing runs after the signal, so the vehicle must save itself —
  the simulator's RC override lapses to trim within its override timeout —
  and the run log, never finished, must still read (``logs.reader`` and
  ``autopilot log info``).
* SIGTERM and Ctrl-C (SIGINT): the loop stops between ticks; the last packet
  is the override release, the simulator is back at trim at once (released,
  not lapsed), the log is finished (``run_end`` says ``signal``) and the exit
  status is 130.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from flight_support import STEADY_SCENARIO
from pymavlink.dialects.v20 import common as mavlink

from autopilot import cli
from hil.sim import SimConfig, run_simulator_process
from logs.errors import LogError
from logs.reader import open_run

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 20.0
OVERRIDE_TIMEOUT_S = 3.0  # the simulator's default, ArduPilot's RC_OVERRIDE_TIME
#: Slack on the lapse beyond the override timeout: the simulator checks lapses on its physics steps (2 ms).
LAPSE_SLACK_S = 0.1
#: Commands the run log must hold, flushed to disk, before the kill (and so after it).
MIN_LOGGED_TICKS = 25


def _start_fly(tmp_path: Path, paper_controller, sim_port: int, log: Path) -> subprocess.Popen:
    controller = tmp_path / "controller.json"
    controller.write_text(paper_controller.text, encoding="utf-8")
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(STEADY_SCENARIO, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": str(tmp_path / "config")}
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot", "fly", "--connect", f"udpout:127.0.0.1:{sim_port}", "--controller",
         str(controller), "--scenario", str(scenario), "--output", "rc-override", "--duration", "120",
         "--log", str(log), "--rerun", "off", "--quiet"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )


def _wait_overriding(child: subprocess.Popen, sim, trim_throttle: float) -> dict:
    """Until the simulator flies the bridge's override (throttle off trim); its stats then."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        assert child.poll() is None, f"autopilot fly ended early: {child.communicate(timeout=5)}"
        assert time.monotonic() < deadline, "autopilot fly never overrode the simulator"
        stats = sim.stats()
        if stats["accepted_commands"] > 25 and stats["throttle_command_norm"] != trim_throttle:
            return stats
        time.sleep(0.1)


def _wait_logged(child: subprocess.Popen, log: Path, ticks: int) -> None:
    """Until the run log on disk (read as a killed one would be) holds more than ``ticks`` commands."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        assert child.poll() is None, f"autopilot fly ended early: {child.communicate(timeout=5)}"
        assert time.monotonic() < deadline, f"the run log never held {ticks} commands"
        try:
            if open_run(log).counts.get("/command", 0) > ticks:
                return
        except LogError:
            pass  # not yet a first flushed chunk
        time.sleep(0.1)


def _reap(child: subprocess.Popen) -> tuple[bytes, bytes]:
    try:
        return child.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate(timeout=10)


@pytest.mark.slow
def test_sigkill_leaves_a_readable_log_and_the_vehicle_returns_to_trim(tmp_path, paper_controller, capsys) -> None:
    trim = {s.name: s.trim for s in paper_controller.controller.outputs}
    log = tmp_path / "killed.mcap"
    with run_simulator_process(SimConfig(turbulence="off", override_timeout_s=OVERRIDE_TIMEOUT_S)) as sim:
        child = _start_fly(tmp_path, paper_controller, sim.port, log)
        try:
            _wait_overriding(child, sim, trim["throttle"])
            _wait_logged(child, log, MIN_LOGGED_TICKS)
            before = sim.stats()
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=EXIT_TIMEOUT_S)
        finally:
            _reap(child)
        assert child.returncode == -signal.SIGKILL
        deadline = time.monotonic() + OVERRIDE_TIMEOUT_S * 3
        while (after := sim.stats())["override_lapses"] < before["override_lapses"] + 2:
            assert time.monotonic() < deadline, "the override never lapsed"
            time.sleep(0.05)
    assert after["elevator_command_rad"] == trim["elevator"] and after["throttle_command_norm"] == trim["throttle"]
    last_command_s = before["last_command_time_us"] / 1e6
    lapse_s = after["last_command_time_us"] / 1e6  # the lapse is the last change of the commands
    assert last_command_s < lapse_s <= before["time_s"] + OVERRIDE_TIMEOUT_S + LAPSE_SLACK_S
    run = open_run(log)
    assert not run.finished and run.recovered
    ticks = run.counts.get("/command", 0)
    assert ticks > MIN_LOGGED_TICKS
    capsys.readouterr()
    assert cli.main(["log", "info", str(log), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info
    assert info["recovered"] and not info["finished"]
    assert {c["topic"]: c["count"] for c in info["channels"]}["/command"] == ticks
    print(f"\nSIGKILL: {ticks} ticks in the recovered log; override lapsed {lapse_s - before['time_s']:.2f} s "
          f"after the last stats before the kill (timeout {OVERRIDE_TIMEOUT_S:g} s)")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sigterm_and_ctrl_c_release_the_override_and_finish_the_log(tmp_path, paper_controller, signum) -> None:
    trim = {s.name: s.trim for s in paper_controller.controller.outputs}
    log = tmp_path / "stopped.mcap"
    with run_simulator_process(SimConfig(turbulence="off", override_timeout_s=OVERRIDE_TIMEOUT_S)) as sim:
        child = _start_fly(tmp_path, paper_controller, sim.port, log)
        try:
            _wait_overriding(child, sim, trim["throttle"])
            before = sim.stats()
            child.send_signal(signum)
            _out, err = _reap(child)
        finally:
            if child.poll() is None:
                _reap(child)
        deadline = time.monotonic() + 2.0
        while (after := sim.stats())["throttle_command_norm"] != trim["throttle"]:
            assert time.monotonic() < deadline, "the override was not released"
            time.sleep(0.02)
    assert child.returncode == 130, err.decode(errors="replace")
    assert after["override_lapses"] == before["override_lapses"]  # released by the bridge, not lapsed
    assert after["elevator_command_rad"] == trim["elevator"]
    run = open_run(log)
    assert run.finished and not run.recovered
    assert run.metadata["run_end"]["ended"] == "signal"
    out_frames = [m.payload for m in run.iter_messages(["/mavlink/out"])]
    parser = mavlink.MAVLink(None)
    last = parser.parse_buffer(bytes(out_frames[-1]))[-1]
    assert last.get_type() == "RC_CHANNELS_OVERRIDE" and last.chan2_raw == 0 and last.chan3_raw == 0
    events = [m.payload for m in run.iter_messages(["/events"])]
    assert events[-1]["name"] == "stop" and signal.Signals(signum).name in events[-1]["message"]
