"""Linearizing c172p at 100 KCAS / 4000 ft: the modes match what the nonlinear model flies; validation figures; refusal.

Oracle for the modes: the nonlinear JSBSim model itself. From trim it is given
a short elevator pulse and flown; a damped sinusoid
``A exp(-sigma t) sin(omega_d t + phi) + offset (+ drift t)`` is fitted by
least squares to its pitch rate over the first seconds after the pulse (the
short period) and to its airspeed over the next 150 s (the phugoid), giving
``omega_n = sqrt(sigma^2 + omega_d^2)`` and ``zeta = sigma / omega_n``. The
linear model's eigenvalues must agree: frequencies to 5 %, damping ratios to
0.03 (short period) and 0.02 (phugoid), stated tolerances of a small-amplitude
fit, not tuned.
"""

from __future__ import annotations

import math
from contextlib import ExitStack

import numpy as np
import pytest
from scipy.optimize import least_squares

pytest.importorskip("jsbsim")

from hil.jsbsim import validate
from hil.jsbsim.actuators import ActuatorFit
from hil.jsbsim.condition import FlightCondition, parse_airspeed, parse_altitude
from hil.jsbsim.errors import ValidationError
from hil.jsbsim.models import MessageLog, open_fdm, prepared_model
from hil.jsbsim.trim import trim

CONDITION = FlightCondition(parse_airspeed("100kt"), "indicated", parse_altitude("4000ft"))
PULSE_NORM, PULSE_S = 0.05, 0.2


def _fly_pulse(duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time, pitch rate (rad/s), true airspeed (ft/s) of the nonlinear c172p after an elevator pulse from trim."""
    with prepared_model("c172p") as prepared:
        log = MessageLog()
        fdm = open_fdm(prepared, log)
        trim(fdm, "c172p", CONDITION, log)
        dt = fdm.get_delta_t()
        elevator0 = fdm["fcs/elevator-cmd-norm"]
        steps = round(duration_s / dt)
        t, q, v = np.empty(steps), np.empty(steps), np.empty(steps)
        for k in range(steps):
            fdm["fcs/elevator-cmd-norm"] = elevator0 + (PULSE_NORM if k * dt < PULSE_S else 0.0)
            fdm.run()
            t[k], q[k], v[k] = (k + 1) * dt, fdm["velocities/q-rad_sec"], fdm["velocities/vt-fps"]
    return t, q, v


def _fit_damped(t: np.ndarray, y: np.ndarray, omega_guess: float, *, drift: bool) -> tuple[float, float]:
    """``(omega_n, zeta)`` of the damped sinusoid fitted to ``y(t)``."""
    t = t - t[0]

    def model(p: np.ndarray) -> np.ndarray:
        amp, sigma, omega_d, phase, offset, slope = p
        return amp * np.exp(-sigma * t) * np.sin(omega_d * t + phase) + offset + (slope * t if drift else 0.0)

    scale = float(np.max(np.abs(y - y.mean())))
    best = None
    for phase in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2):
        start = [scale, 0.3 * omega_guess, omega_guess, phase, float(y.mean()), 0.0]
        lower = [-np.inf, 0.0, 0.2 * omega_guess, -np.inf, -np.inf, -np.inf]
        upper = [np.inf, 5.0 * omega_guess, 5.0 * omega_guess, np.inf, np.inf, np.inf]
        fit = least_squares(lambda p: model(p) - y, start, bounds=(lower, upper))
        if best is None or fit.cost < best.cost:
            best = fit
    _, sigma, omega_d, *_ = best.x
    omega_n = math.hypot(sigma, omega_d)
    return omega_n, sigma / omega_n


@pytest.mark.slow
def test_short_period_and_phugoid_match_the_nonlinear_model(c172p_linearization):
    modes = {m.name: m for m in c172p_linearization.model.modes()}
    sp, ph = modes["short period"], modes["phugoid"]
    t, q, v = _fly_pulse(160.0)
    window = (t > PULSE_S + 0.05) & (t < PULSE_S + 2.5)
    sp_wn, sp_zeta = _fit_damped(t[window], q[window], sp.natural_frequency_rad_s, drift=True)
    window = t > 8.0
    ph_wn, ph_zeta = _fit_damped(t[window], v[window], ph.natural_frequency_rad_s, drift=False)
    print(
        f"short period: linear {sp.natural_frequency_rad_s:.4f} rad/s zeta {sp.damping_ratio:.4f}; "
        f"nonlinear fit {sp_wn:.4f} rad/s zeta {sp_zeta:.4f}"
    )
    print(
        f"phugoid: linear {ph.natural_frequency_rad_s:.4f} rad/s zeta {ph.damping_ratio:.4f}; "
        f"nonlinear fit {ph_wn:.4f} rad/s zeta {ph_zeta:.4f}"
    )
    assert sp.natural_frequency_rad_s == pytest.approx(sp_wn, rel=0.05)
    assert sp.damping_ratio == pytest.approx(sp_zeta, abs=0.03)
    assert ph.natural_frequency_rad_s == pytest.approx(ph_wn, rel=0.05)
    assert ph.damping_ratio == pytest.approx(ph_zeta, abs=0.02)


@pytest.mark.slow
def test_validation_figures_are_under_ten_percent(c172p_linearization):
    figures = {c.experiment.name: c.error_pct for c in c172p_linearization.comparisons}
    print(figures)
    assert len(figures) == 2
    for errors in figures.values():
        for name in validate.CHECKED:
            assert 0.0 < errors[name] <= 10.0
    peaks = {c.experiment.name: c.peak for c in c172p_linearization.comparisons}
    assert all(p["airspeed"] > 0.05 and p["pitch"] > 0.005 for p in peaks.values()), "the experiments move both outputs"


@pytest.mark.slow
def test_the_engine_lag_is_measured_and_the_validation_refuses_a_model_without_it(c172p_linearization):
    lin = c172p_linearization
    assert lin.engine.kind == "first_order" and 0.3 < lin.engine.time_constant_s < 3.0
    assert lin.elevator.kind == "direct"
    no_lag = ActuatorFit("throttle", "direct", 0.0, 0.0, 0.0, lin.engine.gain, 0.0, "test: lag removed")

    def fresh():
        prepared = stack.enter_context(prepared_model("c172p"))
        log = MessageLog()
        fdm = open_fdm(prepared, log)
        trim(fdm, "c172p", CONDITION, log)
        return fdm

    with ExitStack() as stack:
        step = validate.throttle_step(lin.dt_s, horizon_s=6.0)
        with_lag = validate.compare(lin.model, (lin.elevator, lin.engine), step, "indicated", fresh)
        without = validate.compare(lin.model, (lin.elevator, no_lag), step, "indicated", fresh)
    print(with_lag.error_pct, without.error_pct)
    assert without.error_pct["airspeed"] > 2 * with_lag.error_pct["airspeed"]
    with pytest.raises(ValidationError) as info:
        validate.check([without], model="c172p", max_error_pct=with_lag.error_pct["airspeed"] * 1.5)
    message = str(info.value)
    assert "does not match the nonlinear model" in message and "throttle step" in message and "airspeed" in message
