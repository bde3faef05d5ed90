"""The soak: one simulated hour in lockstep, with moderate turbulence and sensor noise, logging on.

`autopilot fly` runs as its own process against a separately started
lockstep simulator, so its memory is measured alone (``VmRSS`` from
``/proc/PID/status`` once a second, while it flies). The flight is flown
once (module fixture) and judged by two tests:

* it keeps every tick (one tick per simulator frame, flight time advancing
  exactly one period each, no lockstep timeout while flying) and writes a
  complete log (one ``/command`` per tick flown, nothing dropped) that
  ``autopilot analyze`` reads;
* its resident memory grows by less than 20 MB after a warm-up (the
  runner's per-tick series for the summary is preallocated, so what grows is
  what leaks).

Marked ``slow``: not in the default run; ``pytest -m slow`` runs it (CI does, after the fast suite).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from autopilot import cli
from hil.sim import SimConfig, run_simulator_process
from logs.reader import open_run

ROOT = Path(__file__).resolve().parents[2]
FLIGHT_S = 3600.0
RATE_HZ = 50.0
MAX_GROWTH_BYTES = 20 * 1024 * 1024
WARM_UP_SIM_S = 60.0  # the baseline is the first sample after this much simulated time
WALL_LIMIT_S = 400.0  # a bound, not a goal: 60-150 s on the shared 2-core machine

pytestmark = pytest.mark.slow


@dataclass
class Soak:
    log: Path
    returncode: int
    stderr: str
    wall_s: float
    in_flight: dict[str, Any] | None
    rss: list[tuple[float, int]]  # (simulated s, bytes) while flying, after the warm-up
    sim_config: SimConfig


def _rss_bytes(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


@pytest.fixture(scope="module")
def soak(tmp_path_factory: pytest.TempPathFactory, paper_controller) -> Soak:
    tmp = tmp_path_factory.mktemp("soak")
    controller = tmp / "controller.json"
    controller.write_text(paper_controller.text, encoding="utf-8")
    log = tmp / "soak.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": str(tmp / "config")}
    sim_config = SimConfig(lockstep=True, turbulence="moderate", sensor_noise=True, seed=2026)
    rss: list[tuple[float, int]] = []
    in_flight = None  # the simulator's counters while the bridge was still flying
    with run_simulator_process(sim_config) as sim:
        child = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "fly", "--connect", sim.connect_url, "--lockstep", "--controller",
             str(controller), "--duration", str(FLIGHT_S), "--log", str(log), "--rerun", "off", "--quiet"],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        start = time.monotonic()
        try:
            while child.poll() is None:
                if time.monotonic() - start > WALL_LIMIT_S:
                    pytest.fail(f"the soak did not finish within {WALL_LIMIT_S:g} s")
                time.sleep(1.0)
                polled = sim.stats()
                resident = _rss_bytes(child.pid)
                if polled["time_s"] <= FLIGHT_S:
                    in_flight = polled
                    if resident is not None and polled["time_s"] >= WARM_UP_SIM_S:
                        rss.append((polled["time_s"], resident))
            _, err = child.communicate(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.communicate(timeout=10)
        wall_s = time.monotonic() - start
    return Soak(log, child.returncode, err.decode(errors="replace"), wall_s, in_flight, rss, sim_config)


def test_one_simulated_hour_keeps_every_tick_and_a_complete_log(soak: Soak, capsys) -> None:
    assert soak.returncode == 0, soak.stderr
    assert soak.in_flight is not None and soak.in_flight["lockstep_timeouts"] == 0
    run = open_run(soak.log)
    assert run.finished and not run.recovered
    expected_ticks = round(FLIGHT_S * RATE_HZ) + 1  # flight time 0 .. 3600 s inclusive
    assert run.counts["/command"] == expected_ticks
    assert run.counts["/loop_timing"] == expected_ticks
    command = run.arrays("/command")
    assert np.array_equal(command["tick"], np.arange(expected_ticks))
    steps = np.diff(command["flight_time_s"])
    assert np.all(np.abs(steps - 1.0 / RATE_HZ) < 1e-6), "a tick was missed or repeated"
    frame_gaps_s = np.diff(command["tick_mono_ns"]) / 1e9
    assert frame_gaps_s.max() < soak.sim_config.lockstep_timeout_s  # no frame waited out a lockstep timeout
    end = run.metadata["run_end"]
    assert int(end["dropped"]) == 0 and int(end["failed"]) == 0
    capsys.readouterr()
    assert cli.main(["analyze", str(soak.log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)
    with capsys.disabled():
        print(f"\nsoak: {expected_ticks} ticks in {soak.wall_s:.0f} s wall ({FLIGHT_S / soak.wall_s:.0f}x real time), "
              f"largest frame gap {frame_gaps_s.max() * 1e3:.1f} ms, log {soak.log.stat().st_size / 2**20:.0f} MB, "
              f"0 dropped, 0 lockstep timeouts while flying")


def test_one_simulated_hour_grows_memory_by_less_than_20_mb(soak: Soak, capsys) -> None:
    assert soak.returncode == 0, soak.stderr
    assert len(soak.rss) >= 10
    base_s, base = soak.rss[0]
    top = max(r for _, r in soak.rss)
    with capsys.disabled():
        print(f"\nsoak memory: RSS {base / 2**20:.1f} MB at {base_s:.0f} s -> {top / 2**20:.1f} MB by "
              f"{soak.rss[-1][0]:.0f} s (+{(top - base) / 2**20:.1f} MB, goal < {MAX_GROWTH_BYTES / 2**20:.0f} MB)")
    assert top - base < MAX_GROWTH_BYTES, f"RSS grew by {(top - base) / 2**20:.1f} MB after warm-up"
