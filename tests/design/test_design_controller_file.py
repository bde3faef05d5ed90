"""The controller file (contract 2): write, read back, hash, refusals; the sampled-loop prediction."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from design.controller_file import (
    FORMAT,
    FORMAT_VERSION,
    content_hash,
    controller_document,
    parse_controller_document,
    read_controller_file,
    write_controller_file,
)
from design.errors import ControllerFileError, DesignError
from design.prediction import simulate_sampled_loop


@pytest.fixture(scope="module")
def paper_document(paper_design) -> dict:
    return controller_document(paper_design)


def test_write_then_read_gives_the_same_controller(tmp_path: Path, paper_design, paper_document) -> None:
    path = write_controller_file(tmp_path / "controller.json", paper_document)
    loaded = read_controller_file(path)
    assert loaded.sha256 == paper_document["sha256"] == content_hash(json.loads(path.read_text()))
    assert loaded.format_version == FORMAT_VERSION and loaded.document["format"] == FORMAT
    assert loaded.rate_hz == 50.0 and loaded.dt_s == pytest.approx(0.02)
    for ours, theirs in ((loaded.A, paper_design.discrete.A), (loaded.D, paper_design.discrete.D),
                         (loaded.Ac, paper_design.continuous.A), (loaded.Bc, paper_design.continuous.B)):
        assert np.array_equal(ours, theirs)  # JSON floats round-trip exactly
    assert not loaded.A.flags.writeable
    assert [s.name for s in loaded.inputs] == ["airspeed", "pitch"]
    assert [s.name for s in loaded.outputs] == ["elevator", "throttle"]
    assert loaded.outputs[0].rate_limit_per_s == paper_design.aircraft.inputs[0].rate_limit_per_s
    assert np.array_equal(loaded.plant_F, paper_design.aircraft.F)
    assert loaded.aircraft_name == "paper-1985"


def test_existing_file_is_not_overwritten_unless_asked(tmp_path: Path, paper_document) -> None:
    path = tmp_path / "controller.json"
    path.write_text("keep me")
    with pytest.raises(ControllerFileError, match="exists; pass overwrite=True"):
        write_controller_file(path, paper_document)
    assert path.read_text() == "keep me"
    write_controller_file(path, paper_document, overwrite=True)
    assert read_controller_file(path).sha256 == paper_document["sha256"]


def _edited(document: dict, edit) -> str:
    doc = json.loads(json.dumps(document))
    edit(doc)
    return json.dumps(doc)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda d: d["discrete"]["A"][0].__setitem__(0, 0.5), r"sha256: file says .* but its content hashes to"),
        (lambda d: d.__setitem__("format_version", 3), r"format_version: got 3, this software reads \[1, 2\]"),
        (lambda d: d.__setitem__("format", "other"), r"format: got 'other'"),
        (lambda d: d.pop("sha256"), r"sha256: missing"),
    ],
    ids=["edited matrix", "version", "format", "no hash"],
)
def test_damaged_or_foreign_documents_are_refused(paper_document, edit, needle) -> None:
    with pytest.raises(ControllerFileError, match=needle):
        parse_controller_document(_edited(paper_document, edit), source="x.json")


def test_rehashed_document_with_a_wrong_shape_is_refused(paper_document) -> None:
    def edit(d):
        d["discrete"]["B"] = d["discrete"]["B"][:-1]
        d["sha256"] = content_hash(d)

    with pytest.raises(ControllerFileError, match=r"x.json: discrete.B: shape 7x2; allowed: a 8x2 matrix") as caught:
        parse_controller_document(_edited(paper_document, edit), source="x.json")
    assert (caught.value.file, caught.value.key, caught.value.allowed) == ("x.json", "discrete.B", "a 8x2 matrix")


def test_not_json_is_refused() -> None:
    with pytest.raises(ControllerFileError, match=r"x\.json: not valid JSON"):
        parse_controller_document("{", source="x.json")


def test_sampled_loop_obeys_the_tick_equations(tmp_path: Path, paper_document) -> None:
    """Tick 0 from rest: y = 0, e = r, u = D r; the controller and plant updates follow the contract."""
    controller = read_controller_file(write_controller_file(tmp_path / "c.json", paper_document))
    r = np.tile([0.01, 0.05], (3, 1))
    resp = simulate_sampled_loop(controller, r)
    assert_allclose(resp.y_model[0], 0.0)
    assert_allclose(resp.u_model[0], controller.D @ r[0])
    z1 = controller.B @ r[0]
    assert_allclose(resp.u_model[1], controller.C @ z1 + controller.D @ resp.e_model[1], rtol=1e-12)
    assert_allclose(resp.e_model, r - resp.y_model)


@pytest.mark.parametrize(("rate_hz", "overshoot_points"), [(50.0, 2.0), (400.0, 0.3)])
def test_sampled_loop_converges_to_the_continuous_design(tmp_path: Path, paper_design, rate_hz, overshoot_points) -> None:
    """Pitch step: the sampled loop's final value matches the continuous prediction to 1 %; its overshoot
    exceeds it by the zero-order hold's half-sample delay (about 1.3 points at 50 Hz for this 3 rad/s loop),
    shrinking with the rate."""
    from design.pipeline import design_controller

    design = design_controller(paper_design.aircraft, rate_hz=rate_hz)
    controller = read_controller_file(write_controller_file(tmp_path / "c.json", controller_document(design)))
    step = paper_design.verification.step[1]
    r = np.zeros((int(step.horizon_s / controller.dt_s), 2))
    r[:, 1] = 1.0
    resp = simulate_sampled_loop(controller, r)
    y = resp.y_model[:, 1]
    assert y[-1] == pytest.approx(step.final, rel=1e-2)
    assert 100.0 * (np.max(y) - y[-1]) / y[-1] == pytest.approx(step.overshoot_pct, abs=overshoot_points)
    assert np.max(np.abs(resp.y_model[:, 0])) < 1e-5  # decoupled up to the Tustin approximation


def test_output_disturbance_and_initial_state_enter_the_loop(tmp_path: Path, paper_document) -> None:
    controller = read_controller_file(write_controller_file(tmp_path / "c.json", paper_document))
    steps = 200
    w = np.zeros((steps, 2))
    w[:, 0] = 0.01
    disturbed = simulate_sampled_loop(controller, np.zeros((steps, 2)), output_disturbance_model=w)
    assert_allclose(disturbed.e_model[0], [-0.01, 0.0])
    x0 = np.array([0.0, 0.0, 0.0, 0.02])
    from_x0 = simulate_sampled_loop(controller, np.zeros((steps, 2)), x0_plant=x0)
    assert_allclose(from_x0.y_model[0], [0.0, 0.02])
    with pytest.raises(DesignError, match=r"setpoints_model: shape \(5,\), expected \(N, 2\)"):
        simulate_sampled_loop(controller, np.zeros(5))


def test_version_1_files_still_read(paper_document) -> None:
    """A file as version 1 wrote it (no actuators, no assessment, no design.actuators) reads, without them."""
    doc = json.loads(json.dumps(paper_document))
    for key in ("actuators", "assessment", "sha256"):
        doc.pop(key)
    for key in ("actuators", "added_poles"):
        doc["design"].pop(key)
    doc["format_version"] = 1
    doc["sha256"] = content_hash(doc)
    old = parse_controller_document(json.dumps(doc), source="v1.json")
    assert old.format_version == 1 and old.actuators == () and old.verdict is None
    assert np.array_equal(old.A, parse_controller_document(json.dumps(paper_document), source="v2.json").A)


def test_version_2_carries_the_actuators_the_verdict_and_the_assessment(paper_document) -> None:
    new = parse_controller_document(json.dumps(paper_document), source="v2.json")
    assert new.format_version == 2
    assert [(a.name, a.kind, a.time_constant_s) for a in new.actuators] == [("elevator", "lag", 0.05), ("throttle", "lag", 0.8)]
    assert new.actuators[0].rate_limit_per_s == 1.0 and new.actuators[1].max == 1.0
    assert new.verdict == paper_document["assessment"]["verdict"] == "fly with care"
    assert paper_document["design"]["actuators"] == "ignore"  # the paper's rigid-body design, as the file says
    margins = paper_document["assessment"]["margins"]
    assert {(m["where"], m["channel"]) for m in margins} == {("input", "elevator"), ("input", "throttle"),
                                                          ("output", "airspeed"), ("output", "pitch")}
