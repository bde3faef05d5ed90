"""The plant's transfer matrix ``G(s) = H (sI - F)^-1 G = G0(s) / Δ(s)`` (23).

Polynomials follow :mod:`design.polynomials` (highest power first). A
polynomial matrix is a tuple of rows, each a tuple of coefficient arrays.

Method (no symbolic algebra). For the single-input single-output pair
``(F, g_j, h_i)`` the numerator over ``det(sI - F)`` is

.. math:: h_i \\operatorname{adj}(sI - F) g_j = \\det(sI - F + g_j h_i) - \\det(sI - F),

the matrix-determinant lemma ``det(X + g h) = det X (1 + h X^-1 g)`` with
``X = sI - F``. Both characteristic polynomials come from eigenvalues
(``numpy.poly``), which is backward stable, unlike Faddeev-Leverrier
recursions. Coefficients below ``cleanup_rtol`` times the largest coefficient
of ``det(sI - F)`` are round-off of the subtraction and are set to zero;
likewise coefficients of ``det G0`` below ``cleanup_rtol`` times those of the
same Leibniz sum taken over the entries' absolute values (the size of the
terms that cancelled), and a ``det G0`` left with no coefficient is a
singular ``G(s)``.

Non-minimal plants: ``Δ0 = det(sI - F)`` is a common denominator but not
necessarily the least. Since ``lcm_ij(Δ0 / gcd(Δ0, n_ij)) = Δ0 / gcd(Δ0, n_11,
..., n_mm)``, the monic least common denominator is ``Δ0`` with every root
that all numerators share divided out (:func:`design.polynomials.common_factor`,
tolerance ``cancel_rtol``); those roots are the modes that are uncontrollable
or unobservable from every input/output pair, and are reported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import permutations

import numpy as np
import scipy.linalg

from design import polynomials
from design.errors import DesignError

#: Default relative threshold for cleaning numerator round-off (see module docstring).
DEFAULT_CLEANUP_RTOL = 1e-10

PolyMatrix = tuple[tuple[np.ndarray, ...], ...]


@dataclass(frozen=True)
class TransferMatrix:
    """``G(s) = G0(s) / Δ(s)`` (23) with its adjugate and determinant.

    ``hidden_roots`` are the roots of ``det(sI - F)`` removed from ``Δ``
    because every entry's numerator vanishes there (non-minimal plant).
    """

    G0: PolyMatrix
    delta: np.ndarray
    adj_G0: PolyMatrix
    det_G0: np.ndarray
    hidden_roots: np.ndarray

    @property
    def size(self) -> int:
        return len(self.G0)


def _freeze(p: np.ndarray) -> np.ndarray:
    p = np.array(p, dtype=float)
    p.setflags(write=False)
    return p


def transfer_matrix(
    F: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    *,
    cleanup_rtol: float = DEFAULT_CLEANUP_RTOL,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
) -> TransferMatrix:
    """``G0, Δ`` of (23) for a square plant ``x' = F x + G u, y = H x`` (1).

    Parameters
    ----------
    F, G, H : arrays of shape ``(n, n)``, ``(n, m)``, ``(m, n)``.
    cleanup_rtol : float, default 1e-10
        Numerator coefficients below this times ``max|coef det(sI - F)|`` are zero.
    cancel_rtol : float, default 1e-8
        Relative vanishing test for roots common to all entries (non-minimal plants).

    Raises
    ------
    DesignError
        If the shapes are not those of a square plant, or ``G(s)`` is
        singular (``det G0 = 0``), so no decoupler (24) exists.
    """
    F = np.asarray(F, dtype=float)
    G = np.asarray(G, dtype=float)
    H = np.asarray(H, dtype=float)
    n = F.shape[0]
    if F.shape != (n, n) or G.shape[0] != n or H.shape[1] != n or H.shape[0] != G.shape[1]:
        raise DesignError(
            f"plant shapes F {F.shape}, G {G.shape}, H {H.shape}: need n x n, n x m, m x n (square plant)"
        )
    m = G.shape[1]
    delta0 = np.real(np.poly(np.linalg.eigvals(F)))
    threshold = cleanup_rtol * float(np.max(np.abs(delta0)))
    numerators: list[np.ndarray] = []
    for i in range(m):
        for j in range(m):
            num = siso_numerator(F, G[:, j], H[i, :], cleanup_rtol=cleanup_rtol)
            if num is None:
                shifted = np.real(np.poly(np.linalg.eigvals(F - np.outer(G[:, j], H[i, :]))))
                num = shifted - delta0
                num[np.abs(num) <= threshold] = 0.0
            numerators.append(polynomials.trim(num))
    hidden, reduced = polynomials.common_factor([delta0, *numerators], rtol=cancel_rtol)
    delta = reduced[0] / reduced[0][0]
    scale = reduced[0][0]
    G0 = tuple(tuple(_freeze(reduced[1 + i * m + j] / scale) for j in range(m)) for i in range(m))
    det_G0 = determinant(G0)
    det_scale = float(np.max(_term_size(G0)))
    det_G0 = np.where(np.abs(det_G0) <= cleanup_rtol * det_scale, 0.0, det_G0)
    det_G0 = polynomials.trim(det_G0) if np.any(det_G0) else np.zeros(1)
    if not np.any(det_G0):
        raise DesignError(
            "the plant's transfer matrix G(s) = H (sI - F)^-1 G is singular (det G0(s) = 0 for all s): "
            "no decoupler N(s) (24) exists; the inputs must be able to move the outputs independently"
        )
    hidden_roots = np.roots(hidden) if polynomials.degree(hidden) > 0 else np.zeros(0, dtype=complex)
    return TransferMatrix(
        G0=G0,
        delta=_freeze(delta),
        adj_G0=adjugate(G0),
        det_G0=_freeze(det_G0),
        hidden_roots=hidden_roots,
    )


def siso_numerator(F: np.ndarray, g: np.ndarray, h: np.ndarray, *, cleanup_rtol: float = DEFAULT_CLEANUP_RTOL) -> np.ndarray | None:
    """``h adj(sI - F) g`` from its zeros and high-frequency gain (None when they do not account for its degree).

    The zeros are the finite generalized eigenvalues of the Rosenbrock pencil
    ``([[F, g], [h, 0]], diag(I, 0))`` (backward stable, as MATLAB's ``tzero``);
    the gain is the first Markov parameter ``h F^k g`` not below
    ``cleanup_rtol`` times ``|h| |F|^k |g|``, and then the numerator has
    degree ``n - 1 - k``, so exactly that many finite zeros are expected.
    This is far more accurate than the difference of the two characteristic
    polynomials of the module docstring (which cancels most of their digits
    when ``|F|`` is large, as with the Navion's 176 ft/s entries); that
    difference is the fallback.
    """
    n = F.shape[0]
    markov = g.copy()
    scale = float(np.linalg.norm(h) * np.linalg.norm(g))
    norm_F = float(np.linalg.norm(F, 2))
    for k in range(n):
        value = float(h @ markov)
        if scale == 0.0:
            return np.zeros(1)
        if abs(value) > cleanup_rtol * scale * norm_F ** k:
            break
        markov = F @ markov
    else:
        return np.zeros(1)
    pencil_a = np.block([[F, g[:, None]], [h[None, :], np.zeros((1, 1))]])
    pencil_b = np.zeros((n + 1, n + 1))
    pencil_b[:n, :n] = np.eye(n)
    alpha, beta = scipy.linalg.eig(pencil_a, pencil_b, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e3 * np.finfo(float).eps * np.abs(alpha)
    zeros = alpha[finite] / beta[finite]
    if len(zeros) != n - 1 - k:
        return None
    return polynomials.from_roots(list(zeros), value)


def determinant(P: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """Determinant of a square polynomial matrix by the Leibniz sum (exact in the coefficients)."""
    m = len(P)
    total = np.zeros(1)
    for perm in permutations(range(m)):
        sign = _permutation_sign(perm)
        term = polynomials.multiply(*(P[i][perm[i]] for i in range(m)))
        total = polynomials.add(total, sign * term)
    return polynomials.trim(total, rtol=0.0) if np.any(total) else np.zeros(1)


def _term_size(P: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """Coefficient-wise size of the Leibniz terms: the sum of ``|P_1σ(1)| ... |P_mσ(m)|`` over all ``σ``."""
    m = len(P)
    total = np.zeros(1)
    for perm in permutations(range(m)):
        total = polynomials.add(total, polynomials.multiply(*(np.abs(P[i][perm[i]]) for i in range(m))))
    return total


def _permutation_sign(perm: tuple[int, ...]) -> float:
    sign = 1.0
    seen = list(perm)
    for i in range(len(seen)):
        while seen[i] != i:
            j = seen[i]
            seen[i], seen[j] = seen[j], seen[i]
            sign = -sign
    return sign


def adjugate(P: PolyMatrix) -> PolyMatrix:
    """``adj P``: entry ``(i, j)`` is ``(-1)^(i+j)`` times the minor deleting row ``j``, column ``i``."""
    m = len(P)
    if m == 1:
        return ((_freeze(np.ones(1)),),)
    rows = []
    for i in range(m):
        row = []
        for j in range(m):
            minor = [[P[r][c] for c in range(m) if c != i] for r in range(m) if r != j]
            row.append(_freeze(((-1.0) ** (i + j)) * determinant(minor)))
        rows.append(tuple(row))
    return tuple(rows)
