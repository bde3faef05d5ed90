"""How high the designer's ``d_i`` must be for ``N(s)`` (24) to be proper, and raising them.

``N_ij = adj G0_ij k_j n_j / d_j`` (24) is proper when, after cancelling the
common factors of each entry, ``deg(adj G0_ij k_j n_j) <= deg d_j``. An
actuator lag in the model raises ``deg adj G0_ij`` by one per lagged input
(two per servo), so a ``d_j`` chosen for the rigid aircraft may be too low.

:func:`degree_shortfall` says by how much, column by column; :func:`raise_degrees`
adds that many fast poles to ``d_j`` and the same roots to ``t_j``:

* the added poles are ``-μ, -1.5 μ, -2 μ, ...`` (distinct, so no repeated
  roots), ``μ = fast_pole_factor × ω_fast`` with ``ω_fast`` the magnitude of
  the fastest actuator pole (default factor 10: a decade above it), or of the
  fastest plant pole when no actuator has dynamics;
* ``t_j`` gets the same roots so ``T̄_jj = t_j / ψ_j`` (3), the designer's
  disturbance model, is unchanged and ``deg t_j = deg ψ_j - 1`` still holds
  (assumption (ii)). The shared roots are the cancellation the paper allows
  (:class:`design.decoupling.ChannelPlant`, ``t_shared``): they are not poles
  of the loop; the added poles act as roll-off of ``N``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from design import polynomials
from design.aircraft_file import ChannelChoice
from design.transfer import TransferMatrix

#: Default ratio of the added poles to the fastest actuator (or plant) pole.
DEFAULT_FAST_POLE_FACTOR = 10.0


def degree_shortfall(
    transfer: TransferMatrix,
    choices: Sequence[ChannelChoice],
    *,
    cancel_rtol: float = polynomials.DEFAULT_CANCEL_TOLERANCE,
) -> tuple[int, ...]:
    """Per channel ``j``: how many degrees ``d_j`` lacks for every ``N_ij`` (24) to be proper (0: none).

    Common factors of each entry are cancelled first (tolerance ``cancel_rtol``,
    default 1e-8), as :func:`design.decoupling.decoupler` does.
    """
    out = []
    for j, choice in enumerate(choices):
        lacking = 0
        for i in range(transfer.size):
            num = polynomials.multiply(transfer.adj_G0[i][j], [choice.k], choice.n)
            if not np.any(polynomials.trim(num)):
                continue
            _, (den_r, num_r) = polynomials.common_factor([np.asarray(choice.d, float), num], rtol=cancel_rtol)
            lacking = max(lacking, polynomials.degree(num_r) - polynomials.degree(den_r))
        out.append(lacking)
    return tuple(out)


def fast_pole_rad_s(
    actuator_poles: np.ndarray, plant_poles: np.ndarray, *, factor: float = DEFAULT_FAST_POLE_FACTOR
) -> float:
    """``μ`` of the module docstring: ``factor`` times the fastest actuator (else plant) pole, at least ``factor``."""
    poles = actuator_poles if len(actuator_poles) else plant_poles
    fastest = float(np.max(np.abs(poles))) if len(poles) else 1.0
    return factor * max(fastest, 1.0)


def added_pole_roots(count: int, mu_rad_s: float) -> tuple[float, ...]:
    """The ``count`` poles :func:`raise_degrees` adds: ``-μ, -1.5 μ, -2 μ, ...`` rad/s."""
    return tuple(-mu_rad_s * (1.0 + 0.5 * k) for k in range(count))


def raise_degrees(
    choices: Sequence[ChannelChoice], shortfall: Sequence[int], mu_rad_s: float
) -> tuple[ChannelChoice, ...]:
    """``d_j`` and ``t_j`` times ``(s + μ)(s + 1.5 μ)...`` (``shortfall[j]`` factors); module docstring."""
    out = []
    for choice, count in zip(choices, shortfall, strict=True):
        if count <= 0:
            out.append(choice)
            continue
        added = polynomials.from_roots(list(added_pole_roots(count, mu_rad_s)))
        out.append(replace(choice, d=polynomials.multiply(choice.d, added), t=polynomials.multiply(choice.t, added)))
    return tuple(out)
