"""Predicted response of the sampled loop, from a controller file alone.

The linear loop the flown run is compared against (model units, deviations
from trim). The plant ``x' = F x + G u, y = H x`` is discretized exactly with
a zero-order hold over ``dt_s`` (:func:`design.discretize.zoh`); per tick
``k`` (time ``k dt_s``):

1. measure ``y_k = H x_k + w_k`` (``w`` an optional additive output disturbance),
2. ``e_k = r_k - y_k``,
3. ``u_k = C z_k + D e_k``, ``z_{k+1} = A z_k + B e_k`` (the controller file's discrete realization),
4. the plant advances one period with ``u_k`` held: ``x_{k+1} = Φ x_k + Γ u_k``.

No saturation, rate limit or anti-windup: this is the ideal (paper) loop,
the model the loop must reproduce while it stays inside its limits and while
the actuators are ideal.

:func:`simulate_flown_loop` is the loop as it flies: the same steps, but the
command comes from :class:`design.law.ControlLaw` (the very code the bridge
runs: rate and position limits, anti-windup), and the plant is the sampled
plant with the controller file's actuators (lags, servos, transport delays)
and the loop's own delay (:func:`design.loop.sampled_plant`).

Two ways to compute it: :func:`simulate_sampled_loop` steps it tick by tick
in Python and returns every signal (about 4 s for an hour at 100 Hz);
:func:`sampled_loop_outputs` returns only ``y`` and sums the same loop as one
linear recurrence with a parallel prefix scan in numpy (about 0.2 s for that
hour; equal to rounding). :func:`impulse_output_disturbance` is the paper's
output disturbance (3) of impulses, evaluated on a tick grid without one
matrix exponential per tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design.controller_file import ControllerFile
from design.discretize import zoh
from design.errors import DesignError
from design.law import ControlLaw
from design.loop import sampled_plant

#: Labels of the two predictions, for plots and summaries.
IDEAL_LABEL = "ideal (paper): linear, no actuators, no limits"
FLOWN_LABEL = "as flown: actuators, limits, anti-windup, loop delay"


@dataclass(frozen=True)
class SampledResponse:
    """Arrays over ticks ``k = 0..N-1`` (rows), model units, in the controller file's signal order.

    ``y_model`` measured outputs, ``e_model`` controller inputs ``r - y``,
    ``u_model`` actuator deviations from trim, ``x_plant`` plant states,
    ``t_s = k dt_s``.
    """

    t_s: np.ndarray
    y_model: np.ndarray
    u_model: np.ndarray
    e_model: np.ndarray
    x_plant: np.ndarray


def _as_2d(name: str, value: np.ndarray, rows: int, cols: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (rows, cols):
        raise DesignError(f"{name}: shape {arr.shape}, expected ({rows}, {cols})")
    return arr


def simulate_sampled_loop(
    controller: ControllerFile,
    setpoints_model: np.ndarray,
    *,
    x0_plant: np.ndarray | None = None,
    output_disturbance_model: np.ndarray | None = None,
) -> SampledResponse:
    """Run the linear sampled loop for ``N`` ticks (see the module docstring).

    Parameters
    ----------
    controller : a validated controller file (plant and discrete controller).
    setpoints_model : array ``(N, m)``
        References ``r_k`` as deviations from trim in model units.
    x0_plant : array ``(n,)``, optional
        Initial plant state (default zero); the controller state starts at zero.
    output_disturbance_model : array ``(N, m)``, optional
        Added to the measured outputs, ``y_k = H x_k + w_k``.
    """
    F, G, H = controller.plant_F, controller.plant_G, controller.plant_H
    n, m = F.shape[0], H.shape[0]
    r = np.asarray(setpoints_model, dtype=float)
    if r.ndim != 2 or r.shape[1] != m:
        raise DesignError(f"setpoints_model: shape {r.shape}, expected (N, {m})")
    steps = r.shape[0]
    w = np.zeros((steps, m)) if output_disturbance_model is None else _as_2d(
        "output_disturbance_model", output_disturbance_model, steps, m
    )
    x = np.zeros(n) if x0_plant is None else np.asarray(x0_plant, dtype=float).copy()
    if x.shape != (n,):
        raise DesignError(f"x0_plant: shape {x.shape}, expected ({n},)")
    Phi, Gam = zoh(F, G, controller.dt_s)
    A, B, C, D = controller.A, controller.B, controller.C, controller.D
    z = np.zeros(A.shape[0])
    ys = np.empty((steps, m))
    us = np.empty((steps, G.shape[1]))
    es = np.empty((steps, m))
    xs = np.empty((steps, n))
    for k in range(steps):
        y = H @ x + w[k]
        e = r[k] - y
        u = C @ z + D @ e
        ys[k], us[k], es[k], xs[k] = y, u, e, x
        z = A @ z + B @ e
        x = Phi @ x + Gam @ u
    return SampledResponse(
        t_s=np.arange(steps) * controller.dt_s, y_model=ys, u_model=us, e_model=es, x_plant=xs
    )


@dataclass(frozen=True)
class FlownResponse:
    """:class:`SampledResponse` of the loop as it flies, and where the law clipped a command (``saturated``)."""

    response: SampledResponse
    saturated: np.ndarray
    label: str = FLOWN_LABEL


def simulate_flown_loop(
    controller: ControllerFile,
    setpoints_model: np.ndarray,
    *,
    loop_delay_s: float = 0.0,
    anti_windup: str = "conditioning",
    anti_windup_gain: float = 1.0,
    output_disturbance_model: np.ndarray | None = None,
) -> FlownResponse:
    """The loop as it flies for ``N`` ticks from trim (module docstring); model units in and out.

    ``u_model`` is the command the law sent (limited), as a deviation from
    trim; ``x_plant`` the rigid plant's states (without the actuator and
    delay states). ``anti_windup`` and ``anti_windup_gain`` are the law's
    (:class:`design.law.ControlLaw`); ``loop_delay_s`` (default 0) is added to
    every actuator's delay. A version 1 controller file has no actuator
    description: its actuators are then ideal.
    """
    r = np.asarray(setpoints_model, dtype=float)
    m = len(controller.inputs)
    if r.ndim != 2 or r.shape[1] != m:
        raise DesignError(f"setpoints_model: shape {r.shape}, expected (N, {m})")
    steps = r.shape[0]
    w = np.zeros((steps, m)) if output_disturbance_model is None else _as_2d(
        "output_disturbance_model", output_disturbance_model, steps, m
    )
    plant = sampled_plant(controller.plant_F, controller.plant_G, controller.plant_H, controller.actuators,
                          controller.dt_s, extra_delay_s=loop_delay_s)
    outs = controller.outputs
    law = ControlLaw(
        A=controller.A, B=controller.B, C=controller.C, D=controller.D, dt_s=controller.dt_s,
        input_per_model_unit=[s.per_model_unit for s in controller.inputs], output_trim=[s.trim for s in outs],
        output_per_model_unit=[s.per_model_unit for s in outs], output_min=[s.min for s in outs],
        output_max=[s.max for s in outs], output_rate_limit_per_s=[s.rate_limit_per_s for s in outs],
        anti_windup=anti_windup, anti_windup_gain=anti_windup_gain,
    )
    y_trim = np.array([s.trim for s in controller.inputs])
    y_scale = np.array([s.per_model_unit for s in controller.inputs])
    u_trim = np.array([s.trim for s in outs])
    u_scale = np.array([s.per_model_unit for s in outs])
    n = controller.plant_F.shape[0]
    x = np.zeros(plant.order)
    ys, us, es, xs = (np.empty((steps, k)) for k in (m, len(outs), m, n))
    saturated = np.zeros((steps, len(outs)), dtype=bool)
    for k in range(steps):
        y = plant.C @ x + w[k]
        error = law.error_model(y_trim + y_scale * r[k], y_trim + y_scale * y)
        step = law.step(error)
        u = (np.array(step.command) - u_trim) / u_scale
        ys[k], us[k], es[k], xs[k], saturated[k] = y, u, error, x[:n], step.saturated
        x = plant.A @ x + plant.B @ u
    response = SampledResponse(t_s=np.arange(steps) * controller.dt_s, y_model=ys, u_model=us, e_model=es, x_plant=xs)
    return FlownResponse(response=response, saturated=saturated)


def sampled_loop_outputs(
    controller: ControllerFile, setpoints_model: np.ndarray, *, output_disturbance_model: np.ndarray | None = None
) -> np.ndarray:
    """``y_k`` (model units, ``(N, m)``) of :func:`simulate_sampled_loop` from zero state, by a prefix scan.

    The loop is one linear recurrence of the closed loop,

    .. math::

        s_k = \\begin{bmatrix} x_k \\\\ z_k \\end{bmatrix}, \\quad
        s_{k+1} = M s_k + N (r_k - w_k), \\quad y_k = H x_k + w_k,

        M = \\begin{bmatrix} \\Phi - \\Gamma D H & \\Gamma C \\\\ -B H & A \\end{bmatrix}, \\quad
        N = \\begin{bmatrix} \\Gamma D \\\\ B \\end{bmatrix}

    (from steps 1-4 of the module docstring). With ``s_0 = 0``,
    ``s_{k+1} = Σ_{i≤k} M^{k-i} N (r_i - w_i)``; pass ``j`` of the scan adds
    ``M^{2^j}`` times the partial sums ``2^j`` ticks earlier, so
    ``ceil(log2 N)`` passes of whole-array products give every sum. It sums
    in another order than the tick loop: equal to rounding (about 1e-15
    relative; ``tests/logs/test_logs_analysis.py`` checks it).
    """
    H = np.asarray(controller.plant_H, dtype=float)
    phi, gamma = zoh(np.asarray(controller.plant_F, dtype=float), np.asarray(controller.plant_G, dtype=float), controller.dt_s)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (controller.A, controller.B, controller.C, controller.D))
    M = np.block([[phi - gamma @ D @ H, gamma @ C], [-B @ H, A]])
    N = np.vstack([gamma @ D, B])
    r = np.asarray(setpoints_model, dtype=float)
    if r.ndim != 2 or r.shape[1] != H.shape[0]:
        raise DesignError(f"setpoints_model: shape {r.shape}, expected (N, {H.shape[0]})")
    w = np.zeros_like(r) if output_disturbance_model is None else _as_2d(
        "output_disturbance_model", output_disturbance_model, *r.shape
    )
    sums = (r - w) @ N.T
    n = len(sums)
    shifted = np.empty_like(sums)  # one buffer for every pass's product (no 30 MB temporaries per pass)
    power = M
    shift = 1
    while shift < n:
        np.matmul(sums[:-shift], power.T, out=shifted[: n - shift])
        sums[shift:] += shifted[: n - shift]
        power = power @ power
        shift *= 2
    n_plant = H.shape[1]
    x = np.vstack([np.zeros((1, n_plant)), sums[:-1, :n_plant]])
    return x @ H.T + w


#: Largest ``|A τ|`` (1-norm) a Taylor series of ``e^{Aτ}`` is summed over in :func:`impulse_response`.
_TAYLOR_NORM = 0.25


def impulse_response(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """``L⁻¹[num/den](t)`` at the times ``t_s >= 0`` (polynomials highest power first, ``deg num <= deg den``).

    The realization is the controllable canonical form (``A`` companion with
    first row ``-den[1:]/den[0]``, ``B = e_1``, ``C = num[1:] - num[0] den[1:]``
    after dividing both by ``den[0]``, as ``scipy.signal.tf2ss``) and the
    response ``C e^{A t} B``; a direct term ``num[0]/den[0]`` (an impulse at
    ``t = 0``) is left out.

    Evaluated on a grid without one matrix exponential per time: with ``h``
    the median spacing of ``t_s`` (at most ``8 len(t_s) + 64`` steps to the
    last time), ``t = k h + ρ``, ``|ρ| <= h/2``; ``e^{A k h} B`` for every
    ``k`` comes from ``P[m + i] = e^{A m h} P[i]`` for ``m = 1, 2, 4, ...``
    (each ``e^{A m h}`` one ``scipy.linalg.expm``, so a row is at most
    ``log2 k`` products away from an exact exponential), then ``e^{A ρ}`` by
    its Taylor series in sub-steps of ``|A ρ| <= 1/4``. Agrees with ``C
    expm(A t) B`` evaluated time by time to about 1e-15 relative.
    """
    den_n = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num_n = np.trim_zeros(np.asarray(num, dtype=float), "f")
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise DesignError(f"impulse_response: t_s must be 1-D, got shape {t.shape}")
    if len(den_n) == 0:
        raise DesignError("impulse_response: the denominator is the zero polynomial")
    if len(num_n) > len(den_n):
        raise DesignError(f"impulse_response: improper {len(num_n) - 1}/{len(den_n) - 1} transfer function")
    if len(t) and not (np.all(np.isfinite(t)) and t.min() >= 0.0):
        raise DesignError(f"impulse_response: times must be finite and >= 0, got min {t.min()!r}")
    order = len(den_n) - 1
    if order == 0 or len(t) == 0 or not num_n.any():
        return np.zeros(len(t))
    num_n, den_n = num_n / den_n[0], den_n / den_n[0]
    num_n = np.concatenate([np.zeros(order + 1 - len(num_n)), num_n])
    A = np.zeros((order, order))
    A[0, :] = -den_n[1:]
    A[1:, :-1] = np.eye(order - 1)
    B = np.zeros(order)
    B[0] = 1.0
    C = num_n[1:] - num_n[0] * den_n[1:]

    t_max = float(t.max())
    spacing = np.diff(np.sort(t))
    spacing = spacing[spacing > 0.0]
    h = float(np.median(spacing)) if len(spacing) else max(t_max, 1.0)
    h = max(h, t_max / (8 * len(t) + 64))
    k = np.rint(t / h).astype(np.int64)
    rho = t - k * h
    P = np.empty((int(k.max()) + 1, order))
    P[0] = B
    m = 1
    while m < len(P):
        count = min(m, len(P) - m)
        np.matmul(P[:count], scipy.linalg.expm(A * (h * m)).T, out=P[m : m + count])
        m *= 2
    x = P[k]
    norm = float(np.abs(A).sum(axis=0).max())
    substeps = max(1, math.ceil(norm * float(np.abs(rho).max()) / _TAYLOR_NORM))
    step = (rho / substeps)[:, None]
    largest = norm * float(np.abs(step).max())  # <= _TAYLOR_NORM
    terms, bound = 0, 1.0  # bound: largest^j / j!, the size of term j relative to x
    while bound > np.finfo(float).eps / 16:
        terms += 1
        bound *= largest / terms
    for _ in range(substeps):
        total, term = x.copy(), x
        for j in range(1, terms + 1):
            term = (term @ A.T) * (step / j)
            total += term
        x = total
    return x @ C


def impulse_output_disturbance(
    controller: ControllerFile, impulses: Sequence[tuple[float, Sequence[float]]], t_s: np.ndarray
) -> np.ndarray:
    """Output disturbance ``w`` (model units, ``(N, m)``) of impulses ``(at_s, e0)`` on the tick times ``t_s``.

    Paper (3): ``w_i(t) = L⁻¹[t_i/ψ_i] e0_i`` (``t_i``, ``ψ_i`` from the
    controller file's ``design.channels``), summed over the impulses. An
    impulse at ``at_s`` is sent at the first tick ``k0`` with ``t_s >=
    at_s`` (to 1 ns) and seen from the next tick on, at ``t_s[k] - t_s[k0]``
    (as the loop applies it to the simulator). ``t_s`` must be increasing.
    """
    t = np.asarray(t_s, dtype=float)
    channels = controller.document["design"]["channels"]
    m = len(controller.inputs)
    w = np.zeros((len(t), m))
    for at_s, e0 in impulses:
        if len(e0) != m:
            raise DesignError(f"impulse at {at_s} s: e0 has {len(e0)} values, the controller has {m} channels")
        k0 = int(np.searchsorted(t, at_s - 1e-9))
        if k0 + 1 >= len(t):
            continue
        for i in range(m):
            if e0[i] != 0.0:
                w[k0 + 1 :, i] += e0[i] * impulse_response(channels[i]["t"], channels[i]["psi"], t[k0 + 1 :] - t[k0])
    return w
