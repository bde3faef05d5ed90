"""The sampled loop as it flies: plant + actuators + transport delays, held by the loop's zero-order hold.

:func:`sampled_plant` is the discrete plant from the commands ``u_k`` (held
over each tick) to the measured outputs ``y_k`` (model units): the rigid
plant with every actuator's lag or servo in front of it
(:func:`design.actuators.augment_plant`) and each input delayed by its
actuator's ``delay_s`` plus ``extra_delay_s`` (the loop's own delay). A delay
``τ = (d + f) T`` (``d`` whole ticks, ``0 <= f < 1``) is exact for a held
input: over tick ``k`` the plant sees ``u_{k-d-1}`` for ``f T`` and
``u_{k-d}`` for the rest, so

.. math::

    x_{k+1} = Φ x_k + Γ_b u_{k-d} + Γ_a u_{k-d-1}, \\quad
    Γ_b = \\int_0^{(1-f)T} e^{Fσ} dσ\\, g, \\quad
    Γ_a = e^{F(1-f)T} \\int_0^{fT} e^{Fσ} dσ\\, g,

with the past commands in a shift register (``d + 1`` states per delayed
input, ``d`` when ``f = 0``). No Padé approximation is involved.

:func:`closed_loop_matrix` closes it with the controller file's discrete
controller (``e = r - y``, ``u = C z + D e``) for the spectral radius.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from design.actuators import Actuator, augment_plant
from design.errors import DesignError
from design.statespace import StateSpace

#: Fractions of a tick below which a delay counts as whole ticks (round-off of ``τ / T``).
DEFAULT_TICK_RTOL = 1e-9


def _held(F: np.ndarray, g: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{F h}, ∫_0^h e^{Fσ} dσ g)`` from one matrix exponential."""
    n = F.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = F
    block[:n, n] = g
    E = scipy.linalg.expm(block * h)
    return E[:n, :n], E[:n, n]


def split_delay(delay_s: float, dt_s: float, *, rtol: float = DEFAULT_TICK_RTOL) -> tuple[int, float]:
    """``(d, f)`` with ``delay_s = (d + f) dt_s``, ``0 <= f < 1`` (``f`` below ``rtol`` is 0)."""
    ticks = delay_s / dt_s
    whole = math.floor(ticks + rtol)
    fraction = ticks - whole
    return whole, (0.0 if fraction < rtol else fraction)


def sampled_plant(
    F: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    actuators: Sequence[Actuator],
    dt_s: float,
    *,
    extra_delay_s: float = 0.0,
) -> StateSpace:
    """Discrete plant with actuators and delays (module docstring); state ``[x; ξ; registers]``.

    ``actuators`` may be empty (a plant without actuator descriptions: no
    dynamics, no delay beyond ``extra_delay_s``).
    """
    F, G, H = (np.asarray(M, dtype=float) for M in (F, G, H))
    m = G.shape[1]
    if not math.isfinite(extra_delay_s) or extra_delay_s < 0.0:
        raise DesignError(f"loop delay must be a finite number >= 0 s, got {extra_delay_s!r}")
    acts = tuple(actuators) if actuators else tuple(Actuator(name=f"input {j}") for j in range(m))
    Fa, Ga, Ha = augment_plant(F, G, H, acts)
    n = Fa.shape[0]
    splits = [split_delay(a.delay_s + extra_delay_s, dt_s) for a in acts]
    sizes = [d + (1 if f > 0.0 else 0) for d, f in splits]
    total = n + sum(sizes)
    A = np.zeros((total, total))
    B = np.zeros((total, m))
    A[:n, :n] = scipy.linalg.expm(Fa * dt_s)
    start = n
    for j, ((d, f), size) in enumerate(zip(splits, sizes, strict=True)):
        hold_b = (1.0 - f) * dt_s
        Phi_b, gamma_b = _held(Fa, Ga[:, j], hold_b)
        gamma_a = Phi_b @ _held(Fa, Ga[:, j], f * dt_s)[1] if f > 0.0 else None
        register = list(range(start, start + size))  # register[i] holds u_{k-1-i}
        if d == 0:
            B[:n, j] = gamma_b
        else:
            A[:n, register[d - 1]] = gamma_b
        if gamma_a is not None:
            A[:n, register[d]] = gamma_a
        if size:
            B[register[0], j] = 1.0
            for i in range(1, size):
                A[register[i], register[i - 1]] = 1.0
        start += size
    C = np.hstack([Ha, np.zeros((Ha.shape[0], total - n))])
    return StateSpace(A=A, B=B, C=C, D=np.zeros((Ha.shape[0], m)))


def closed_loop_matrix(plant: StateSpace, controller: StateSpace) -> np.ndarray:
    """State matrix of the discrete loop ``e = -y``, ``u = C_k z + D_k e``, state ``[x_plant; z]`` (plant ``D = 0``)."""
    P, K = plant, controller
    top = np.hstack([P.A - P.B @ K.D @ P.C, P.B @ K.C])
    bottom = np.hstack([-K.B @ P.C, K.A])
    return np.vstack([top, bottom])


def spectral_radius(matrix: np.ndarray) -> float:
    """Largest eigenvalue modulus (0 for an empty matrix)."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix)))) if matrix.size else 0.0
