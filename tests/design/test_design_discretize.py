"""Tustin discretization (design/discretize.py) against independent implementations.

Oracles, none of which shares code with ``design.discretize``:

* ``scipy.signal.cont2discrete(method="bilinear")``: scipy's generalized
  bilinear transform with alpha = 1/2, on the whole state space; the same
  matrices are expected (it uses the same realization, ``M = (I - A T/2)^-1``).
* ``scipy.signal.bilinear``: the transfer-function route, substituting
  ``s = 2 fs (z - 1)/(z + 1)`` into numerator and denominator polynomials;
  compared by frequency response at points on the unit circle. Used on the
  low-order channel laws ``a_i/c_i`` of the shipped designs and on textbook
  systems: for the 8th- and 10th-order MIMO controllers the polynomial
  coefficients in ``z`` lose most digits (poles clustered near ``z = 1``), so
  the state-space oracle covers those.
* Pre-warping, from its definition (MATLAB ``c2d(..., 'tustin')`` with
  ``PrewarpFrequency``; Franklin, Powell & Workman, *Digital Control of
  Dynamic Systems*, Tustin with frequency pre-warping): the discrete
  response equals the continuous one exactly at ``ω_p``, and the map is the
  bilinear one with ``2/T`` replaced by ``ω_p / tan(ω_p T / 2)``, i.e.
  ``scipy.signal.bilinear`` with ``fs = ω_p / (2 tan(ω_p T / 2))``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from numpy.testing import assert_allclose

from design.discretize import tustin
from design.statespace import StateSpace, companion_column

RATES_HZ = [10.0, 50.0, 100.0, 400.0]
#: Frequencies (rad/s) at which transfer functions are compared; the last is scaled to 0.9 Nyquist.
OMEGAS_RAD_S = (0.05, 0.5, 2.0, 10.0)
NEAR_NYQUIST = 0.9


def _random_stable(seed: int, n: int, m: int, p: int) -> StateSpace:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.real(np.linalg.eigvals(A))) + 0.5) * np.eye(n)  # every pole left of -0.5
    return StateSpace(A=A, B=rng.normal(size=(n, m)), C=rng.normal(size=(p, n)), D=rng.normal(size=(p, m)))


# (case, transfer function num/den highest power first, source of the case)
TEXTBOOK_TF = [
    ("first-order lag", [2.0], [0.5, 1.0], "1/(tau s + 1), tau = 0.5 s"),
    ("PI", [1.5, 0.3], [1.0, 0.0], "k_p + k_i/s: a pole at s = 0"),
    ("lead-lag", [1.0, 2.0], [1.0, 20.0], "(s + 2)/(s + 20)"),
    ("lightly damped", [4.0], [1.0, 0.2, 4.0], "w_n = 2 rad/s, zeta = 0.05"),
    ("third order with zeros", [1.0, 3.0, 2.0], [1.0, 6.0, 11.0, 6.0], "(s+1)(s+2)/((s+1)(s+2)(s+3))"),
]

# (case, system, source)
STATE_SPACES = [
    ("SISO 2 states", StateSpace(A=np.array([[0.0, 1.0], [-4.0, -0.2]]), B=np.array([[0.0], [4.0]]),
                                 C=np.array([[1.0, 0.0]]), D=np.array([[0.0]])), "lightly damped, companion form"),
    ("MIMO 5x3x2", _random_stable(1, 5, 3, 2), "random, seed 1, poles left of -0.5"),
    ("MIMO 4x2x4", _random_stable(2, 4, 2, 4), "random, seed 2, poles left of -0.5"),
]


def _omegas(rate_hz: float) -> list[float]:
    return [*OMEGAS_RAD_S, NEAR_NYQUIST * np.pi * rate_hz]


def _tf_response(num: np.ndarray, den: np.ndarray, z: complex) -> complex:
    return complex(np.polyval(num, z) / np.polyval(den, z))


def _assert_same_state_space(ours: StateSpace, theirs: tuple, rtol: float) -> None:
    for name, ref in zip("ABCD", theirs[:4], strict=True):
        scale = max(1.0, float(np.max(np.abs(ref))))
        assert_allclose(getattr(ours, name), ref, rtol=rtol, atol=rtol * scale, err_msg=name)


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize(("case", "system", "source"), STATE_SPACES, ids=[c[0] for c in STATE_SPACES])
def test_state_space_equals_scipy_cont2discrete(case, system, source, rate_hz) -> None:
    """rtol 1e-12 (one LU solve against one inverse): scipy.signal.cont2discrete(method='bilinear')."""
    dt = 1.0 / rate_hz
    theirs = scipy.signal.cont2discrete((system.A, system.B, system.C, system.D), dt, method="bilinear")
    assert theirs[4] == dt
    _assert_same_state_space(tustin(system, dt), theirs, rtol=1e-12)


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize("aircraft", ["paper", "navion"])
def test_designed_controller_equals_scipy_cont2discrete(designs, aircraft, rate_hz) -> None:
    """The shipped designs' MIMO K(s); rtol 1e-12: scipy.signal.cont2discrete(method='bilinear')."""
    K = designs[aircraft].continuous
    dt = 1.0 / rate_hz
    theirs = scipy.signal.cont2discrete((K.A, K.B, K.C, K.D), dt, method="bilinear")
    _assert_same_state_space(tustin(K, dt), theirs, rtol=1e-12)


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize(("case", "num", "den", "source"), TEXTBOOK_TF, ids=[c[0] for c in TEXTBOOK_TF])
def test_transfer_function_equals_scipy_bilinear(case, num, den, source, rate_hz) -> None:
    """rtol 1e-9 on the unit circle: scipy.signal.bilinear(num, den, fs)."""
    dt = 1.0 / rate_hz
    Kd = tustin(companion_column([np.asarray(num, float)], np.asarray(den, float)), dt)
    bz, az = scipy.signal.bilinear(num, den, fs=rate_hz)
    for w in _omegas(rate_hz):
        z = np.exp(1j * w * dt)
        assert_allclose(Kd.frequency_response(z)[0, 0], _tf_response(bz, az, z), rtol=1e-9, err_msg=f"{w} rad/s")


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize("aircraft", ["paper", "navion"])
def test_designed_channel_laws_equal_scipy_bilinear(designs, aircraft, rate_hz) -> None:
    """Each designed channel's u*_i = a_i/c_i; rtol 1e-9 (measured worst 8e-11 at 400 Hz): scipy.signal.bilinear."""
    dt = 1.0 / rate_hz
    for channel in designs[aircraft].channels:
        Kd = tustin(companion_column([np.atleast_1d(channel.a)], channel.c), dt)
        bz, az = scipy.signal.bilinear(channel.a, channel.c, fs=rate_hz)
        for w in _omegas(rate_hz):
            z = np.exp(1j * w * dt)
            assert_allclose(Kd.frequency_response(z)[0, 0], _tf_response(bz, az, z), rtol=1e-9, err_msg=f"{w} rad/s")


