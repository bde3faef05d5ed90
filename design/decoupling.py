"""Feedforward decoupler (24) and the decoupled channels (25).

``N(s) = adj G0(s) diag(k_i n_i(s) / d_i(s))`` (24) makes
``G(s) N(s) = diag(k_i n_i det G0 / (d_i Δ))`` (25), so channel ``i`` has
``ψ_i = Δ d_i`` and ``m_i = k_i n_i det G0``. Their common factors are
cancelled (for a minimal plant with ``m >= 2``, ``Δ^(m-1)`` divides
``det G0``, so the plant's poles leave every channel and become hidden modes
of the closed loop). Assumption (ii) is then checked on the reduced pair:
``deg ψ_i > deg m_i`` and ``deg t_i = deg ψ_i - 1``, where the designer's
``t_i`` is the numerator of ``T̄_ii = t_i / ψ_i`` over the *reduced* ``ψ_i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from design import polynomials
from design.aircraft_file import ChannelChoice
from design.errors import DesignError
from design.transfer import PolyMatrix, TransferMatrix


@dataclass(frozen=True)
class DecouplerEntry:
    """``N_ij(s) = num / den`` with ``num = adj G0_ij k_j n_j`` and ``den = d_j``, common factors cancelled."""

    num: np.ndarray
    den: np.ndarray


@dataclass(frozen=True)
class ChannelPlant:
    """One decoupled channel ``ψ y = m u + t e0`` (5), reduced so ``ψ, m`` are coprime.

    ``cancelled`` is the monic factor removed from ``Δ d_i`` and ``k_i n_i det G0``.
    ``t_shared`` is the monic common factor of ``t`` and the reduced ``ψ``
    (``[1.0]`` when they are coprime). The paper allows it: (11) stays
    solvable because ``ψ`` and ``m`` are coprime, and then ``a`` vanishes at
    those roots too (``a m = t p - c ψ``), so ``K = N diag(a/c)`` cancels them
    against ``d``: they are roots of ``t p`` that are not poles of the loop,
    and the verification expects them as cancellations.
    """

    output: str
    psi: np.ndarray
    m: np.ndarray
    t: np.ndarray
    q: float
    cancelled: np.ndarray
    t_shared: np.ndarray = field(default_factory=lambda: np.ones(1))


def decoupler(
    transfer: TransferMatrix,
    choices: Sequence[ChannelChoice],
    *,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
) -> tuple[tuple[DecouplerEntry, ...], ...]:
    """``N(s)`` of (24), entry by entry, each reduced by its common factors (tolerance ``cancel_rtol``, default 1e-8).

    Raises DesignError for an improper entry (``deg d_j`` too low to realise ``N``).
    """
    _check_sizes(transfer, choices)
    m = transfer.size
    rows = []
    for i in range(m):
        row = []
        for j, choice in enumerate(choices):
            num = polynomials.multiply(transfer.adj_G0[i][j], [choice.k], choice.n)
            den = np.asarray(choice.d, dtype=float)
            if not np.any(polynomials.trim(num)):
                row.append(DecouplerEntry(num=np.zeros(1), den=np.ones(1)))
                continue
            _, (den_r, num_r) = polynomials.common_factor([den, num], rtol=cancel_rtol)
            if polynomials.degree(num_r) > polynomials.degree(den_r):
                raise DesignError(
                    f"N[{i + 1},{j + 1}] (24) is improper: deg(adj G0_{i + 1}{j + 1} k n) = {polynomials.degree(num_r)} "
                    f"> deg d_{j + 1} = {polynomials.degree(den_r)} after cancelling common factors; "
                    f"raise the degree of d_{j + 1} ({choice.output}) to at least {polynomials.degree(num_r)}"
                )
            lead = den_r[0]
            row.append(DecouplerEntry(num=num_r / lead, den=den_r / lead))
        rows.append(tuple(row))
    return tuple(rows)


def decoupled_channels(
    transfer: TransferMatrix,
    choices: Sequence[ChannelChoice],
    *,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
) -> tuple[ChannelPlant, ...]:
    """The channels (25): ``ψ_i = Δ d_i``, ``m_i = k_i n_i det G0``, common factors cancelled.

    Parameters
    ----------
    transfer : the plant's ``G0 / Δ`` (23).
    choices : the designer's ``k_i, n_i, d_i, t_i, q_i``, one per output.
    cancel_rtol : float, default 1e-8
        A root ``r`` of ``ψ_i`` is common when ``|m_i(r)|`` is at most this
        relative to the size of its terms (:func:`design.polynomials.common_factor`).

    Raises
    ------
    DesignError
        When a reduced channel breaks assumption (ii): ``deg ψ_i <= deg m_i``
        or ``deg t_i != deg ψ_i - 1``. A ``t_i`` sharing roots with the reduced
        ``ψ_i`` is allowed and recorded as ``ChannelPlant.t_shared``.
    """
    _check_sizes(transfer, choices)
    out = []
    for i, choice in enumerate(choices):
        m_full = polynomials.multiply([choice.k], choice.n, transfer.det_G0)
        # Cancel against Δ and d_i separately so the factors left keep their given coefficients.
        from_delta, (delta_left, m_left) = polynomials.common_factor([transfer.delta, m_full], rtol=cancel_rtol)
        from_d, (d_left, m) = polynomials.common_factor([choice.d, m_left], rtol=cancel_rtol)
        cancelled = polynomials.multiply(from_delta, from_d)
        psi = polynomials.multiply(delta_left, d_left)
        where = f"channel {i} ({choice.output})"
        if polynomials.degree(psi) <= polynomials.degree(m):
            raise DesignError(
                f"{where}: assumption (ii) needs deg psi > deg m after cancelling common factors; "
                f"got deg psi = {polynomials.degree(psi)} (psi = Delta d), deg m = {polynomials.degree(m)} "
                f"(m = k n det G0); raise the degree of d or lower that of n"
            )
        if polynomials.degree(choice.t) != polynomials.degree(psi) - 1:
            raise DesignError(
                f"{where}: assumption (ii) needs deg t = deg psi - 1 = {polynomials.degree(psi) - 1} "
                f"(psi = {_fmt(psi)} after cancelling {_fmt(cancelled)}); got deg t = "
                f"{polynomials.degree(choice.t)} (t = {_fmt(choice.t)})"
            )
        shared, _ = polynomials.common_factor([psi, choice.t], rtol=cancel_rtol)
        out.append(
            ChannelPlant(
                output=choice.output, psi=psi, m=m, t=np.asarray(choice.t, float), q=choice.q, cancelled=cancelled,
                t_shared=shared,
            )
        )
    return tuple(out)


def _fmt(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{c:.6g}" for c in p) + "]"


def _check_sizes(transfer: TransferMatrix, choices: Sequence[ChannelChoice]) -> None:
    if len(choices) != transfer.size:
        raise DesignError(f"{len(choices)} channel choices for a {transfer.size}x{transfer.size} plant; need one per output")


def evaluate(matrix: PolyMatrix | tuple[tuple[DecouplerEntry, ...], ...], s: complex) -> np.ndarray:
    """Value of a polynomial matrix or of ``N`` at the complex frequency ``s``."""
    rows = []
    for row in matrix:
        vals = []
        for entry in row:
            if isinstance(entry, DecouplerEntry):
                vals.append(np.polyval(entry.num, s) / np.polyval(entry.den, s))
            else:
                vals.append(np.polyval(entry, s))
        rows.append(vals)
    return np.array(rows, dtype=complex)
