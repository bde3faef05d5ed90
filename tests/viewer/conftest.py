"""Fixtures for the Rerun view tests: one run recorded to MCAP and live to .rrd at once.

The helper modules beside this file (``synthetic_run``, ``rrd_contents``) are
put on ``sys.path`` so the tests can import them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic_run import synthetic_records


@dataclass(frozen=True)
class RecordedRun:
    mcap: Path
    live_rrd: Path
    records: list
    controller: object  # design.controller_file.ControllerFile


@pytest.fixture(scope="session")
def paper_controller():
    """The paper's controller at 50 Hz, designed by ``design/`` and parsed back from its JSON."""
    import json

    from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
    from design.controller_file import controller_document, parse_controller_document
    from design.pipeline import design_controller

    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    text = json.dumps(controller_document(design_controller(aircraft, rate_hz=50.0)), sort_keys=True)
    return parse_controller_document(text, source="paper-50hz"), text


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory, paper_controller) -> RecordedRun:
    """The synthetic run recorded through the real MCAP recorder and the real live sink, side by side."""
    from autopilot.recording import FanoutRecorder
    from logs.channels import ATTACHMENT_CONTROLLER
    from logs.recorder import McapRecorder
    from logs.rerun_live import RerunTarget, open_rerun_sink

    controller, controller_text = paper_controller
    folder = tmp_path_factory.mktemp("viewer-run")
    mcap_path, rrd_path = folder / "run.mcap", folder / "live.rrd"
    records = list(synthetic_records())
    mcap = McapRecorder.create(
        mcap_path,
        aircraft_name="synthetic",
        attachments={ATTACHMENT_CONTROLLER: controller_text.encode()},
        fsync=False,
    )
    sink = open_rerun_sink(RerunTarget("save", path=rrd_path), controller=controller, recording_id="live")
    fan = FanoutRecorder(mcap, sink)
    for topic, mono_ns, payload in records:
        fan.record(topic, mono_ns, payload)
    fan.record_raw("/mavlink/in", records[-1][1], b"\xfd\x00")
    stats = sink.close()
    mcap.close()
    assert stats.dropped == 0 and stats.bad_records == 0 and stats.send_errors == 0, stats
    return RecordedRun(mcap=mcap_path, live_rrd=rrd_path, records=records, controller=controller)
