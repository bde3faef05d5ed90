"""Replay of a lockstep demo run: bit-identical with its own controller, different with another.

The run is flown here, by the code under test: bit-identity holds between a
run and a replay by the same software (a change of the loop's arithmetic
since a run was flown shows as rounding-level differences, which the
committed sample would then report).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.replay import replay_run
from logs.reader import open_run

#: Flies its own run first (about 6 s): slow; the fast suite replays the demo bit-identically in test_autopilot_demo.
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "sample_scenario.toml"
#: Long enough for the airspeed and the pitch step of the sample scenario.
FLIGHT_S = "14"


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("replay")
    path = tmp / "lockstep.mcap"
    subprocess.run(
        [sys.executable, "-m", "autopilot", "fly", "--scenario", str(SCENARIO), "--duration", FLIGHT_S,
         "--log", str(path), "--rerun", "off", "--quiet"],
        check=True, cwd=ROOT, timeout=120, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": str(tmp / "config")},
    )
    return path


@pytest.fixture(scope="module")
def other_controller_text(flown: Path) -> str:
    """The run's controller redesigned with Tustin pre-warping at 20 rad/s: same rate, other numbers."""
    from design.aircraft_file import parse_aircraft
    from design.controller_file import controller_document
    from design.pipeline import design_controller

    run = open_run(flown)
    aircraft = parse_aircraft(run.attachments["aircraft.toml"].data.decode(), source="sample")
    document = controller_document(design_controller(aircraft, rate_hz=50.0, prewarp_rad_s=20.0))
    assert document["sha256"] != json.loads(run.attachments["controller.json"].data)["sha256"]
    return json.dumps(document)


def test_replay_with_the_runs_own_controller_is_bit_identical(flown: Path) -> None:
    run = open_run(flown)
    result = replay_run(run)
    assert result.ticks == run.counts["/command"] and result.packets_fed > result.ticks
    assert result.controller_sha256 == result.logged_controller_sha256
    for difference in result.commands:
        assert difference.max_abs == 0.0 and difference.ticks_different == 0, difference
    assert result.engaged_ticks_different == 0
    assert result.packet_ticks_compared == result.ticks and result.packet_ticks_different == 0
    assert result.identical


def test_replay_with_another_controller_differs_and_says_by_how_much(
    flown: Path, other_controller_text: str, tmp_path: Path
) -> None:
    from logs.recorder import McapRecorder

    run = open_run(flown)
    out = tmp_path / "whatif.mcap"
    with McapRecorder.create(out, aircraft_name="paper", run_clock=run.run_clock, attachments={
        **{name: a.data for name, a in run.attachments.items()}, "controller.json": other_controller_text.encode()
    }) as recorder:
        result = replay_run(run, controller_text=other_controller_text, recorder=recorder)
    assert not result.identical and result.controller_sha256 != result.logged_controller_sha256
    throttle = {d.field: d for d in result.commands}["throttle_norm"]
    assert throttle.max_abs > 0.0 and throttle.ticks_different > 0 and throttle.first_tick_different is not None
    assert throttle.rms <= throttle.max_abs
    assert recorder.dropped == 0
    # the what-if log is a run log like any other: it replays bit-identically with its own controller
    whatif = open_run(out)
    assert whatif.finished and whatif.counts["/command"] == result.ticks
    assert replay_run(whatif).identical


def test_replay_cli(flown: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], other_controller_text: str) -> None:
    from autopilot.cli import main

    assert main(["replay", str(flown)]) == 0
    assert "bit-identical (maximum difference exactly 0)" in capsys.readouterr().out
    other = tmp_path / "other.json"
    other.write_text(other_controller_text)
    assert main(["replay", "--json", "--controller", str(other), str(flown)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert not report["same_controller"] and not report["identical"]
    assert max(d["max_abs"] for d in report["commands"]) > 0.0


def test_replay_needs_the_loops_attachments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from autopilot.cli import main
    from logs.recorder import McapRecorder

    path = tmp_path / "bare.mcap"
    with McapRecorder.create(path, aircraft_name="paper") as rec:
        rec.record_raw("/mavlink/in", 1, b"\xfd")
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Error: ") and "controller.json" in err and "scenario.toml" in err
