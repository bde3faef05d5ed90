"""Margins of the sampled loop with the actuators against python-control and against the loop itself.

Sources: python-control 0.10 ``stability_margins`` on the same loop-at-a-time transfer built with its
own interconnection (``feedback``, series, discrete ``ss``), and the closed-loop spectral radius with a
gain or a delay just inside / just outside the computed margin.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from design.actuators import Actuator
from design.loop import closed_loop_matrix, sampled_plant, spectral_radius
from design.margins import loop_grid, loop_margins
from design.statespace import StateSpace


def _ct(sys: StateSpace, dt: float) -> control.StateSpace:
    return control.ss(sys.A, sys.B, sys.C, sys.D, dt)


def _loop_at_a_time_control(P: StateSpace, K: StateSpace, dt: float, at: str, j: int) -> control.StateSpace:
    """l_j = L_jj - L_jo (1 + L_oo)^-1 L_oj with python-control's own algebra (2x2 loop)."""
    L = _ct(K, dt) * _ct(P, dt) if at == "input" else _ct(P, dt) * _ct(K, dt)
    o = 1 - j
    return L[j, j] - L[j, o] * control.feedback(1, L[o, o]) * L[o, j]


@pytest.mark.parametrize("at", ["input", "output"])
@pytest.mark.parametrize("channel", [0, 1])
def test_margins_agree_with_python_control(paper_design, at, channel) -> None:
    """Paper design, sampled at 50 Hz with its actuator lags: GM, PM and crossovers to 1 %."""
    d = paper_design
    ac = d.aircraft
    P = sampled_plant(ac.F, ac.G, ac.H, ac.actuators, d.dt_s)
    mine = loop_margins(loop_grid(P, d.discrete, d.dt_s), at=at, channel=channel, name="x")
    # python-control's polynomial method for discrete systems forms num/den of this order-20 interconnection
    # (hidden modes cancelling to round-off) and finds spurious crossings (GM = 1.003); its frequency-response
    # method on the same interconnection, evaluated by python-control on a dense grid, is used instead.
    omega = np.logspace(-4, math.log10(math.pi / d.dt_s * 0.999), 3000)
    response = control.frd(_loop_at_a_time_control(P, d.discrete, d.dt_s, at, channel), omega)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(response)
    assert mine.gain_margin == pytest.approx(gm, rel=0.01)
    assert mine.phase_margin_deg == pytest.approx(pm, rel=0.01)
    assert mine.phase_crossover_rad_s == pytest.approx(wpc, rel=0.01)
    assert mine.gain_crossover_rad_s == pytest.approx(wgc, rel=0.01)


def _radius_with_input_delay(ac, d, j: int, delay_s: float) -> float:
    actuators = list(ac.actuators)
    a = actuators[j]
    actuators[j] = Actuator(name=a.name, kind=a.kind, time_constant_s=a.time_constant_s, delay_s=a.delay_s + delay_s,
                            rate_limit_per_s=a.rate_limit_per_s, min=a.min, max=a.max, trim=a.trim)
    return spectral_radius(closed_loop_matrix(sampled_plant(ac.F, ac.G, ac.H, actuators, d.dt_s), d.discrete))


def test_delay_margin_is_where_the_loop_goes_unstable(paper_design) -> None:
    """Elevator loop (smallest delay margin, ~0.25 s): 3 % less delay on that input is stable, 3 % more is not.

    The extra delay is modelled exactly in the sampled plant (split zero-order hold), an independent
    computation of what the margin predicts.
    """
    d = paper_design
    ac = d.aircraft
    P = sampled_plant(ac.F, ac.G, ac.H, ac.actuators, d.dt_s)
    m = loop_margins(loop_grid(P, d.discrete, d.dt_s), at="input", channel=0, name="elevator")
    assert 0.1 < m.delay_margin_s < 1.0
    assert _radius_with_input_delay(ac, d, 0, 0.97 * m.delay_margin_s) < 1.0
    assert _radius_with_input_delay(ac, d, 0, 1.03 * m.delay_margin_s) > 1.0
    assert m.delay_margin_ticks == pytest.approx(m.delay_margin_s / d.dt_s)


