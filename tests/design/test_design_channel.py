"""Per-channel optimal design: residuals of (6), (7), (8), (11); p_i against an independent LQR; J* (20).

Reference values come from independent computations named in each table:
an LQR solved with ``scipy.linalg.solve_continuous_are`` and with
python-control's ``lqr`` on a state-space realization of the channel.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose

from design import polynomials
from design.channel import design_channel, h2_norm_squared, solve_diophantine, spectral_factor
from design.decoupling import ChannelPlant
from design.errors import DesignError


def _plant(psi, m, t, q) -> ChannelPlant:
    return ChannelPlant(output="y", psi=np.array(psi, float), m=np.array(m, float), t=np.array(t, float), q=q,
                        cancelled=np.ones(1))


# (case, psi, m, t, q, source of the case)
EXTRA_CHANNELS = [
    ("double integrator", [1, 0, 0], [1.0], [1, 1], 4.0, "LQR"),
    ("unstable first order", [1, -2.0], [3.0], [1.0], 1.0, "p = s + sqrt(4 + 9) (closed form)"),
    ("lightly damped, zero", [1, 0.2, 4, 0.0], [0.5, 1.0], [1, 3, 2], 25.0, "LQR"),
    ("non-monic psi", [2.0, 3.0, 1.0], [0.7], [1.0, 0.5], 3.0, "LQR"),
]


def _all_channels(designs) -> list[tuple[str, ChannelPlant]]:
    cases = []
    for name in designs:
        for i, ch in enumerate(designs[name].channels):
            cases.append((f"{name} channel {i + 1}", ch.plant))
    for case, psi, m, t, q, _ in EXTRA_CHANNELS:
        cases.append((case, _plant(psi, m, t, q)))
    return cases


def _realization(plant: ChannelPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observable canonical form of y = (m/psi) u + (t/psi) e0: A, B_u, B_e, C (independent of design/)."""
    psi = np.asarray(plant.psi) / plant.psi[0]
    n = len(psi) - 1
    A = np.zeros((n, n))
    A[:, 0] = -psi[1:]
    A[:-1, 1:] = np.eye(n - 1)
    def col(p):
        p = np.asarray(p, float) / plant.psi[0]
        return np.concatenate([np.zeros(n - len(p)), p])[:, None]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, col(plant.m), col(plant.t), C


def test_residuals_of_6_7_8_11_vanish(designs) -> None:
    for case, plant in _all_channels(designs):
        ch = design_channel(plant)
        for eq, value in (("(6)", ch.residual_6), ("(7)", ch.residual_7), ("(8)", ch.residual_8), ("(11)", ch.residual_11)):
            assert value < 1e-9, f"{case}: residual of {eq} is {value:.3g}"
        assert polynomials.is_hurwitz(ch.p), case
        assert polynomials.degree(ch.p) == polynomials.degree(plant.psi), case
        assert polynomials.degree(ch.a) < polynomials.degree(plant.psi), f"{case}: (9)"
        assert polynomials.degree(ch.b) < polynomials.degree(ch.p), f"{case}: (10)"
        assert polynomials.degree(ch.c) == polynomials.degree(ch.p) - 1, case


def test_spectral_factor_roots_equal_lqr_closed_loop_poles(designs) -> None:
    """Source: scipy.linalg.solve_continuous_are and control.lqr, output weight q, input weight 1; rtol 1e-8."""
    for case, plant in _all_channels(designs):
        A, Bu, _, C = _realization(plant)
        Q = plant.q * C.T @ C
        X = scipy.linalg.solve_continuous_are(A, Bu, Q, np.eye(1))
        scipy_poles = np.linalg.eigvals(A - Bu @ Bu.T @ X)
        _, _, control_poles = control.lqr(A, Bu, Q, np.eye(1))
        p = spectral_factor(plant.psi, plant.m, plant.q)
        ours = np.sort_complex(np.roots(p))
        for source, ref in (("scipy ARE", scipy_poles), ("control.lqr", np.asarray(control_poles))):
            assert_allclose(ours, np.sort_complex(ref), rtol=1e-8, atol=0, err_msg=f"{case} vs {source}")


def test_optimal_cost_20_equals_lqr_cost_from_the_impulse_state(designs) -> None:
    """J* (20) for e0 = 1 equals x0' X x0, x0 = B_e the state the impulse leaves (LQR, scipy ARE); rtol 1e-8."""
    for case, plant in _all_channels(designs):
        A, Bu, Be, C = _realization(plant)
        X = scipy.linalg.solve_continuous_are(A, Bu, plant.q * C.T @ C, np.eye(1))
        ch = design_channel(plant)
        reference = float((Be.T @ X @ Be)[0, 0])
        assert pytest.approx(reference, rel=1e-8) == ch.J, case
        assert ch.J_direct == pytest.approx(reference, rel=1e-8), case


# (case, num, den, reference, tolerance, source)
H2_TABLE = [
    ("first order", [1.0], [1.0, 2.0], 0.25, 1e-12, "closed form 1/(2a)"),
    ("second order", [1.0], [1.0, 2 * 0.3 * 2.0, 4.0], 1.0 / (4 * 0.3 * 2.0 ** 3), 1e-12, "closed form 1/(4 zeta w^3)"),
    ("with zero", [1.0, 0.0], [1.0, 1.0, 1.0], 0.5, 1e-12, "closed form w/(4 zeta) of s/(s^2 + 2 zeta w s + w^2)"),
]


@pytest.mark.parametrize(("case", "num", "den", "reference", "rtol", "source"), H2_TABLE, ids=[c[0] for c in H2_TABLE])
def test_h2_norm_squared(case, num, den, reference, rtol, source) -> None:
    assert h2_norm_squared(np.array(num), np.array(den)) == pytest.approx(reference, rel=rtol), source


def test_closed_form_spectral_factor_of_a_first_order_channel() -> None:
    """psi = s - 2, m = 3, q = 1: p(-s)p(s) = 4 - s^2 + 9, so p = s + sqrt(13) (closed form)."""
    assert_allclose(spectral_factor(np.array([1.0, -2.0]), np.array([3.0]), 1.0), [1.0, np.sqrt(13.0)], rtol=1e-14)


def test_diophantine_refuses_a_common_root() -> None:
    psi = polynomials.from_roots([-1.0, -2.0])
    m = polynomials.from_roots([-1.0])
    with pytest.raises(DesignError, match="share a root"):
        solve_diophantine(np.array([1.0, 3.0]), polynomials.from_roots([-1.0, -3.0]), psi, m)
