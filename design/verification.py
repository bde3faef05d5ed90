"""Closed-loop verification in state space: poles, decoupling, predicted responses.

The loop (tracking form, model units): ``e = r - y``, ``u = K e`` with
``K = (A_k, B_k, C_k, D_k)`` minimal, plant ``x' = F x + G u, y = H x + w``
where ``w`` is the output disturbance ``w_i = (t_i/ψ_i) e0_i`` of (3).
State ``[x; z]``:

.. math::

    A_{cl} = \\begin{bmatrix} F - G D_k H & G C_k \\\\ -B_k H & A_k \\end{bmatrix},\\quad
    B_r = \\begin{bmatrix} G D_k \\\\ B_k \\end{bmatrix}.

Each channel's closed-loop characteristic polynomial is ``c ψ + a m = t p``
(11), so the designed poles are the roots of ``t_i p_i``; the remaining
eigenvalues of ``A_cl`` are hidden modes (for the paper's aircraft, the
plant's own poles, which ``N`` cancels). The step and impulse metrics are
computed on an exact (matrix-exponential) time grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design import polynomials
from design.channel import ChannelDesign
from design.discretize import zoh
from design.statespace import StateSpace, companion_column

#: Samples per channel on the verification time grid.
DEFAULT_SAMPLES = 1500
#: Horizon in units of the slowest designed time constant of the channel.
HORIZON_TIME_CONSTANTS = 10.0
#: Settling band (2 %).
SETTLING_FRACTION = 0.02


@dataclass(frozen=True)
class ResponseMetrics:
    """Predicted response of one channel to a unit input (model units).

    ``final`` is the value at the end of the horizon (the DC gain for a
    step), ``overshoot_pct`` is ``100 (peak - final)/|final|`` (0 when there
    is none, and always 0 for an impulse response; ``(peak - final)/final`` keeps the sign right for a negative
    final value), ``settling_time_s`` the first time after which ``y`` stays
    within ``±2 %`` of ``max|y|`` around ``final`` (``settled`` is False when
    that never happens within ``horizon_s``), ``peak_actuator`` the largest
    ``|u_j|`` of each actuator, in model units per unit input.
    """

    final: float
    peak: float
    overshoot_pct: float
    settling_time_s: float
    settled: bool
    peak_actuator: tuple[float, ...]
    horizon_s: float


@dataclass(frozen=True)
class Verification:
    """What the closed loop does, checked in state space."""

    poles: np.ndarray
    designed_poles: tuple[np.ndarray, ...]
    hidden_poles: np.ndarray
    plant_poles: np.ndarray
    pole_match_error: float
    hidden_match_plant_error: float
    stable: bool
    discrete_spectral_radius: float
    discrete_stable: bool
    coupling: float
    step: tuple[ResponseMetrics, ...]
    impulse: tuple[ResponseMetrics, ...]


def closed_loop(F: np.ndarray, G: np.ndarray, H: np.ndarray, K: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """``(A_cl, B_r)`` of the continuous tracking loop (see module docstring)."""
    top = np.hstack([F - G @ K.D @ H, G @ K.C])
    bottom = np.hstack([-K.B @ H, K.A])
    return np.vstack([top, bottom]), np.vstack([G @ K.D, K.B])


def sampled_closed_loop(
    F: np.ndarray, G: np.ndarray, H: np.ndarray, Kd: StateSpace, dt_s: float
) -> np.ndarray:
    """State matrix of the sampled loop (plant held by ZOH over ``dt_s``, discrete controller)."""
    Phi, Gam = zoh(F, G, dt_s)
    top = np.hstack([Phi - Gam @ Kd.D @ H, Gam @ Kd.C])
    bottom = np.hstack([-Kd.B @ H, Kd.A])
    return np.vstack([top, bottom])


def match_poles(found: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, float]:
    """Greedily pair each ``wanted`` pole with the nearest unused ``found`` one.

    Returns the unpaired ``found`` poles and the largest pairing distance
    relative to ``max(1, |wanted|)``.
    """
    remaining = list(found)
    worst = 0.0
    for w in sorted(wanted, key=lambda z: (z.real, z.imag)):
        if not remaining:
            return np.array(remaining, dtype=complex), np.inf
        distances = [abs(f - w) for f in remaining]
        k = int(np.argmin(distances))
        worst = max(worst, distances[k] / max(1.0, abs(w)))
        remaining.pop(k)
    return np.array(remaining, dtype=complex), worst


#: Steps advanced per block in :func:`_simulate` (powers of the transition matrix precomputed).
_BLOCK = 32


def _nearest_error(poles: np.ndarray, candidates: np.ndarray) -> float:
    """Largest distance from a pole to its nearest candidate, relative to ``max(1, |pole|)`` (0 for no poles)."""
    if len(poles) == 0:
        return 0.0
    if len(candidates) == 0:
        return np.inf
    return float(max(np.min(np.abs(candidates - p)) / max(1.0, abs(p)) for p in poles))


def _simulate(A: np.ndarray, X0: np.ndarray, B: np.ndarray | None, dt: float, steps: int) -> np.ndarray:
    """States at ``k dt`` (``k = 0..steps``) of ``x' = A x + B 1(t)`` from ``X0``, columnwise; exact.

    The constant input is carried as an extra state (``[x; 1]``, transition
    ``[[Φ, Γ], [0, 1]]``); the powers ``Φ^1..Φ^32`` are formed once so the
    grid is filled 32 steps per matrix product.
    """
    n = A.shape[0]
    cols = X0.shape[1]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = A
    if B is not None:
        block[:n, n] = B[:, 0]
    Phi = scipy.linalg.expm(block * dt)
    powers = np.empty((_BLOCK, n + 1, n + 1))
    powers[0] = Phi
    for k in range(1, _BLOCK):
        powers[k] = Phi @ powers[k - 1]
    stacked = powers.reshape(_BLOCK * (n + 1), n + 1)
    x = np.vstack([X0, np.ones((1, cols))])
    out = np.empty((steps + 1, n, cols))
    out[0] = X0
    done = 0
    while done < steps:
        chunk = (stacked @ x).reshape(_BLOCK, n + 1, cols)
        take = min(_BLOCK, steps - done)
        out[done + 1:done + 1 + take] = chunk[:take, :n]
        x = chunk[_BLOCK - 1]
        done += take
    return out


def _metrics(t: np.ndarray, y: np.ndarray, u: np.ndarray, *, step: bool) -> ResponseMetrics:
    final = float(y[-1])
    scale = float(np.max(np.abs(y)))
    peak = float(y[int(np.argmax(np.abs(y)))])
    overshoot = 0.0
    if step and abs(final) > 0.0:
        overshoot = max(0.0, 100.0 * (peak - final) / final)
    outside = np.flatnonzero(np.abs(y - final) > SETTLING_FRACTION * scale)
    settled = bool(not outside.size or outside[-1] + 1 < len(t))
    settling = 0.0 if not outside.size else float(t[min(outside[-1] + 1, len(t) - 1)])
    return ResponseMetrics(
        final=final,
        peak=peak,
        overshoot_pct=overshoot,
        settling_time_s=settling,
        settled=settled,
        peak_actuator=tuple(float(v) for v in np.max(np.abs(u), axis=0)),
        horizon_s=float(t[-1]),
    )


def _disturbance_filters(channels: Sequence[ChannelDesign]) -> StateSpace:
    """Block-diagonal realization of ``diag(t_i / ψ_i)`` (strictly proper), input ``e0``, output ``w``."""
    parts = [companion_column([ch.plant.t], ch.plant.psi) for ch in channels]
    return StateSpace(
        A=scipy.linalg.block_diag(*[p.A for p in parts]),
        B=scipy.linalg.block_diag(*[p.B for p in parts]),
        C=scipy.linalg.block_diag(*[p.C for p in parts]),
        D=np.zeros((len(parts), len(parts))),
    )


def _t_kept(channel: ChannelDesign) -> np.ndarray:
    """``t / t_shared``: the roots of ``t`` that are poles of the loop (the shared ones cancel in ``K``)."""
    return polynomials.deflate(channel.plant.t, channel.plant.t_shared)


def verify(
    F: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    channels: Sequence[ChannelDesign],
    K: StateSpace,
    Kd: StateSpace,
    dt_s: float,
    *,
    samples: int = DEFAULT_SAMPLES,
) -> Verification:
    """Poles (designed vs hidden), stability (continuous and sampled), decoupling, step and impulse metrics.

    Designed poles are paired with the nearest eigenvalues of ``A_cl``
    (:func:`match_poles`); ``pole_match_error`` is the worst relative
    distance. Every leftover (hidden) eigenvalue must be a mode the design
    cancelled: a plant pole or a root of a channel's cancelled factor;
    ``hidden_match_plant_error`` is the largest relative distance from a
    hidden eigenvalue to the nearest such root (0 when nothing is hidden, as
    for a plant whose ``det G0`` does not contain ``Δ``).
    ``samples`` (default 1500) is the number of steps of each channel's grid,
    whose horizon is 10 times the slowest designed time constant.
    """
    A_cl, B_r = closed_loop(F, G, H, K)
    poles = np.linalg.eigvals(A_cl)
    designed = tuple(np.roots(polynomials.multiply(_t_kept(ch), ch.p)) for ch in channels)
    hidden, pole_error = match_poles(poles, np.concatenate(designed))
    plant_poles = np.linalg.eigvals(F)
    candidates = np.concatenate([plant_poles, *[np.roots(ch.plant.cancelled) for ch in channels]])
    hidden_error = _nearest_error(hidden, candidates)
    stable = bool(np.all(poles.real < 0))
    radius = float(np.max(np.abs(np.linalg.eigvals(sampled_closed_loop(F, G, H, Kd, dt_s)))))
    n, m = F.shape[0], H.shape[0]
    C_y = np.hstack([H, np.zeros((m, K.order))])
    W = _disturbance_filters(channels)
    # Impulse loop: plant + controller + disturbance filters; y_meas = H x + C_w xw, e = -y_meas.
    nw = W.order
    A_imp = np.zeros((n + K.order + nw, n + K.order + nw))
    A_imp[: n + K.order, : n + K.order] = A_cl
    A_imp[:n, n + K.order:] = -G @ K.D @ W.C
    A_imp[n:n + K.order, n + K.order:] = -K.B @ W.C
    A_imp[n + K.order:, n + K.order:] = W.A
    step_metrics = []
    impulse_metrics = []
    coupling = 0.0
    for i in range(m):
        slowest = float(np.min(np.abs(designed[i].real)))
        horizon = HORIZON_TIME_CONSTANTS / slowest
        dt = horizon / samples
        t = np.arange(samples + 1) * dt
        states = _simulate(A_cl, np.zeros((A_cl.shape[0], 1)), B_r[:, [i]], dt, samples)[:, :, 0]
        y = states @ C_y.T
        error = np.eye(m)[i] - y
        u = states[:, n:] @ K.C.T + error @ K.D.T
        step_metrics.append(_metrics(t, y[:, i], u, step=True))
        others = [j for j in range(m) if j != i]
        if others:
            coupling = max(coupling, float(np.max(np.abs(y[:, others]))))
        x0 = np.zeros((A_imp.shape[0], 1))
        x0[n + K.order:, 0] = W.B[:, i]
        states = _simulate(A_imp, x0, None, dt, samples)[:, :, 0]
        y_meas = states[:, :n] @ H.T + states[:, n + K.order:] @ W.C.T
        u = states[:, n:n + K.order] @ K.C.T - y_meas @ K.D.T
        impulse_metrics.append(_metrics(t, y_meas[:, i], u, step=False))
    return Verification(
        poles=poles,
        designed_poles=designed,
        hidden_poles=hidden,
        plant_poles=plant_poles,
        pole_match_error=pole_error,
        hidden_match_plant_error=hidden_error,
        stable=stable,
        discrete_spectral_radius=radius,
        discrete_stable=radius < 1.0,
        coupling=coupling,
        step=tuple(step_metrics),
        impulse=tuple(impulse_metrics),
    )
