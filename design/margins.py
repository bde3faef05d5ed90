"""Stability margins of the sampled loop, broken at the plant input and at the plant output.

The loop (:mod:`design.loop`): discrete plant ``P(z)`` (actuators and delays
in it) and discrete controller ``K(z)``, negative feedback. Broken at the
plant input the loop transfer is ``L = K P`` (``m × m``); at the output
``L = P K``. Channel ``j`` broken alone, the others closed:

.. math::

    l_j = L_{jj} - L_{j,o} (I + L_{o,o})^{-1} L_{o,j}

(``o`` the other channels). For each ``l_j`` on ``z = e^{jωT}``,
``0 < ω < π/T``:

* gain margin ``1/|l_j|`` at a phase crossover (``l_j`` real and negative);
  of several, the one closest to 1 on a log scale, as python-control's
  ``stability_margins``; in dB;
* phase margin ``arg l_j + 180°`` (wrapped to ``[-180, 180)``) at a gain
  crossover ``|l_j| = 1``; of several, the smallest in magnitude;
* delay margin ``PM / ω_c`` (radians, seconds) at each gain crossover, the
  smallest; also in ticks (``/ T``). The loop's own transport delay
  (telemetry to command, sensor delays), which is not in ``P``, is subtracted:
  ``delay_margin_left_s``.

Crossings are bracketed on a logarithmic grid and refined with Brent's method.

Disk margin of the whole ``m × m`` loop (balanced, skew 0; Seiler, Packard &
Gahinet, "An introduction to disk margins", IEEE CSM 2020): with
``S = (I + L)^{-1}`` and ``T = L S``, ``α = 2 / max_ω μ(S - T)`` for
independent (diagonal) perturbations of every channel at once; the loop stays
stable for simultaneous gain and phase changes in every channel within the
disk, i.e. gains in ``[(2 - α)/(2 + α), (2 + α)/(2 - α)]`` and phases within
``± 2 atan(α / 2)``. For ``m = 2`` the D-scaled bound
``μ = inf_d σ̄(diag(d, 1) M diag(1/d, 1))`` is exact (two complex scalar
blocks; Packard & Doyle 1993) and has a closed form: ``det M`` does not
depend on ``d`` and ``‖·‖_F²`` is least, ``|m11|² + |m22|² + 2 |m12 m21|``,
at ``d² = |m21/m12|``, so ``μ² = (f + sqrt(f² - 4 |det M|²)) / 2`` with
``f`` that least Frobenius norm squared. For other ``m``, ``σ̄(M)`` (a full
perturbation: a lower bound of the margin).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from design.statespace import StateSpace

#: Default number of points of the logarithmic frequency grid.
DEFAULT_GRID_POINTS = 3000
#: Default lowest grid frequency relative to the Nyquist frequency π/T.
DEFAULT_LOWEST_FRACTION = 1e-6


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one loop-at-a-time transfer ``l_j`` (module docstring); ``inf`` where there is no crossover."""

    where: str
    channel: str
    gain_margin: float
    gain_margin_db: float
    phase_crossover_rad_s: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    delay_margin_s: float
    delay_margin_ticks: float
    loop_delay_s: float
    delay_margin_left_s: float
    delay_margin_left_ticks: float


@dataclass(frozen=True)
class DiskMargin:
    """Balanced disk margin ``α`` of the ``m × m`` loop and the gain/phase ranges it guarantees."""

    where: str
    alpha: float
    gain_low: float
    gain_high: float
    gain_margin_db: float
    phase_margin_deg: float
    frequency_rad_s: float


def frequency_responses(sys: StateSpace, z: np.ndarray) -> np.ndarray:
    """``C (z_k I - A)^-1 B + D`` for every point of ``z`` at once, shape ``(len(z), outputs, inputs)``."""
    n = sys.order
    if n == 0:
        return np.broadcast_to(sys.D.astype(complex), (len(z), *sys.D.shape)).copy()
    stacked = z[:, None, None] * np.eye(n) - sys.A
    X = np.linalg.solve(stacked, np.broadcast_to(sys.B.astype(complex), (len(z), *sys.B.shape)))
    return sys.C @ X + sys.D


