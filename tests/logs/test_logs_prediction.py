"""The fast disturbance prediction analyze uses (design.prediction.impulse_response) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from design.errors import DesignError
from design.prediction import impulse_response

# (transfer function, closed-form impulse response, where it came from)
CASES = [
    (
        ([1.0, 0.1], [1.0, 0.015, 5e-05]),
        lambda t: 19.0 * np.exp(-0.005 * t) - 18.0 * np.exp(-0.01 * t),
        "partial fractions: (s+0.1)/((s+0.005)(s+0.01)), residues 0.095/0.005 and 0.09/-0.005",
    ),
    (
        ([1.0, 4.5, 4.5], [1.0, 3.0, 2.0, 0.0]),
        lambda t: 2.25 - np.exp(-t) - 0.25 * np.exp(-2.0 * t),
        "partial fractions: (s^2+4.5s+4.5)/(s(s+1)(s+2)), residues 4.5/2, 1/-1, -0.5/2 at 0, -1, -2",
    ),
    (
        ([2.0], [1.0, 2.0, 1.0]),
        lambda t: 2.0 * t * np.exp(-t),
        "a double pole: L^-1[2/(s+1)^2] = 2 t e^-t",
    ),
    (
        ([1.0, 0.0], [1.0, 0.4, 4.04]),
        lambda t: np.exp(-0.2 * t) * (np.cos(2.0 * t) - 0.1 * np.sin(2.0 * t)),
        "complex poles -0.2 +- 2j: s/((s+0.2)^2+4) = e^-0.2t (cos 2t - 0.1 sin 2t)",
    ),
]

GRIDS = {
    "100 Hz for an hour": np.arange(1, 360_001) * 0.01,
    "50 Hz from flight times": (np.arange(1, 2001) * 0.02 + 22.0) - 22.0,
    "irregular": np.cumsum(np.random.default_rng(1).uniform(0.005, 0.03, size=5000)),
    "sparse": np.array([0.0, 0.5, 7.0, 120.0, 3599.0]),
}


@pytest.mark.parametrize("grid", list(GRIDS), ids=list(GRIDS))
@pytest.mark.parametrize(("tf", "closed_form", "source"), CASES, ids=["slow real poles", "pole at zero", "double pole", "complex poles"])
def test_impulse_response_matches_the_closed_form(tf, closed_form, source: str, grid: str) -> None:
    del source
    t = GRIDS[grid]
    exact = closed_form(t)
    got = impulse_response(*tf, t)
    scale = max(1.0, float(np.abs(exact).max()))
    np.testing.assert_allclose(got, exact, rtol=0, atol=1e-12 * scale)


def test_impulse_response_at_zero_is_c_b_and_direct_term_is_left_out() -> None:
    # (s + 3)/(s + 1) = 1 + 2/(s + 1): the impulse at t = 0 is left out, 2 e^-t remains
    t = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(impulse_response([1.0, 3.0], [1.0, 1.0], t), 2.0 * np.exp(-t), rtol=1e-14)


def test_impulse_response_refuses_what_it_cannot_do() -> None:
    with pytest.raises(DesignError, match="improper"):
        impulse_response([1.0, 0.0, 0.0], [1.0, 1.0], np.array([0.0]))
    with pytest.raises(DesignError, match=">= 0"):
        impulse_response([1.0], [1.0, 1.0], np.array([-1.0, 0.0]))
    with pytest.raises(DesignError, match="zero polynomial"):
        impulse_response([1.0], [0.0], np.array([0.0]))
    assert impulse_response([1.0], [1.0, 1.0], np.array([])).shape == (0,)
    assert math.isclose(float(impulse_response([0.0], [1.0, 1.0], np.array([1.0]))[0]), 0.0)
