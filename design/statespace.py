"""State-space realizations: the controller ``K(s) = N(s) diag(a_i/c_i)`` as a minimal ``(A, B, C, D)``.

Column ``j`` of ``K`` is ``adj G0[:, j] k_j n_j a_j / (d_j c_j)``: one
denominator shared by the column. Each column is realized in controllable
canonical form (single input, ``m`` outputs); the columns are stacked block
diagonally. That realization is controllable but may be unobservable (a
root of ``d_j`` cancelled by every entry of column ``j``, e.g. the ``s`` of
``d_2`` against ``adj G0_12``) or contain modes shared between columns.
:func:`minimal_realization` then removes the uncontrollable and unobservable
parts with the orthogonal staircase (controllability Hessenberg) form,
rank decisions by SVD with tolerance ``minreal_rtol`` relative to
``max(1, ||A||, ||B||, ||C||)``; no balancing is needed, so the integrator of
``d_2 = s (s+1)(s+2)`` is handled (balanced truncation would need stability).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design import polynomials
from design.errors import DesignError

#: Default relative rank tolerance of the staircase reduction.
DEFAULT_MINREAL_RTOL = 1e-9


@dataclass(frozen=True)
class StateSpace:
    """``x' = A x + B u, y = C x + D u`` (continuous) or ``x[k+1] = A x[k] + B u[k]`` (discrete)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def frequency_response(self, s: complex) -> np.ndarray:
        """``C (sI - A)^-1 B + D`` at the complex point ``s`` (``z`` for a discrete system)."""
        n = self.order
        if n == 0:
            return self.D.astype(complex)
        return self.C @ np.linalg.solve(s * np.eye(n) - self.A, self.B) + self.D


def companion_column(nums: Sequence[np.ndarray], den: np.ndarray) -> StateSpace:
    """Controllable canonical realization of the column ``[num_i / den]`` (single input).

    Raises DesignError if an entry is improper (``deg num_i > deg den``).
    """
    den = polynomials.trim(den)
    lead = den[0]
    den = den / lead
    n = polynomials.degree(den)
    rows = len(nums)
    D = np.zeros((rows, 1))
    C = np.zeros((rows, n))
    for i, num in enumerate(nums):
        num = polynomials.trim(num) / lead
        if polynomials.degree(num) > n and np.any(num):
            raise DesignError(
                f"controller entry {i}: improper (numerator degree {polynomials.degree(num)} > "
                f"denominator degree {n}); choose d_j of higher degree"
            )
        padded = np.concatenate([np.zeros(n + 1 - len(num)), num])
        D[i, 0] = padded[0]
        remainder = padded[1:] - padded[0] * den[1:]
        C[i, :] = remainder
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den[1:]
        A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return StateSpace(A=A, B=B, C=C, D=D)


def block_columns(columns: Sequence[StateSpace]) -> StateSpace:
    """Stack single-input column realizations into one multi-input system (block-diagonal ``A``)."""
    A = scipy.linalg.block_diag(*[c.A for c in columns])
    B = scipy.linalg.block_diag(*[c.B for c in columns])
    C = np.hstack([c.C for c in columns])
    D = np.hstack([c.D for c in columns])
    return StateSpace(A=A, B=B, C=C, D=D)