def loop_transfer(plant: StateSpace, controller: StateSpace, z: complex | np.ndarray, *, at: str) -> np.ndarray:
    """``K(z) P(z)`` (``at="input"``) or ``P(z) K(z)`` (``at="output"``); a stack for an array of ``z``."""
    zs = np.atleast_1d(np.asarray(z, dtype=complex))
    P = frequency_responses(plant, zs)
    K = frequency_responses(controller, zs)
    L = K @ P if at == "input" else P @ K
    return L if np.ndim(z) else L[0]


def loop_at_a_time(L: np.ndarray, j: int) -> complex | np.ndarray:
    """``l_j = L_jj - L_jo (I + L_oo)^-1 L_oj`` (module docstring), for one ``L`` or a stack of them."""
    stack = L if L.ndim == 3 else L[None]
    m = stack.shape[1]
    others = [k for k in range(m) if k != j]
    if not others:
        out = stack[:, j, j]
    else:
        L_oo = stack[:, others][:, :, others]
        rhs = stack[:, others][:, :, [j]]
        solved = np.linalg.solve(np.eye(len(others)) + L_oo, rhs)
        out = stack[:, j, j] - (stack[:, [j]][:, :, others] @ solved)[:, 0, 0]
    return out if L.ndim == 3 else complex(out[0])


def _grid(dt_s: float, points: int, lowest_fraction: float) -> np.ndarray:
    nyquist = math.pi / dt_s
    return np.logspace(math.log10(lowest_fraction * nyquist), math.log10(nyquist * (1.0 - 1e-9)), points)


def _roots_between(f: Callable[[float], float], w: np.ndarray, values: np.ndarray) -> list[float]:
    """Brent-refined zeros of ``f`` in every grid interval where ``values`` changes sign."""
    out = []
    for i in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0):
        out.append(float(scipy.optimize.brentq(f, w[i], w[i + 1], xtol=1e-14 * w[i + 1], rtol=1e-14)))
    return out


def siso_margins(
    loop: Callable[[float], complex], w: np.ndarray, values: np.ndarray
) -> tuple[float, float, float, float, float]:
    """``(gain margin, phase crossover ω, phase margin deg, gain crossover ω, delay margin s)`` of ``l(ω)``.

    ``values`` is ``loop`` on the grid ``w`` (rad/s), which brackets the
    crossings; each is refined with ``loop`` itself. The delay margin at a gain
    crossover is the phase margin wrapped to ``[0°, 360°)`` over ``ω_c`` (a
    delay only adds lag), the smallest over the crossovers.
    """
    phase_f = lambda x: float(np.angle(-loop(x)))  # noqa: E731  (zero where l is real and negative)
    crossings = [x for x in _roots_between(phase_f, w, np.angle(-values)) if loop(x).real < 0.0]
    gain_margins = [1.0 / abs(loop(x)) for x in crossings]
    if gain_margins:
        k = int(np.argmin([abs(math.log(g)) for g in gain_margins]))
        gm, w_pc = gain_margins[k], crossings[k]
    else:
        gm, w_pc = math.inf, math.nan
    mag_f = lambda x: abs(loop(x)) - 1.0  # noqa: E731
    gain_crossings = _roots_between(mag_f, w, np.abs(values) - 1.0)
    phase_margins = [float(np.remainder(np.degrees(np.angle(loop(x))), 360.0) - 180.0) for x in gain_crossings]
    if phase_margins:
        k = int(np.argmin(np.abs(phase_margins)))
        pm, w_gc = phase_margins[k], gain_crossings[k]
        dm = min(math.radians(p % 360.0) / x for p, x in zip(phase_margins, gain_crossings, strict=True))
    else:
        pm, w_gc, dm = math.inf, math.nan, math.inf
    return gm, w_pc, pm, w_gc, dm


@dataclass(frozen=True)
class LoopGrid:
    """The loop on a log frequency grid ``w`` (rad/s, up to π/T) and ``L`` at the plant input and output."""

    plant: StateSpace
    controller: StateSpace
    dt_s: float
    w: np.ndarray
    L: dict[str, np.ndarray]


