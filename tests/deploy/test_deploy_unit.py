"""Dry run of the shipped systemd unit: the command in its ExecStart starts and stops cleanly.

The unit's ``ExecStart`` is parsed from ``autopilot/deploy/hil-autopilot.service``
and run as written, with three substitutions a test needs: the installed
``autopilot`` script becomes ``python -m autopilot``, the config path is a
copy of the shipped ``companion.toml`` pointed at a real simulator on
127.0.0.1 (its serial connect, controller, key and log paths replaced), and
the ``Environment=`` lines are applied. It is run twice: to the end of a
short ``--duration`` (exit 0), and stopped with SIGTERM as systemd stops it
(an exit status the unit lists in ``SuccessExitStatus``). Both leave a
finished run log.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest
from unit_file import unit_entries

from autopilot.config import config_from_mapping
from hil.mavlink.signing import SigningConfig
from hil.sim import SimConfig, run_simulator_process
from logs.reader import open_run

KEY = bytes(range(1, 33))


def _fifo_permitted(config) -> bool:
    from autopilot.errors import AutopilotError
    from autopilot.realtime_os import probe_realtime, realtime_request

    try:
        probe_realtime(realtime_request(config))
    except AutopilotError:
        return False
    return True


def _command(repo_root: Path, tmp_path: Path, sim_url: str, controller_file: Path, sha256: str) -> tuple[list[str], dict[str, str]]:
    unit = unit_entries(repo_root)
    argv = shlex.split(unit["ExecStart"][0])
    assert Path(argv[0]).name == "autopilot" and argv[1] == "fly"
    config_index = argv.index("--config") + 1
    shipped = tomllib.loads((repo_root / "autopilot/deploy/companion.toml").read_text(encoding="utf-8"))
    key_path = tmp_path / "signing.key"
    key_path.write_bytes(KEY)
    os.chmod(key_path, 0o600)
    config = config_from_mapping(shipped, source="companion.toml")
    if config.timing.sched_policy == "fifo" and not _fifo_permitted(config):
        # the unit grants the priority (LimitRTPRIO); a test host without it flies the same config under "auto"
        config = config.with_overrides(timing={"sched_policy": "auto"})
    config = replace(
        config,
        link=replace(config.link, connect=sim_url, signing_key=str(key_path), heartbeat_wait_s=20.0),
        controller=str(controller_file),
        controller_sha256=sha256,
        scenario=None,
        logging=replace(config.logging, run_log=str(tmp_path / "runs")),
    )
    config_path = tmp_path / "companion.toml"
    config_path.write_text(config.to_toml(), encoding="utf-8")
    argv[config_index] = str(config_path)
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    for assignment in unit.get("Environment", []):
        key, _, value = assignment.partition("=")
        env[key] = value
    env["XDG_CONFIG_HOME"] = str(tmp_path / "xdg")
    env["PYTHONPATH"] = str(repo_root)
    return [sys.executable, "-m", "autopilot", *argv[1:]], env


def _finished_log(tmp_path: Path) -> dict[str, str]:
    logs = sorted((tmp_path / "runs").glob("*.mcap"))
    assert len(logs) == 1
    run_end = open_run(logs[0]).run_end
    assert run_end is not None
    return run_end


@pytest.fixture
def signed_sim():
    with run_simulator_process(SimConfig(turbulence="off", sensor_noise=False, signing=SigningConfig(KEY))) as sim:
        yield sim


@pytest.mark.slow
def test_exec_start_runs_to_the_end_of_a_short_flight(repo_root, tmp_path, controller_file, controller_sha256, signed_sim) -> None:
    argv, env = _command(repo_root, tmp_path, signed_sim.connect_url, controller_file, controller_sha256)
    done = subprocess.run(argv + ["--duration", "1.5"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "signing on" in done.stdout and "rejected: none" in done.stdout
    assert _finished_log(tmp_path)["ended"] == "clean"
    assert signed_sim.stats()["accepted_commands"] > 0  # it did fly: RC overrides, signed, were taken


@pytest.mark.slow
def test_exec_start_stops_cleanly_on_sigterm(repo_root, tmp_path, controller_file, controller_sha256, signed_sim) -> None:
    argv, env = _command(repo_root, tmp_path, signed_sim.connect_url, controller_file, controller_sha256)
    process = subprocess.Popen(argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while signed_sim.stats()["accepted_commands"] < 25 and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.1)
        process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=30.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    allowed = {int(code) for line in unit_entries(repo_root)["SuccessExitStatus"] for code in line.split()} | {0}
    assert process.returncode in allowed, err
    assert "signal SIGTERM" in out  # the summary says why the flight ended
    assert _finished_log(tmp_path)["ended"] == "signal"