def _controllable_basis(A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis (columns) of the controllable subspace by the staircase algorithm."""
    n = A.shape[0]
    basis = np.zeros((n, 0))
    complement = np.eye(n)
    new = B
    while complement.shape[1] > 0:
        projected = complement.T @ new
        if projected.size == 0:
            break
        U, S, _ = np.linalg.svd(projected, full_matrices=True)
        rank = int(np.sum(tol < S))
        if rank == 0:
            break
        rotated = complement @ U
        added = rotated[:, :rank]
        basis = np.hstack([basis, added])
        complement = rotated[:, rank:]
        new = A @ added
    return basis


def minimal_realization(sys: StateSpace, *, rtol: float = DEFAULT_MINREAL_RTOL) -> StateSpace:
    """Remove the uncontrollable, then the unobservable, part of ``sys`` (Kalman decomposition).

    ``rtol`` (default 1e-9) is the SVD rank tolerance relative to
    ``max(1, ||A||, ||B||, ||C||)`` (2-norms). The transfer matrix is unchanged.
    """
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(B, 2), np.linalg.norm(C, 2))
    tol = rtol * scale
    T = _controllable_basis(A, B, tol)
    A, B, C = T.T @ A @ T, T.T @ B, C @ T
    T = _controllable_basis(A.T, C.T, tol)
    A, B, C = T.T @ A @ T, T.T @ B, C @ T
    return StateSpace(A=A, B=B, C=C, D=D.copy())


def _real_factors(roots: Sequence[complex], *, rtol: float) -> list[np.ndarray]:
    """Monic real factors ``s - r`` and ``(s - r)(s - conj r)`` of ``roots`` (one factor per conjugate pair).

    Ordered by decreasing ``|r|``: :func:`cascade_column` divides by them from
    the last one, so the slowest roots are deflated first (forward deflation
    in increasing magnitude is the numerically stable order).
    """
    factors = []
    pending = sorted((complex(r) for r in roots), key=lambda z: (-abs(z), z.imag))
    while pending:
        root = pending.pop(0)
        if abs(root.imag) <= rtol * max(1.0, abs(root)):
            factors.append(np.array([1.0, -root.real]))
            continue
        mate = min(range(len(pending)), key=lambda k: abs(pending[k] - root.conjugate()))
        pending.pop(mate)
        factors.append(np.array([1.0, -2.0 * root.real, abs(root) ** 2]))
    return factors


def cascade_column(
    nums: Sequence[np.ndarray],
    den_factors: Sequence[np.ndarray],
    *,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
) -> StateSpace:
    """Realization of the column ``[num_i / Π den_factors]`` (single input) as a chain of real sections.

    The denominator's roots are taken from its factors (``d_j`` and ``c_j``
    separately, each far better conditioned than their product). A root at
    which every numerator vanishes (:func:`design.polynomials.evaluate_relative`
    at most ``cancel_rtol``, default 1e-8) is cancelled first, so the column is
    minimal; e.g. the root of ``d_j`` that ``a_j`` shares when ``t_j`` and
    ``ψ_j`` share it (:class:`design.decoupling.ChannelPlant`), or the ``s`` of
    ``d_2`` against ``adj G0_12``.

    The remaining roots give real monic factors ``f_1 .. f_K`` (first order,
    or second order for a conjugate pair). Section ``k`` realizes
    ``z_k = z_{k-1} / f_k`` (``z_0`` the input) in controllable canonical
    form; its states are ``s^j z_k``. With ``r_i = num_i - D_i Π f`` the output is
    ``y_i = D_i u + Σ_k g_ik(s) z_k`` where ``r_i = Σ_k g_ik Π_{l>k} f_l``,
    ``deg g_ik < deg f_k``: the remainders of dividing by ``f_K, f_{K-1}, ...``
    in turn. Unlike one companion form of the whole denominator, whose
    coefficients span many decades when its roots do (0.005 to 200 rad/s for a
    plant with a servo), every number here is a root or a remainder.

    Raises DesignError if an entry is improper.
    """
    roots = [complex(r) for f in den_factors if polynomials.degree(f) > 0 for r in np.roots(polynomials.trim(f))]
    lead = float(np.prod([polynomials.trim(f)[0] for f in den_factors]))
    nums = [polynomials.trim(np.asarray(num, dtype=float) / lead) for num in nums]
    kept = []
    for factor in reversed(_real_factors(roots, rtol=cancel_rtol)):
        root = complex(np.roots(factor)[0])
        live = [num for num in nums if np.any(num)]
        if live and all(polynomials.evaluate_relative(num, root) <= cancel_rtol for num in live):
            nums = [polynomials.deflate(num, factor) if np.any(num) else num for num in nums]
        else:
            kept.append(factor)
    return _chain(nums, kept[::-1])


def _chain(nums: Sequence[np.ndarray], factors: Sequence[np.ndarray]) -> StateSpace:
    """The chain of sections of :func:`cascade_column` for monic ``factors`` and the numerators over their product."""
    den = polynomials.multiply(*factors)
    n = polynomials.degree(den) if factors else 0
    sizes = [len(f) - 1 for f in factors]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    for k, f in enumerate(factors):
        i = starts[k]
        A[i, i:i + sizes[k]] = -f[1:]
        if sizes[k] == 2:
            A[i + 1, i] = 1.0
        if k == 0:
            B[i, 0] = 1.0
        else:
            A[i, starts[k] - 1] = 1.0  # input of section k is z_{k-1}, the last state of section k-1
    C = np.zeros((len(nums), n))
    D = np.zeros((len(nums), 1))
    for row, num in enumerate(nums):
        if polynomials.degree(num) > n and np.any(num):
            raise DesignError(
                f"controller entry {row}: improper (numerator degree {polynomials.degree(num)} > "
                f"denominator degree {n}); choose d_j of higher degree"
            )
        padded = np.concatenate([np.zeros(n + 1 - len(num)), num])
        D[row, 0] = padded[0]
        rest = polynomials.add(padded, -padded[0] * den)
        for k in range(len(factors) - 1, -1, -1):
            quotient, remainder = np.polydiv(rest, factors[k]) if len(rest) >= len(factors[k]) else (np.zeros(1), rest)
            g = np.concatenate([np.zeros(sizes[k] - len(remainder)), remainder])[-sizes[k]:]
            C[row, starts[k]:starts[k] + sizes[k]] = g
            rest = quotient
    return StateSpace(A=A, B=B, C=C, D=D)


def controller_realization(
    columns: Sequence[tuple[Sequence[np.ndarray], Sequence[np.ndarray]]],
    *,
    minreal_rtol: float = DEFAULT_MINREAL_RTOL,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
    balance_shift_rad_s: float = 1.0,
) -> StateSpace:
    """Minimal, balanced realization of a transfer matrix given column by column as ``(numerators, denominator factors)``.

    Cascade columns (:func:`cascade_column`, cancellations at ``cancel_rtol``),
    stacked (:func:`block_columns`), reduced (:func:`minimal_realization`:
    modes shared between columns), then put in the shifted balanced basis
    (:func:`balanced`, ``balance_shift_rad_s`` default 1 rad/s).
    """
    stacked = block_columns([cascade_column(n, f, cancel_rtol=cancel_rtol) for n, f in columns])
    reduced = minimal_realization(stacked, rtol=minreal_rtol)
    return balanced(reduced, shift_rad_s=balance_shift_rad_s)[0]


#: Default shift (rad/s) of the balancing Gramians; see :func:`balanced`.
DEFAULT_BALANCE_SHIFT_RAD_S = 1.0


def balanced(sys: StateSpace, *, shift_rad_s: float = DEFAULT_BALANCE_SHIFT_RAD_S) -> tuple[StateSpace, np.ndarray]:
    """A well-conditioned state basis for ``sys``: balance the Gramians of ``(A - σI, B, C)``.

    Companion forms are badly conditioned, and ``K(s)`` has integrators, so the
    ordinary balanced realization (which needs a stable ``A``) does not exist.
    With ``σ = shift_rad_s`` (default 1 rad/s, above the integrators and
    below the controller's fastest poles; raised by the largest real part of
    an eigenvalue of ``A`` if that is positive) the shifted system is stable; its
    controllability and observability Gramians ``P, Q`` (Lyapunov equations)
    are balanced by the square-root method, ``T = L_c V Σ^-1/2`` from the SVD
    ``L_oᵀ L_c = U Σ Vᵀ``, and ``T`` is applied to the *unshifted* system, so
    the transfer matrix is unchanged. Returns the system and the Hankel
    singular values ``Σ`` of the shifted system (all positive for a minimal
    realization).

    Raises DesignError if a Hankel singular value is zero (not minimal).
    """
    A, B, C = sys.A, sys.B, sys.C
    n = A.shape[0]
    if n == 0:
        return sys, np.zeros(0)
    sigma = shift_rad_s + max(0.0, float(np.max(np.linalg.eigvals(A).real)))
    shifted = A - sigma * np.eye(n)
    P = scipy.linalg.solve_continuous_lyapunov(shifted, -B @ B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(shifted.T, -C.T @ C)
    Lc = _psd_sqrt(P)
    Lo = _psd_sqrt(Q)
    _, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    if hsv[-1] <= 0.0:
        raise DesignError("balancing: the realization is not minimal (a zero Hankel singular value)")
    root = 1.0 / np.sqrt(hsv)
    T = Lc @ Vt.T * root
    # T^-1 = Σ^-1/2 Uᵀ L_oᵀ only when L_oᵀ L_c is exactly U Σ Vᵀ; with Hankel singular values
    # spread over many decades (two integrators and a repeated pole: 1e-9 of the largest) that
    # formula is no inverse and the "similarity" moves eigenvalues (an integrator to +1e-19 in
    # the loop). The transform is applied by solving with T instead.
    return StateSpace(A=np.linalg.solve(T, A @ T), B=np.linalg.solve(T, B), C=C @ T, D=sys.D.copy()), hsv


def _psd_sqrt(X: np.ndarray) -> np.ndarray:
    """``L`` with ``L Lᵀ = X`` for a symmetric positive semidefinite ``X`` (eigenvalue clipping at 0)."""
    w, V = np.linalg.eigh((X + X.T) / 2.0)
    return V * np.sqrt(np.clip(w, 0.0, None))
