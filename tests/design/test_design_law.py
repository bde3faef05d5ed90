"""The control law: linear when unsaturated, bumpless, rate/position limited, windup-safe."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from design.discretize import zoh
from design.errors import DesignError
from design.law import ControlLaw
from design.prediction import simulate_sampled_loop


def _law(controller, **kw) -> ControlLaw:
    return ControlLaw(
        A=controller.A,
        B=controller.B,
        C=controller.C,
        D=controller.D,
        dt_s=controller.dt_s,
        input_per_model_unit=[s.per_model_unit for s in controller.inputs],
        output_trim=[s.trim for s in controller.outputs],
        output_per_model_unit=[s.per_model_unit for s in controller.outputs],
        output_min=[kw.pop("lo", s.min) for s in controller.outputs],
        output_max=[s.max for s in controller.outputs],
        output_rate_limit_per_s=kw.pop("rates", [s.rate_limit_per_s for s in controller.outputs]),
        **kw,
    )


def _fly_linear(controller, law, setpoints_eng, steps):
    """The law against the controller file's plant (ZOH), engineering units in and out."""
    Phi, Gam = zoh(controller.plant_F, controller.plant_G, controller.dt_s)
    trim_y = np.array([s.trim for s in controller.inputs])
    scale_y = np.array([s.per_model_unit for s in controller.inputs])
    trim_u = np.array([s.trim for s in controller.outputs])
    scale_u = np.array([s.per_model_unit for s in controller.outputs])
    x = np.zeros(controller.plant_F.shape[0])
    ys, us, sat = [], [], []
    for k in range(steps):
        y = trim_y + scale_y * (controller.plant_H @ x)
        step = law.step(law.error_model(setpoints_eng[k], y))
        u_model = (np.array(step.command) - trim_u) / scale_u
        x = Phi @ x + Gam @ u_model
        ys.append(y)
        us.append(step.command)
        sat.append(step.saturated)
    return np.array(ys), np.array(us), np.array(sat)


def test_unsaturated_law_is_the_controller_file_in_deviation_form(paper) -> None:
    # Source: design.prediction.simulate_sampled_loop (same discrete controller, same plant); small steps stay
    # inside every limit, so the two must agree to round-off.
    c = paper.controller
    steps = 1500
    sp = np.tile([201.0, 0.04], (steps, 1))
    sp[100:, 0] += 0.05
    sp[700:, 1] += 0.005
    law = _law(c)
    ys, us, sat = _fly_linear(c, law, sp, steps)
    assert not sat.any()
    r_model = (sp - [201.0, 0.04]) / [201.0, 1.0]
    pred = simulate_sampled_loop(c, r_model)
    assert_allclose((ys - [201.0, 0.04]) / [201.0, 1.0], pred.y_model, rtol=0, atol=1e-12)
    assert_allclose(us - [-0.02, 0.6], pred.u_model, rtol=0, atol=1e-12)


def test_bumpless_engage_first_command_equals_the_actuator_position(paper) -> None:
    law = _law(paper.controller)
    error = law.error_model([203.0, 0.07], [201.5, 0.03])
    now = [0.05, 0.4]
    law.engage(error, now)
    step = law.step(error)
    assert_allclose(step.unlimited, now, atol=1e-12)
    assert step.command == pytest.approx(tuple(now), abs=1e-12)


def test_rate_and_position_limits_hold(paper) -> None:
    c = paper.controller
    law = _law(c)
    big = law.error_model([260.0, 0.5], [201.0, 0.04])
    previous = np.array(law.last_command)
    for _ in range(200):
        step = law.step(big)
        command = np.array(step.command)
        rates = np.abs(command - previous) / c.dt_s
        assert np.all(rates <= np.array([1.0, 0.5]) * (1 + 1e-9))
        assert np.all(command >= [-0.35, 0.0]) and np.all(command <= [0.35, 1.0])
        previous = command
    assert any(step.saturated)


def _saturate_then_release(c, method: str):
    steps = int(120 / c.dt_s)
    sp = np.tile([201.0, 0.04], (steps, 1))
    release = int(30 / c.dt_s)
    sp[:release, 0] += 30.0
    ys, _us, sat = _fly_linear(c, _law(c, anti_windup=method), sp, steps)
    gained = ys[release, 0] - 201.0
    after = ys[release:, 0] - 201.0
    return sat[:release, 1].mean(), gained, after, ys


