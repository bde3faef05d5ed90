"""Issue 19: actuators in the design model, raised degrees, numerics of 6-state plants, the verdict.

Cases: the paper's aircraft with its [simulator.actuators] lags (elevator 0.05 s, throttle 0.8 s), and
this project's general-aviation case with a slow engine (tests/design/data/ga_slow_engine.toml: the
Navion rigid body, 0.1 s elevator lag, 1 s engine lag with 40 ms transport delay).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from design import polynomials
from design.actuators import Actuator, augment_plant
from design.aircraft_file import builtin_aircraft_path, parse_aircraft, read_aircraft_file
from design.errors import AircraftFileError, DesignError
from design.pipeline import design_controller
from design.statespace import balanced, block_columns, cascade_column, minimal_realization
from design.verification import closed_loop, match_poles

GA = Path(__file__).parent / "data" / "ga_slow_engine.toml"


@pytest.fixture(scope="module")
def ga():
    return read_aircraft_file(GA)


@pytest.fixture(scope="module")
def paper_aircraft():
    return read_aircraft_file(builtin_aircraft_path("paper"))


@pytest.fixture(scope="module")
def paper_with_lags(paper_aircraft):
    return design_controller(paper_aircraft, actuators="in-model", raise_degrees=True)


def test_augmented_plant_is_the_plant_after_its_actuators(paper_aircraft) -> None:
    """H_aug (sI - F_aug)^-1 G_aug = G(s) diag(1/(tau_j s + 1)) at test points (closed form), rtol 1e-12."""
    ac = paper_aircraft
    F, G, H = augment_plant(ac.F, ac.G, ac.H, ac.actuators)
    assert F.shape == (6, 6)
    for s in (0.3 + 0.7j, -0.05 + 2.0j, 4.0 + 9.0j):
        lhs = H @ np.linalg.solve(s * np.eye(6) - F, G)
        rigid = ac.H @ np.linalg.solve(s * np.eye(4) - ac.F, ac.G)
        assert_allclose(lhs, rigid @ np.diag([1 / (0.05 * s + 1), 1 / (0.8 * s + 1)]), rtol=1e-12)


def test_servo_has_unit_dc_gain_and_its_poles() -> None:
    servo = Actuator(name="elevator", kind="servo", natural_frequency_rad_s=30.0, damping=0.7)
    A, B, C = servo.realization()
    assert (C @ np.linalg.solve(-A, B))[0, 0] == pytest.approx(1.0, rel=1e-14)
    assert_allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(servo.poles()), rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"kind": "lag"}, "needs time_constant_s"),
        ({"kind": "lag", "time_constant_s": -1.0}, "must be a finite number > 0"),
        ({"kind": "direct", "damping": 0.5}, "does not apply"),
        ({"kind": "spring"}, "is not one of"),
        ({"delay_s": -0.1}, "delay_s must be"),
    ],
)
def test_bad_actuator_descriptions_are_refused(kwargs, needle) -> None:
    with pytest.raises(DesignError, match=needle):
        Actuator(name="throttle", **kwargs)


def test_too_low_d_says_the_lowest_degree_that_works(paper_aircraft) -> None:
    # With both lags in the model every N_ij gains one degree: d_1 needs 3 (has 2), d_2 needs 4 (has 3).
    with pytest.raises(DesignError, match=r"d_1 \(airspeed\) has degree 2, the lowest that works is 3.*"
                                          r"d_2 \(pitch\) has degree 3, the lowest that works is 4"):
        design_controller(paper_aircraft, actuators="in-model")


def test_paper_with_lags_designs_with_raised_degrees_at_round_off(paper_with_lags) -> None:
    """6-state augmented plant: (6), (11) at round-off, (7) below 1e-11 (measured 1.5e-12), poles at 1e-8.

    No tolerance is loosened: the pipeline's own pole check is 1e-8; the independent eig check here too.
    Fast poles a decade above the elevator lag (20 rad/s): -200 rad/s in d_1 and d_2 (and t_1, t_2).
    """
    d = paper_with_lags
    assert d.actuator_mode == "in-model"
    assert d.plant_F.shape == (6, 6)
    assert d.added_poles == ((-200.0,), (-200.0,))
    for ch in d.channels:
        assert ch.residual_6 < 1e-14 and ch.residual_11 < 1e-14
        assert ch.residual_7 < 1e-11
        assert_allclose(ch.plant.t_shared, [1.0, 200.0], rtol=1e-12)
    A_cl, _ = closed_loop(d.plant_F, d.plant_G, d.plant_H, d.continuous)
    poles = np.linalg.eigvals(A_cl)
    designed = np.concatenate([np.roots(polynomials.multiply(polynomials.deflate(ch.plant.t, ch.plant.t_shared), ch.p))
                               for ch in d.channels])
    left, error = match_poles(poles, np.concatenate([designed, np.linalg.eigvals(d.plant_F)]))
    assert len(left) == 0 and error < 1e-8
    assert np.all(poles.real < -1e-3)  # no spurious pole at 0
    assert d.assessment.stable


def test_balancing_is_a_similarity_even_with_two_integrators() -> None:
    """Regression (issue 19's spurious pole at 0): GA rigid design, d_1 = s(s+.5)(s+2), d_2 = s(s+2)(s+3).

    Its Hankel singular values spread over ~9 decades; the balancing transform used to be applied with
    a formula for T^-1 that is no inverse there, which moved an integrator of K to +1.4e-19 in the loop.
    The balanced K must keep the minimal K's eigenvalues (1e-9 relative to max(1, |lambda|)).
    """
    ac = read_aircraft_file(GA)
    d = design_controller(ac, actuators="ignore")
    from design.pipeline import _controller_columns

    columns = _controller_columns(d.transfer, d.choices, d.channels)
    minimal = minimal_realization(block_columns([cascade_column(n, f) for n, f in columns]))
    bal, hsv = balanced(minimal)
    assert hsv[-1] / hsv[0] < 1e-6  # the hard case
    left, error = match_poles(np.linalg.eigvals(bal.A), np.linalg.eigvals(minimal.A))
    assert len(left) == 0 and error < 1e-9
    assert d.verification.stable and d.verification.pole_match_error < 1e-8


def test_ga_designed_without_the_engine_lag_is_do_not_fly_and_with_it_is_not(ga) -> None:
    """The issue's claim on our own slow-engine case: the rigid design flies unstable, the design with lags does not.

    Measured: designed rigid, the sampled loop with the actuators has spectral radius 1.014 (unstable);
    designed with them (raised degrees, -100 rad/s), 0.99966 (the Navion phugoid, a hidden mode).
    """
    rigid = design_controller(ga, actuators="ignore")
    assert rigid.verification.stable  # the rigid loop itself is fine ...
    assert not rigid.assessment.stable and rigid.assessment.spectral_radius > 1.0  # ... the aircraft is not
    assert rigid.assessment.verdict == "do not fly"
    assert any("unstable" in r for r in rigid.assessment.reasons)
    lagged = design_controller(ga, raise_degrees=True)  # the file's default: actuators in the model
    assert lagged.actuator_mode == "in-model"
    assert lagged.assessment.stable and lagged.assessment.spectral_radius < 1.0
    assert lagged.assessment.verdict != "do not fly"
    assert lagged.verification.pole_match_error < 1e-8
    for ch in lagged.channels:
        assert max(ch.residual_6, ch.residual_7, ch.residual_11) < 1e-12


def test_paper_hidden_phugoid_is_flagged(paper_design) -> None:
    """Paper plant phugoid -0.004513 ± 0.06261j (eig F): zeta 0.0719, time constant 221.6 s; slow and lightly damped."""
    modes = [h for h in paper_design.assessment.hidden_modes if abs(h.pole.imag) > 0.05 and abs(h.pole.imag) < 0.1]
    assert len(modes) == 1
    phugoid = modes[0]
    assert phugoid.damping == pytest.approx(0.0719, abs=5e-4)
    assert phugoid.time_constant_s == pytest.approx(221.6, rel=1e-3)
    assert phugoid.slow and phugoid.lightly_damped
    assert paper_design.assessment.verdict == "fly with care"
    assert any("hidden mode" in r and "lightly damped" in r for r in paper_design.assessment.reasons)


LEGACY = """
[simulator.actuators]
elevator_time_constant_s = 0.05
"""


def _paper_text() -> str:
    return builtin_aircraft_path("paper").read_text(encoding="utf-8")


def test_legacy_simulator_lags_read_as_actuator_lags(paper_aircraft) -> None:
    lags = {a.name: (a.kind, a.time_constant_s) for a in paper_aircraft.actuators}
    assert lags == {"elevator": ("lag", 0.05), "throttle": ("lag", 0.8)}
    assert paper_aircraft.actuators[1].rate_limit_per_s == 0.5 and paper_aircraft.actuators[1].trim == 0.6


def test_an_actuator_described_both_ways_is_refused() -> None:
    text = _paper_text() + '\n[actuators.throttle]\nkind = "lag"\ntime_constant_s = 0.8\n'
    with pytest.raises(AircraftFileError, match=r"actuators\.throttle: the actuator is described twice.*"
                                                r"simulator\.actuators\.throttle_time_constant_s"):
        parse_aircraft(text, source="both.toml")


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ('\n[actuators.rudder]\nkind = "lag"\ntime_constant_s = 0.1\n',
         r"actuators\.rudder: 'rudder' is not an input of the aircraft; allowed: an input name, one of \['elevator'"),
        ('\n[actuators.elevator]\nkind = "lag"\ntime_constant = 0.1\n',
         r"actuators\.elevator\.time_constant: unknown key .*did you mean 'time_constant_s'\?"),
        ('\n[actuators.elevator]\nkind = "servo"\nnatural_frequency_rad_s = 30.0\n',
         r"actuators\.elevator: actuator 'elevator': kind 'servo' needs damping"),
        ('\n[actuators.elevator]\nkind = "spring"\n',
         r"actuators\.elevator\.kind: got 'spring'; allowed: 'direct' or 'lag'"),
    ],
)
def test_actuator_table_mistakes_name_the_key(extra, needle) -> None:
    text = GA.read_text(encoding="utf-8").split("[actuators.elevator]")[0] + extra
    with pytest.raises(AircraftFileError, match=needle):
        parse_aircraft(text, source="bad.toml")


def test_design_actuators_mode_is_checked() -> None:
    text = _paper_text().replace('actuators = "ignore"', 'actuators = "maybe"')
    with pytest.raises(AircraftFileError, match=r"design\.actuators: got 'maybe'; allowed: 'ignore' or 'in-model'"):
        parse_aircraft(text, source="mode.toml")


def test_strict_mode_refuses_a_step_that_saturates_and_a_small_step_passes(paper_aircraft, paper_design) -> None:
    """Paper (rigid design, file's lags): a 1 m/s step needs a throttle rate of 5.4/s (limit 0.5/s); 0.05 m/s not."""
    from design.assessment import AssessmentOptions

    airspeed = paper_design.assessment.authority[0]
    assert airspeed.saturates and airspeed.largest_linear_step_eng == pytest.approx(0.092, rel=0.01)
    with pytest.raises(DesignError, match=r"strict: authority: a 1 m/s airspeed step leaves the linear range"):
        design_controller(paper_aircraft, assessment=AssessmentOptions(strict=True))
    small = design_controller(paper_aircraft, assessment=AssessmentOptions(strict=True, steps_eng=(0.05, 0.01)))
    assert not any(a.saturates for a in small.assessment.authority)


@pytest.mark.parametrize(("key", "value"), [("loop_delay_s", -0.01), ("min_phase_margin_deg", float("nan")),
                                            ("light_damping", True)])
def test_assessment_options_are_validated(key, value) -> None:
    from design.assessment import AssessmentOptions

    with pytest.raises(DesignError, match=f"assessment option {key} must be a finite number >= 0"):
        AssessmentOptions(**{key: value})