@pytest.mark.parametrize(("rate_hz", "prewarp_rad_s"), [(10.0, 5.0), (50.0, 10.0), (50.0, 100.0), (400.0, 1000.0)])
@pytest.mark.parametrize(("case", "num", "den", "source"), TEXTBOOK_TF, ids=[c[0] for c in TEXTBOOK_TF])
def test_prewarped_transfer_function_matches_its_definition(case, num, den, source, rate_hz, prewarp_rad_s) -> None:
    """Exact at ω_p (rtol 1e-9 against the continuous response), and scipy.signal.bilinear at the warped fs."""
    dt = 1.0 / rate_hz
    K = companion_column([np.asarray(num, float)], np.asarray(den, float))
    Kd = tustin(K, dt, prewarp_rad_s=prewarp_rad_s)
    z_p = np.exp(1j * prewarp_rad_s * dt)
    assert_allclose(Kd.frequency_response(z_p), K.frequency_response(1j * prewarp_rad_s), rtol=1e-9)
    warped_fs = prewarp_rad_s / (2.0 * np.tan(prewarp_rad_s * dt / 2.0))
    bz, az = scipy.signal.bilinear(num, den, fs=warped_fs)
    for w in _omegas(rate_hz):
        z = np.exp(1j * w * dt)
        assert_allclose(Kd.frequency_response(z)[0, 0], _tf_response(bz, az, z), rtol=1e-9, err_msg=f"{w} rad/s")


@pytest.mark.parametrize("aircraft", ["paper", "navion"])
def test_prewarped_designed_controller_is_exact_at_the_prewarp_frequency(designs, aircraft) -> None:
    """MIMO K(s) at 50 Hz pre-warped at 5 rad/s: K_d(e^{j ω_p T}) = K(j ω_p), rtol 1e-9 (the definition)."""
    K = designs[aircraft].continuous
    dt, w_p = 0.02, 5.0
    Kd = tustin(K, dt, prewarp_rad_s=w_p)
    assert_allclose(Kd.frequency_response(np.exp(1j * w_p * dt)), K.frequency_response(1j * w_p), rtol=1e-9)
    unwarped = tustin(K, dt).frequency_response(np.exp(1j * w_p * dt))
    assert not np.allclose(unwarped, K.frequency_response(1j * w_p), rtol=1e-9)  # pre-warping changed something
