"""Polynomial convention and helpers, used everywhere in the project.

Convention: a polynomial is a 1-D ``numpy`` array of real coefficients,
**highest power first**, exactly as ``numpy.polyval`` and ``numpy.roots``
take them. ``[1.0, 3.0, 2.0]`` is ``s**2 + 3 s + 2``. The zero polynomial is
``[0.0]``. Leading zeros are trimmed by :func:`trim`.

A polynomial in an aircraft file is written either as
``{ coefficients = [...] }`` (highest power first) or as
``{ roots = [...], gain = g }`` meaning ``g * prod(s - r)``; a root is a
number (a real root) or a pair ``[re, im]`` standing for the conjugate pair
``re ± j im``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Relative size below which a leading coefficient is treated as zero.
DEFAULT_TRIM_TOLERANCE = 1e-12


def trim(p: Sequence[float] | np.ndarray, *, rtol: float = DEFAULT_TRIM_TOLERANCE) -> np.ndarray:
    """Drop leading coefficients that are zero relative to the largest one.

    ``rtol`` (default 1e-12) is relative to ``max(|p|)``. Returns ``[0.0]`` for
    the zero polynomial.
    """
    arr = np.atleast_1d(np.asarray(p, dtype=float))
    scale = float(np.max(np.abs(arr))) if arr.size else 0.0
    if scale == 0.0:
        return np.zeros(1)
    nonzero = np.flatnonzero(np.abs(arr) > rtol * scale)
    return arr[nonzero[0]:].copy()


def degree(p: Sequence[float] | np.ndarray) -> int:
    """Degree of ``p`` after :func:`trim`; the zero polynomial has degree 0."""
    return len(trim(p)) - 1


def mirror(p: Sequence[float] | np.ndarray) -> np.ndarray:
    """Coefficients of ``p(-s)``: the coefficient of ``s**k`` gets ``(-1)**k``."""
    arr = np.asarray(p, dtype=float)
    powers = np.arange(len(arr) - 1, -1, -1)
    return arr * np.where(powers % 2 == 0, 1.0, -1.0)


def multiply(*polys: Sequence[float] | np.ndarray) -> np.ndarray:
    """Product of any number of polynomials (``[1.0]`` for none)."""
    out = np.ones(1)
    for p in polys:
        out = np.convolve(out, np.asarray(p, dtype=float))
    return out


def add(p: Sequence[float] | np.ndarray, q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Sum of two polynomials of any degrees."""
    return np.polyadd(np.asarray(p, dtype=float), np.asarray(q, dtype=float))


def from_roots(roots: Sequence[complex], gain: float = 1.0) -> np.ndarray:
    """``gain * prod(s - r)`` as real coefficients.

    Complex roots must come in conjugate pairs; the imaginary round-off of the
    product is discarded.
    """
    coeffs = np.poly(np.asarray(roots, dtype=complex)) if len(roots) else np.ones(1)
    return gain * np.real(coeffs)


def is_hurwitz(p: Sequence[float] | np.ndarray) -> bool:
    """True when every root of ``p`` has a strictly negative real part."""
    coeffs = trim(p)
    if len(coeffs) == 1:
        return coeffs[0] != 0.0
    return bool(np.all(np.roots(coeffs).real < 0.0))


#: Relative size of a value below which a polynomial is taken to vanish at a root.
DEFAULT_CANCEL_TOLERANCE = 1e-8


def evaluate_relative(p: Sequence[float] | np.ndarray, s: complex) -> float:
    """``|p(s)|`` relative to ``sum_k |p_k| |s|**k``, the size of its terms.

    Zero means ``s`` is a root to round-off; the measure does not depend on
    how ``p`` is scaled.
    """
    arr = np.asarray(p, dtype=float)
    terms = np.polyval(np.abs(arr), abs(s))
    if terms == 0.0:
        return 0.0
    return float(abs(np.polyval(arr, s)) / terms)


