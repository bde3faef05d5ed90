"""Fixtures of the hardening tests: the paper's controller and a steady scenario.

``paper_controller`` is the real 50 Hz design of the paper's aircraft written
as a controller file and read back. The support modules of this folder
(``hostile_frames``, ``link_proxy``, ``flight_support``) are put on ``sys.path``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flight_support import STEADY_SCENARIO

from autopilot.scenario import parse_scenario_toml
from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
from design.controller_file import ControllerFile, controller_document, parse_controller_document
from design.pipeline import design_controller


@dataclass(frozen=True)
class PaperController:
    controller: ControllerFile
    text: str


@pytest.fixture(scope="session")
def paper_controller() -> PaperController:
    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    text = json.dumps(controller_document(design_controller(aircraft, rate_hz=50.0)), sort_keys=True, indent=2)
    return PaperController(parse_controller_document(text, source="paper-50hz"), text)


@pytest.fixture(scope="session")
def steady_scenario() -> Any:
    return parse_scenario_toml(STEADY_SCENARIO, source="hardening")
