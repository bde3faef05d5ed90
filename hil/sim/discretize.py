"""Exact discretization of linear time-invariant systems.

Zero-order hold (inputs held constant over each step of length ``dt_s``)::

    x[k+1] = Ad x[k] + Bd u[k],   [[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)

which is exact for piecewise-constant inputs (Van Loan, "Computing integrals
involving the matrix exponential", IEEE TAC 23(3), 1978, for the block form).
For white-noise-driven shaping filters the same reference gives the exact
covariance of the noise accumulated over one step.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` under a zero-order hold of ``dt_s`` seconds."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    phi = expm(block * dt_s)
    return phi[:n, :n].copy(), phi[:n, n:].copy()


def white_noise_step(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Qd)`` of ``x' = A x + B n``, ``n`` unit-intensity white noise.

    ``x[k+1] = Ad x[k] + w[k]`` with ``w[k] ~ N(0, Qd)`` and
    ``Qd = integral_0^dt exp(A s) B B^T exp(A^T s) ds`` (Van Loan's block form).
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    n = a.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = b @ b.T
    block[n:, n:] = a.T
    phi = expm(block * dt_s)
    ad = phi[n:, n:].T
    qd = ad @ phi[:n, n:]
    return ad.copy(), 0.5 * (qd + qd.T)