def loop_grid(
    plant: StateSpace, controller: StateSpace, dt_s: float, *, points: int = DEFAULT_GRID_POINTS,
    lowest_fraction: float = DEFAULT_LOWEST_FRACTION,
) -> LoopGrid:
    """:class:`LoopGrid` (defaults: 3000 points from 1e-6 of the Nyquist frequency)."""
    w = _grid(dt_s, points, lowest_fraction)
    z = np.exp(1j * w * dt_s)
    P = frequency_responses(plant, z)
    K = frequency_responses(controller, z)
    return LoopGrid(plant=plant, controller=controller, dt_s=dt_s, w=w, L={"input": K @ P, "output": P @ K})


def loop_margins(grid: LoopGrid, *, at: str, channel: int, name: str, loop_delay_s: float = 0.0) -> LoopMargins:
    """:class:`LoopMargins` of channel ``channel`` broken at the plant ``at`` ("input" or "output")."""
    dt_s = grid.dt_s

    def loop(x: float) -> complex:
        z = complex(np.exp(1j * x * dt_s))
        return loop_at_a_time(loop_transfer(grid.plant, grid.controller, z, at=at), channel)

    gm, w_pc, pm, w_gc, dm = siso_margins(loop, grid.w, loop_at_a_time(grid.L[at], channel))
    left = dm - loop_delay_s
    return LoopMargins(
        where=at, channel=name, gain_margin=gm, gain_margin_db=20.0 * math.log10(gm) if gm > 0 else -math.inf,
        phase_crossover_rad_s=w_pc, phase_margin_deg=pm, gain_crossover_rad_s=w_gc, delay_margin_s=dm,
        delay_margin_ticks=dm / dt_s, loop_delay_s=loop_delay_s, delay_margin_left_s=left,
        delay_margin_left_ticks=left / dt_s,
    )


def _sensitivity_gap(L: np.ndarray) -> np.ndarray:
    """``S - T = (I - L)(I + L)^-1`` for a stack of loop transfers."""
    eye = np.eye(L.shape[-1])
    return np.linalg.solve(np.swapaxes(eye + L, -1, -2), np.swapaxes(eye - L, -1, -2)).swapaxes(-1, -2)


def structured_norm(M: np.ndarray) -> np.ndarray:
    """``μ`` of each matrix of a stack for diagonal complex perturbations: closed form for 2 × 2, ``σ̄`` otherwise."""
    if M.shape[-1] != 2:
        return np.linalg.norm(M, 2, axis=(-2, -1))
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    f = np.abs(a) ** 2 + np.abs(d) ** 2 + 2.0 * np.abs(b * c)
    det = np.abs(a * d - b * c)
    return np.sqrt((f + np.sqrt(np.maximum(f * f - 4.0 * det * det, 0.0))) / 2.0)


def disk_margin(grid: LoopGrid, *, at: str) -> DiskMargin:
    """Balanced multiloop disk margin of the loop broken at ``at`` (module docstring), peak refined by search."""
    def peak(x: float) -> float:
        L = loop_transfer(grid.plant, grid.controller, complex(np.exp(1j * x * grid.dt_s)), at=at)
        return float(structured_norm(_sensitivity_gap(L[None]))[0])

    w = grid.w
    values = structured_norm(_sensitivity_gap(grid.L[at]))
    k = int(np.argmax(values))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    best = scipy.optimize.minimize_scalar(lambda x: -peak(x), bounds=(lo, hi), method="bounded",
                                          options={"xatol": 1e-12 * hi})
    w_peak, top = (float(best.x), -float(best.fun)) if -best.fun > values[k] else (float(w[k]), float(values[k]))
    alpha = 2.0 / top
    low = (2.0 - alpha) / (2.0 + alpha) if alpha < 2.0 else 0.0
    high = (2.0 + alpha) / (2.0 - alpha) if alpha < 2.0 else math.inf
    return DiskMargin(
        where=at, alpha=alpha, gain_low=low, gain_high=high,
        gain_margin_db=20.0 * math.log10(high) if math.isfinite(high) else math.inf,
        phase_margin_deg=math.degrees(2.0 * math.atan(alpha / 2.0)), frequency_rad_s=w_peak,
    )
