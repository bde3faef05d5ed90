"""The optimal regulator of one decoupled channel ``ψ y = m u + t e0`` (5).

Steps, with the paper's equation numbers:

* :func:`spectral_factor` (6): ``p(-s) p(s) = ψ(-s) ψ(s) + q m(-s) m(s)``.
* :func:`solve_diophantine` (11): ``t p = c ψ + a m`` with ``deg a < deg ψ`` (9).
* :func:`auxiliary_b` (7): ``q t m(-s) = p(-s) a + b ψ``, ``deg b < deg p`` (10).
* :func:`optimal_cost` (20): ``J* = (1/2πj) ∮ [q t(-s) t(s) + b(-s) b(s)] / (p(-s) p(s)) ds``.

The optimal law (12) is ``u* = -(a / c) y*`` and the optimal output (21)
``y* = (c / p) e0``. ``u`` here is the channel's input, i.e. the input of the
decoupled plant ``G N``; the actuators receive ``N u``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design import polynomials
from design.decoupling import ChannelPlant
from design.errors import DesignError


@dataclass(frozen=True)
class ChannelDesign:
    """The optimal design of one channel and the residuals of its equations.

    ``residual_6``, ``residual_7``, ``residual_8``, ``residual_11`` are
    :func:`design.polynomials.relative_residual` of each equation;
    ``J`` is (20) for ``e0 = 1``; ``J_direct`` is the same cost computed from
    ``y* = (c/p) e0`` and ``u* = -(a/p) e0`` (19), an independent check of (20).
    """

    plant: ChannelPlant
    p: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    J: float
    J_direct: float
    residual_6: float
    residual_7: float
    residual_8: float
    residual_11: float


#: Default relative distance from the imaginary axis below which a root of (6) counts as on it.
DEFAULT_AXIS_RTOL = 1e-12
#: Default condition number above which the Sylvester matrix of (11) is singular.
DEFAULT_SYLVESTER_COND = 1e14


def spectral_factor(psi: np.ndarray, m: np.ndarray, q: float, *, axis_rtol: float = DEFAULT_AXIS_RTOL) -> np.ndarray:
    """The Hurwitz ``p`` of (6): ``p(-s) p(s) = ψ(-s) ψ(s) + q m(-s) m(s)``.

    The right side is even in ``s``, ``r(s) = w(s^2)``; the roots of ``w``
    are found (half the degree), each root ``z`` gives the pair
    ``±sqrt(z)``, and ``p`` takes the one with negative real part. ``deg p =
    deg ψ`` (``deg ψ > deg m``) and its leading coefficient is ``|ψ_0|``.

    Raises
    ------
    DesignError
        If ``r`` has a root on the imaginary axis, ``|Re r| <= axis_rtol
        max(1, |r|)`` (default 1e-12; only possible if ``ψ`` and ``m`` share
        an imaginary-axis root or ``q <= 0``).
    """
    r = polynomials.add(polynomials.multiply(polynomials.mirror(psi), psi),
                        q * polynomials.multiply(polynomials.mirror(m), m))
    r = polynomials.trim(r)
    n = polynomials.degree(psi)
    if polynomials.degree(r) != 2 * n:
        raise DesignError(f"spectral factor (6): degree of the right side is {polynomials.degree(r)}, expected {2 * n}")
    w = r[::2]
    z = np.roots(w) if n > 0 else np.zeros(0)
    roots = -np.sqrt(z.astype(complex))
    roots = np.where(roots.real > 0, -roots, roots)
    if np.any(np.abs(roots.real) <= axis_rtol * np.maximum(1.0, np.abs(roots))):
        raise DesignError(
            f"spectral factor (6): psi(-s)psi(s) + q m(-s)m(s) has roots on the imaginary axis {roots.tolist()}; "
            "psi and m must be coprime there and q > 0"
        )
    return polynomials.from_roots(list(roots), abs(psi[0]))


def solve_diophantine(
    t: np.ndarray,
    p: np.ndarray,
    psi: np.ndarray,
    m: np.ndarray,
    *,
    max_cond: float = DEFAULT_SYLVESTER_COND,
    c_degree: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(a, c)`` of (11) ``t p = c ψ + a m`` with ``deg a <= deg ψ - 1`` (9), ``deg c = deg p - 1``.

    Matching the coefficients is the linear system ``S [c; a] = t p`` with
    ``S`` the Sylvester matrix of ``ψ`` and ``m`` (shifted copies as columns),
    nonsingular exactly when ``ψ, m`` are coprime. ``c_degree`` (default
    ``deg ψ - 1``) is the degree of ``c``: :func:`design_channel` solves the
    equation divided by a factor ``t`` and ``ψ`` share, where ``c`` keeps the
    degree ``deg p - 1`` while ``ψ`` and ``a`` lose that factor's degree.

    Raises
    ------
    DesignError
        If the Sylvester matrix is numerically singular, condition number above
        ``max_cond`` (default 1e14): ``ψ`` and ``m`` share a root.
    """
    n = polynomials.degree(psi)
    nc = n if c_degree is None else c_degree + 1
    size = nc + n
    rhs = polynomials.multiply(t, p)
    if len(rhs) > size:
        raise DesignError(f"Diophantine (11): deg(t p) = {len(rhs) - 1} exceeds deg c + deg psi = {size - 1}")
    rhs = np.concatenate([np.zeros(size - len(rhs)), rhs])
    S = np.zeros((size, size))
    m = polynomials.trim(m)
    for k in range(nc):  # c_k multiplies psi s^(nc-1-k)
        S[k:k + n + 1, k] = psi
    for k in range(n):  # a_k multiplies m s^(n-1-k)
        end = size - (n - 1 - k)
        S[end - len(m):end, nc + k] = m
    cond = np.linalg.cond(S)
    if not np.isfinite(cond) or cond > max_cond:
        raise DesignError(f"Diophantine (11): Sylvester matrix of psi and m is singular (condition {cond:.3g}); they share a root")
    x = np.linalg.solve(S, rhs)
    c, a = x[:nc], x[nc:]
    return polynomials.trim(a), polynomials.trim(c)