def test_loop_delay_is_subtracted_and_shown(paper_design) -> None:
    d = paper_design
    ac = d.aircraft
    grid = loop_grid(sampled_plant(ac.F, ac.G, ac.H, ac.actuators, d.dt_s), d.discrete, d.dt_s)
    m = loop_margins(grid, at="input", channel=0, name="elevator", loop_delay_s=0.03)
    assert m.loop_delay_s == 0.03
    assert m.delay_margin_left_s == pytest.approx(m.delay_margin_s - 0.03, abs=1e-15)
    assert m.delay_margin_left_ticks == pytest.approx(m.delay_margin_left_s / d.dt_s)


def test_one_tick_delay_in_the_sampled_plant_is_a_shift() -> None:
    """A 1-tick input delay: y of the delayed plant at k+1 equals y of the plain plant at k (exact ZOH)."""
    F = np.array([[-0.5, 1.0], [0.0, -2.0]])
    G = np.array([[0.0], [1.0]])
    H = np.array([[1.0, 0.0]])
    dt = 0.02
    plain = sampled_plant(F, G, H, [Actuator(name="u")], dt)
    delayed = sampled_plant(F, G, H, [Actuator(name="u", delay_s=dt)], dt)
    half = sampled_plant(F, G, H, [Actuator(name="u", delay_s=0.5 * dt)], dt)
    u = np.sin(0.3 * np.arange(50))

    def run(sys):
        x = np.zeros(sys.order)
        out = []
        for v in u:
            out.append((sys.C @ x)[0])
            x = sys.A @ x + sys.B[:, 0] * v
        return np.array(out)

    y, y1, yh = run(plain), run(delayed), run(half)
    np.testing.assert_allclose(y1[1:], y[:-1], atol=1e-15)
    assert delayed.order == plain.order + 1 and half.order == plain.order + 1
    # Half a tick: the same plant sampled at dt/2 with the input held two fine ticks and delayed one.
    fine = sampled_plant(F, G, H, [Actuator(name="u", delay_s=0.5 * dt)], 0.5 * dt)
    u_fine = np.repeat(u, 2)
    x = np.zeros(fine.order)
    y_fine = []
    for v in u_fine:
        y_fine.append((fine.C @ x)[0])
        x = fine.A @ x + fine.B[:, 0] * v
    np.testing.assert_allclose(yh, np.array(y_fine)[::2], rtol=1e-12, atol=1e-15)


def test_disk_margin_of_a_siso_loop_is_the_distance_formula() -> None:
    """SISO: alpha = 2 / max|(1 - l)/(1 + l)| (Seiler et al. 2020, skew 0); brute-force over a fine grid."""
    from design.margins import disk_margin

    dt = 0.02
    P = sampled_plant(np.array([[-1.0]]), np.array([[2.0]]), np.array([[1.0]]), [Actuator(name="u", kind="lag",
                      time_constant_s=0.2)], dt)
    K = StateSpace(A=np.array([[1.0]]), B=np.array([[dt]]), C=np.array([[1.5]]), D=np.array([[0.8]]))
    dm = disk_margin(loop_grid(P, K, dt), at="input")
    w = np.linspace(1e-4, math.pi / dt, 6000)
    loop = np.array([(K.frequency_response(z) @ P.frequency_response(z))[0, 0] for z in np.exp(1j * w * dt)])
    brute = 2.0 / np.max(np.abs((1 - loop) / (1 + loop)))  # a grid peak is below the true one: brute >= alpha
    assert dm.alpha <= brute * (1 + 1e-12)
    assert dm.alpha == pytest.approx(brute, rel=1e-3)


def test_two_by_two_structured_norm_is_the_best_diagonal_scaling() -> None:
    """Closed form of inf_d sigma_max(diag(d,1) M diag(1/d,1)) against a numerical search over log d."""
    import scipy.optimize

    from design.margins import structured_norm

    rng = np.random.default_rng(19)
    for _ in range(20):
        M = rng.normal(size=(2, 2)) + 1j * rng.normal(size=(2, 2))
        M[0, 1] *= 10.0 ** rng.uniform(-3, 3)

        def scaled(logd: float, M: np.ndarray = M) -> float:
            D = np.diag([np.exp(logd), 1.0])
            return float(np.linalg.norm(D @ M @ np.linalg.inv(D), 2))

        best = scipy.optimize.minimize_scalar(scaled, bounds=(-20, 20), method="bounded", options={"xatol": 1e-10})
        assert structured_norm(M[None])[0] == pytest.approx(best.fun, rel=1e-7)
        assert structured_norm(M[None])[0] <= np.linalg.norm(M, 2) * (1 + 1e-12)