def test_long_saturation_ends_without_windup(paper) -> None:
    # An unreachable airspeed setpoint (+30 m/s: throttle pinned at full) for 30 s, then back to trim.
    # Bound (docs/flying.md, "Control law"): after the release the airspeed rises by at most 2 % of the speed gained
    # while saturated, and undershoots trim by at most 10 % of it; pitch stays decoupled.
    c = paper.controller
    saturated, gained, after, ys = _saturate_then_release(c, "conditioning")
    assert saturated > 0.9
    assert gained > 5.0
    assert after.max() - gained <= 0.02 * gained
    assert -after.min() <= 0.10 * gained
    assert np.abs(ys[:, 1] - 0.04).max() < 1e-3


def test_without_anti_windup_the_same_saturation_winds_up(paper) -> None:
    # The same flight with anti_windup = "none": the integrating modes wind up and the airspeed overshoots
    # well past where it was at the release, which is what the conditioning prevents.
    c = paper.controller
    _, gained_none, after_none, _ = _saturate_then_release(c, "none")
    _, gained, after, _ = _saturate_then_release(c, "conditioning")
    windup_none = max(after_none.max() - gained_none, -after_none.min())
    windup = max(after.max() - gained, -after.min())
    assert windup_none > 0.10 * gained_none
    assert windup_none > 3.0 * windup


def test_gain_making_the_saturated_controller_unstable_is_refused() -> None:
    # A = 1 integrator with D = diag(0.1, 1): A - B D^-1 C = 1 - 10 = -9, spectral radius 9.
    with pytest.raises(DesignError, match="spectral radius"):
        ControlLaw(
            A=np.array([[1.0]]),
            B=np.array([[1.0, 0.0]]),
            C=np.array([[1.0], [0.0]]),
            D=np.array([[0.1, 0.0], [0.0, 1.0]]),
            dt_s=0.02,
            input_per_model_unit=[1.0, 1.0],
            output_trim=[0.0, 0.0],
            output_per_model_unit=[1.0, 1.0],
            output_min=[-1.0, -1.0],
            output_max=[1.0, 1.0],
            output_rate_limit_per_s=[None, None],
        )


def test_output_then_update_is_the_step_and_update_needs_an_output(paper) -> None:
    # The runner sends the command between output() and update(); that split must not change the law.
    c = paper.controller
    whole, split = _law(c), _law(c)
    rng = np.random.default_rng(3)
    for k in range(400):
        setpoint = [201.0 + (30.0 if 100 <= k < 250 else 0.0), 0.04]  # long enough to saturate the throttle
        measured = [201.0 + rng.normal(0, 0.5), 0.04 + rng.normal(0, 0.01)]
        a = whole.step(whole.error_model(setpoint, measured))
        b = split.output(split.error_model(setpoint, measured))
        assert split.last_command == b.command  # the rate limit of the next tick starts from what was sent
        split.update()
        assert (a.command, a.unlimited, a.saturated) == (b.command, b.unlimited, b.saturated)
        assert np.array_equal(whole.state, split.state)
    assert any(a.saturated)
    with pytest.raises(RuntimeError, match="without an output"):
        split.update()


def test_hold_and_engage_drop_a_pending_update(paper) -> None:
    law = _law(paper.controller)
    error = law.error_model([205.0, 0.06], [201.0, 0.04])
    law.output(error)
    law.hold([-0.02, 0.6])
    with pytest.raises(RuntimeError):
        law.update()
    law.output(error)
    law.engage(error, [0.01, 0.5])
    assert law.step(error).command == pytest.approx((0.01, 0.5), abs=1e-12)


def test_the_two_by_two_law_written_out_is_the_general_law_bit_for_bit(paper) -> None:
    # The airspeed/pitch law takes a loop-free path (it runs between a measurement and its command); forcing the
    # general path on an identical law must give the same numbers exactly, through saturation.
    c = paper.controller
    fast, general = _law(c), _law(c)
    general._two = False
    rng = np.random.default_rng(11)
    saturated = 0
    for k in range(400):
        setpoint = [201.0 + (30.0 if 100 <= k < 250 else 0.0), 0.04 + (0.05 if 300 <= k < 320 else 0.0)]
        measured = [201.0 + rng.normal(0, 0.5), 0.04 + rng.normal(0, 0.01)]
        e_fast, e_general = fast.error_model(setpoint, measured), general.error_model(setpoint, measured)
        assert e_fast == e_general
        a, b = fast.step(e_fast), general.step(e_general)
        assert a == b
        assert np.array_equal(fast.state, general.state)
        saturated += any(a.saturated)
    assert 0 < saturated < 400