def auxiliary_b(t: np.ndarray, p: np.ndarray, psi: np.ndarray, m: np.ndarray, a: np.ndarray, q: float) -> np.ndarray:
    """``b`` of (7): ``q t m(-s) = p(-s) a + b ψ``, ``deg b < deg p`` (10).

    ``b ψ = q t m(-s) - p(-s) a`` is an exact division in exact arithmetic;
    numerically it is solved as the linear least-squares problem ``T_ψ b =
    r`` (``T_ψ`` the convolution matrix of ``ψ``), which makes the residual of
    (7) the smallest the computed ``a`` allows, whatever the spread of ``ψ``'s
    roots (a long division by ``ψ`` amplifies rounding by its largest root).
    """
    numerator = polynomials.trim(polynomials.add(q * polynomials.multiply(t, polynomials.mirror(m)),
                                                 -polynomials.multiply(polynomials.mirror(p), a)))
    psi = polynomials.trim(psi)
    nb = len(numerator) - len(psi) + 1
    if nb <= 0:
        return np.zeros(1)
    T = np.zeros((len(numerator), nb))
    for k in range(nb):
        T[k:k + len(psi), k] = psi
    return polynomials.trim(np.linalg.lstsq(T, numerator, rcond=None)[0])


def h2_norm_squared(num: np.ndarray, den: np.ndarray) -> float:
    """``(1/2π) ∫ |num(jω)/den(jω)|² dω`` for strictly proper ``num/den`` with Hurwitz ``den``.

    Controllable-canonical realization ``(A, B, C)`` and the Lyapunov equation
    ``A X + X Aᵀ + B Bᵀ = 0``; the value is ``C X Cᵀ``.
    """
    den = polynomials.trim(den)
    num = polynomials.trim(num)
    n = polynomials.degree(den)
    if polynomials.degree(num) >= n and np.any(num):
        raise DesignError(f"H2 norm of an improper or biproper function (deg num {polynomials.degree(num)}, deg den {n})")
    lead = den[0]
    A = np.zeros((n, n))
    A[0, :] = -den[1:] / lead
    A[1:, :-1] += np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.concatenate([np.zeros(n - len(num)), num])[None, :] / lead
    X = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float((C @ X @ C.T)[0, 0])


def optimal_cost(t: np.ndarray, b: np.ndarray, p: np.ndarray, q: float) -> float:
    """``J*`` of (20) for ``e0 = 1``: ``q ||t/p||² + ||b/p||²`` (H2 norms, both strictly proper)."""
    return q * h2_norm_squared(t, p) + h2_norm_squared(b, p)


def _diophantine_with_shared_factor(plant: ChannelPlant, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(a, c)`` of (11); when ``t`` and ``ψ`` share the factor ``f = t_shared``, from (11) divided by ``f``.

    ``a m = t p - c ψ`` vanishes at the roots of ``f`` while ``m`` does not
    (``ψ, m`` coprime), so ``a = f â`` and (11) is ``f (t̂ p - c ψ̂ - â m) = 0``
    with ``t = f t̂``, ``ψ = f ψ̂``: solving ``t̂ p = c ψ̂ + â m`` (``deg c = deg p
    - 1`` kept, ``deg â < deg ψ̂``) and forming ``a = f â`` gives ``a`` with the
    roots of ``f`` exactly, so ``K = N diag(a/c)`` cancels them against ``d``
    without a numerical cancellation.
    """
    shared = plant.t_shared
    if polynomials.degree(shared) == 0:
        return solve_diophantine(plant.t, p, plant.psi, plant.m)
    t_hat = polynomials.deflate(plant.t, shared)
    psi_hat = polynomials.deflate(plant.psi, shared)
    a_hat, c = solve_diophantine(t_hat, p, psi_hat, plant.m, c_degree=polynomials.degree(p) - 1)
    return polynomials.multiply(shared, a_hat), c


def design_channel(plant: ChannelPlant) -> ChannelDesign:
    """Spectral factor (6), Diophantine (11), ``b`` (7), cost (20) of one channel, with residuals."""
    psi, m, t, q = plant.psi, plant.m, plant.t, plant.q
    p = spectral_factor(psi, m, q)
    a, c = _diophantine_with_shared_factor(plant, p)
    b = auxiliary_b(t, p, psi, m, a, q)
    mir = polynomials.mirror
    mul = polynomials.multiply
    add = polynomials.add
    residual_6 = polynomials.relative_residual(mul(mir(p), p), add(mul(mir(psi), psi), q * mul(mir(m), m)))
    residual_7 = polynomials.relative_residual(q * mul(t, mir(m)), add(mul(mir(p), a), mul(b, psi)))
    residual_8 = polynomials.relative_residual(mul(t, mir(psi)), add(mul(mir(p), c), -mul(b, m)))
    residual_11 = polynomials.relative_residual(mul(t, p), add(mul(c, psi), mul(a, m)))
    J = optimal_cost(t, b, p, q)
    J_direct = q * h2_norm_squared(c, p) + h2_norm_squared(a, p)
    return ChannelDesign(
        plant=plant, p=p, a=a, b=b, c=c, J=J, J_direct=J_direct,
        residual_6=residual_6, residual_7=residual_7, residual_8=residual_8, residual_11=residual_11,
    )
