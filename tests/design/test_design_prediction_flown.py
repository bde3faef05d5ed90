"""The prediction as flown: the law's own code against the sampled plant with the actuators (issue 19)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from design.aircraft_file import read_aircraft_file
from design.controller_file import controller_document, parse_controller_document
from design.loop import closed_loop_matrix, sampled_plant
from design.pipeline import design_controller
from design.prediction import FLOWN_LABEL, IDEAL_LABEL, simulate_flown_loop, simulate_sampled_loop

GA = Path(__file__).parent / "data" / "ga_slow_engine.toml"


def _file(design):
    return parse_controller_document(json.dumps(controller_document(design)), source="mem.json")


@pytest.fixture(scope="module")
def ga_lagged():
    design = design_controller(read_aircraft_file(GA), raise_degrees=True)
    return design, _file(design)


def _linear_with_actuators(c, r_model):
    """Independent: the loop matrices of design.loop stepped directly (no law, no limits)."""
    P = sampled_plant(c.plant_F, c.plant_G, c.plant_H, c.actuators, c.dt_s)
    from design.statespace import StateSpace

    K = StateSpace(A=c.A, B=c.B, C=c.C, D=c.D)
    M = closed_loop_matrix(P, K)
    s = np.zeros(M.shape[0])
    ys = []
    for r in r_model:
        ys.append(P.C @ s[:P.order])
        s = M @ s + np.concatenate([P.B @ K.D @ r, K.B @ r])
    return np.array(ys)


def test_unsaturated_flown_loop_is_the_linear_loop_with_actuators_and_not_the_ideal_one(paper) -> None:
    # The paper's rigid-body controller with the file's lags (0.05 s, 0.8 s); steps small enough for every limit.
    c = paper.controller
    steps = 1500
    r = np.zeros((steps, 2))
    r[100:, 0] = 0.02 / 201.0
    r[700:, 1] = 0.0005
    flown = simulate_flown_loop(c, r)
    assert not flown.saturated.any()
    np.testing.assert_allclose(flown.response.y_model, _linear_with_actuators(c, r), rtol=0, atol=1e-12)
    ideal = simulate_sampled_loop(c, r)
    assert np.max(np.abs(ideal.y_model[:, 1] - flown.response.y_model[:, 1])) > 0.05 * 0.0005  # the lags show
    assert "ideal (paper)" in IDEAL_LABEL and flown.label == FLOWN_LABEL


def test_authority_peak_is_the_flown_prediction_peak(ga_lagged) -> None:
    """Issue 19: the authority check's peak equals the predicted response's peak actuator value (linear range)."""
    design, c = ga_lagged
    auth = design.assessment.authority[1]  # pitch
    step = 0.5 * auth.largest_linear_step_eng
    r = np.zeros((auth.ticks, 2))
    r[:, 1] = step / c.inputs[1].per_model_unit
    flown = simulate_flown_loop(c, r)
    assert not flown.saturated.any()
    scale = step / auth.step_eng
    for j, demand in enumerate(auth.demands):
        u_eng = flown.response.u_model[:, j] * c.outputs[j].per_model_unit
        assert max(0.0, u_eng.max()) == pytest.approx(scale * demand.peak_up, rel=1e-9, abs=1e-15)
        assert max(0.0, -u_eng.min()) == pytest.approx(scale * demand.peak_down, rel=1e-9, abs=1e-15)


def test_saturating_step_stays_inside_the_limits_and_says_so(ga_lagged) -> None:
    _, c = ga_lagged
    r = np.zeros((1500, 2))
    r[:, 0] = 5.0 / c.inputs[0].per_model_unit  # 5 m/s: far past the engine's linear range
    flown = simulate_flown_loop(c, r, loop_delay_s=0.02)
    assert flown.saturated[:, 1].any()
    u = flown.response.u_model * [s.per_model_unit for s in c.outputs] + [s.trim for s in c.outputs]
    lo, hi = np.array([s.min for s in c.outputs]), np.array([s.max for s in c.outputs])
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    rates = np.abs(np.diff(np.vstack([[s.trim for s in c.outputs], u]), axis=0)) / c.dt_s
    assert np.all(rates <= np.array([s.rate_limit_per_s for s in c.outputs]) * (1 + 1e-9))
