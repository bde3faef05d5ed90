"""Fixtures of the design tests: the shipped aircraft, designed once per session."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from design.aircraft_file import Aircraft, builtin_aircraft_path, read_aircraft_file
from design.controller_file import ControllerFile, controller_document, parse_controller_document
from design.pipeline import ControllerDesign, design_controller

#: Aircraft files shipped in design/aircraft/ that every design test runs on.
SHIPPED = ("paper", "navion")


@pytest.fixture(scope="session")
def aircraft_by_name() -> dict[str, Aircraft]:
    return {name: read_aircraft_file(builtin_aircraft_path(name)) for name in SHIPPED}


@pytest.fixture(scope="session")
def designs(aircraft_by_name: dict[str, Aircraft]) -> dict[str, ControllerDesign]:
    return {name: design_controller(aircraft) for name, aircraft in aircraft_by_name.items()}


@pytest.fixture(scope="session")
def paper_design(designs: dict[str, ControllerDesign]) -> ControllerDesign:
    return designs["paper"]


@dataclass(frozen=True)
class PaperController:
    """The paper's design at 50 Hz as a controller file read back (what the loop and the prediction see)."""

    controller: ControllerFile
    text: str


@pytest.fixture(scope="session")
def paper(paper_design: ControllerDesign) -> PaperController:
    text = json.dumps(controller_document(paper_design), sort_keys=True, indent=2)
    return PaperController(parse_controller_document(text, source="paper-50hz"), text)
