"""Seeded Dryden-style turbulence on the speed and angle-of-attack channels.

Shaping filters of the MIL-F-8785C Dryden form at the trim airspeed ``V``
(m/s), driven by unit-intensity white noise, so that each gust velocity has
standard deviation ``sigma`` (m/s) when stationary::

    H_u(s) = sigma sqrt(2 L_u / V)           / (1 + (L_u/V) s)          longitudinal gust u_g
    H_w(s) = sigma sqrt(L_w / V) (1 + sqrt(3) (L_w/V) s) / (1 + (L_w/V) s)^2   vertical gust w_g

The filters are stepped exactly at the physics rate (:func:`hil.sim.discretize.white_noise_step`),
start calm (zero state) and are held over each physics step as plant inputs.
They enter the model as ``v_g = u_g / V`` and ``alpha_g = w_g / V``
(model units: the aerodynamics see ``v - v_g`` and ``alpha - alpha_g``).
"""

from __future__ import annotations

import math

import numpy as np

from hil.sim.discretize import white_noise_step


class DrydenTurbulence:
    """The shaping filters stepped exactly, and their seeded white-noise source.

    ``x[k+1] = ad x[k] + noise_gain xi[k]``, ``xi[k]`` standard normal (3),
    gusts ``[u_g, w_g] = c x`` in m/s. The vehicle folds these matrices into
    its own step (:mod:`hil.sim.vehicle`).
    """

    __slots__ = ("_rng", "ad", "c", "noise_gain", "sigma_m_s")

    def __init__(
        self,
        *,
        sigma_m_s: float,
        airspeed_m_s: float,
        length_scale_u_m: float,
        length_scale_w_m: float,
        dt_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.sigma_m_s = sigma_m_s
        a, b, c = dryden_filters(sigma_m_s, airspeed_m_s, length_scale_u_m, length_scale_w_m)
        self.ad, qd = white_noise_step(a, b, dt_s)
        self.noise_gain = np.linalg.cholesky(qd)
        self.c = c
        self._rng = rng

    def draw(self, count: int) -> np.ndarray:
        """``count`` steps of standard normal noise, shape ``(count, 3)``."""
        return self._rng.standard_normal((count, 3))


def dryden_filters(
    sigma_m_s: float, airspeed_m_s: float, length_scale_u_m: float, length_scale_w_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space ``(A, B, C)`` of both shaping filters; state ``[x_u, x_w1, x_w2]``.

    Input: two unit-intensity white noises (columns of ``B``); output ``[u_g, w_g]``.
    """
    tu = length_scale_u_m / airspeed_m_s
    tw = length_scale_w_m / airspeed_m_s
    a = np.array([[-1.0 / tu, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0 / tw**2, -2.0 / tw]])
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    ku = sigma_m_s * math.sqrt(2.0 * tu) / tu
    kw = sigma_m_s * math.sqrt(tw) / tw**2
    c = np.array([[ku, 0.0, 0.0], [0.0, kw, kw * math.sqrt(3.0) * tw]])
    return a, b, c