def divide(p: Sequence[float] | np.ndarray, q: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quotient and remainder of ``p / q`` (``q`` trimmed first)."""
    quotient, remainder = np.polydiv(np.asarray(p, dtype=float), trim(q))
    return trim(quotient), trim(remainder)


def deflate(p: Sequence[float] | np.ndarray, factor: Sequence[float] | np.ndarray) -> np.ndarray:
    """``p / factor`` for a ``factor`` known to divide ``p``, in the numerically stable direction.

    Dividing from the highest power (``numpy.polydiv``) multiplies the
    rounding errors by about ``|r|`` per coefficient for a root ``r`` of the
    factor: stable for ``|r| <= 1``, not for fast roots (a servo pole at
    200 rad/s loses ~2 digits a coefficient). So the factor is split by its
    roots: the part with ``|r| <= 1`` is divided out from the highest power,
    the part with ``|r| > 1`` on the reversed coefficients (``s^n p(1/s)``,
    whose roots are ``1/r``), each in its stable direction. The remainders
    (zero in exact arithmetic) are discarded.
    """
    p = trim(p)
    factor = trim(factor)
    if degree(factor) == 0:
        return p / factor[0]
    if degree(p) < degree(factor):
        return np.zeros(1)
    roots = np.roots(factor)
    small = from_roots(list(roots[np.abs(roots) <= 1.0]), factor[0])
    large = from_roots(list(roots[np.abs(roots) > 1.0]))
    quotient = trim(np.polydiv(p, small)[0], rtol=0.0) if degree(small) else p / small[0]
    if degree(large):
        quotient = np.polydiv(quotient[::-1], large[::-1])[0][::-1].copy()
    return quotient


def relative_residual(lhs: Sequence[float] | np.ndarray, rhs: Sequence[float] | np.ndarray) -> float:
    """``max|lhs - rhs| / max(max|lhs|, max|rhs|)`` over coefficients (0 for two zero polynomials)."""
    a = np.atleast_1d(np.asarray(lhs, dtype=float))
    b = np.atleast_1d(np.asarray(rhs, dtype=float))
    diff = np.polysub(a, b)
    scale = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    return float(np.max(np.abs(diff)) / scale) if scale > 0.0 else 0.0


def _root_factor(root: complex, *, rtol: float) -> np.ndarray:
    """``s - r`` for a real root, ``(s - r)(s - conj r)`` for a complex one."""
    if abs(root.imag) <= rtol * max(1.0, abs(root)):
        return np.array([1.0, -root.real])
    return np.array([1.0, -2.0 * root.real, abs(root) ** 2])


def common_factor(
    polys: Sequence[Sequence[float] | np.ndarray],
    *,
    rtol: float = DEFAULT_CANCEL_TOLERANCE,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Monic greatest common factor of ``polys[0]`` with all the others, and the quotients.

    Each root ``r`` of ``polys[0]`` (repeatedly, so multiple roots are handled
    one at a time) is a common root when :func:`evaluate_relative` of every
    other polynomial at ``r`` is at most ``rtol`` (default 1e-8); the factor
    ``s - r`` (with its conjugate for a complex ``r``) is then divided out of
    every polynomial. Returns ``(g, [p / g for p in polys])`` with the
    remainders of the exact divisions discarded (they are below ``rtol`` by
    the test; :func:`deflate`). Zero polynomials among the others place no condition.
    """
    current = [trim(p) for p in polys]
    factor = np.ones(1)
    while degree(current[0]) > 0:
        others = [p for p in current[1:] if np.any(p)]
        roots = np.roots(current[0])
        order = np.argsort(np.abs(roots))
        for root in roots[order]:
            if all(evaluate_relative(p, root) <= rtol for p in others):
                f = _root_factor(complex(root), rtol=rtol)
                factor = multiply(factor, f)
                current = [deflate(p, f) if np.any(p) else p for p in current]
                break
        else:
            break
    return factor, current
