"""The whole design, steps 1-5, from an :class:`~design.aircraft_file.Aircraft` to a :class:`ControllerDesign`.

1. ``G(s) = G0/Δ`` (23), ``adj G0``, ``det G0`` — :mod:`design.transfer`.
2. Decoupler ``N`` (24) and channels ``ψ_i, m_i`` (25) — :mod:`design.decoupling`.
3. Per channel ``p`` (6), ``a, c`` (11), ``b`` (7), ``J*`` (20) — :mod:`design.channel`.
4. ``K(s) = N(s) diag(a_i/c_i)`` minimal — :mod:`design.statespace`; Tustin
   at ``rate_hz`` — :mod:`design.discretize`.
5. Closed-loop verification — :mod:`design.verification`.

The design refuses (DesignError) a closed loop that is unstable, continuous
or sampled, so no controller file is ever written for one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from design import polynomials
from design.aircraft_file import Aircraft
from design.channel import ChannelDesign, design_channel
from design.decoupling import DecouplerEntry, decoupled_channels, decoupler
from design.discretize import check_rate, tustin
from design.errors import DesignError
from design.statespace import DEFAULT_MINREAL_RTOL, StateSpace, controller_realization
from design.transfer import DEFAULT_CLEANUP_RTOL, TransferMatrix, transfer_matrix
from design.verification import DEFAULT_SAMPLES, Verification, verify

#: Tolerances of the pipeline and their defaults (keyword arguments of :func:`design_controller`).
DEFAULT_TOLERANCES: dict[str, float] = {
    "cleanup_rtol": DEFAULT_CLEANUP_RTOL,
    "cancel_rtol": polynomials.DEFAULT_CANCEL_TOLERANCE,
    "minreal_rtol": DEFAULT_MINREAL_RTOL,
    "pole_rtol": 1e-8,
}


@dataclass(frozen=True)
class ControllerDesign:
    """Everything the design produced, for the report and the controller file.

    ``continuous`` is ``K(s)`` from the error ``e = r - y`` (model units, in
    output order) to the actuator deviations ``u`` (model units, in input
    order); ``discrete`` its Tustin realization for ``dt_s = 1 / rate_hz``.
    """

    aircraft: Aircraft
    rate_hz: float
    dt_s: float
    prewarp_rad_s: float | None
    transfer: TransferMatrix
    decoupler: tuple[tuple[DecouplerEntry, ...], ...]
    channels: tuple[ChannelDesign, ...]
    continuous: StateSpace
    discrete: StateSpace
    verification: Verification
    tolerances: dict[str, Any] = field(default_factory=dict)


def design_controller(
    aircraft: Aircraft,
    *,
    rate_hz: float = 50.0,
    prewarp_rad_s: float | None = None,
    samples: int = DEFAULT_SAMPLES,
    **tolerances: float,
) -> ControllerDesign:
    """Design, realise, discretize and verify the controller of ``aircraft``.

    Parameters
    ----------
    aircraft : a validated aircraft file.
    rate_hz : float, default 50
        Loop rate the discrete controller is for, 10..400 Hz.
    prewarp_rad_s : float or None, default None
        Tustin pre-warping frequency (None: plain Tustin, see :mod:`design.discretize`).
    samples : int, default 1500
        Steps of each channel's verification time grid.
    **tolerances
        ``cleanup_rtol`` (1e-10), ``cancel_rtol`` (1e-8), ``minreal_rtol``
        (1e-9), ``pole_rtol`` (1e-8: largest relative distance allowed between
        the roots of ``t_i p_i`` and the closed-loop eigenvalues, and between
        the hidden modes and the plant's poles); see :data:`DEFAULT_TOLERANCES`.

    Raises
    ------
    DesignError
        For a rate outside 10..400 Hz, an unknown tolerance, a singular plant,
        broken assumption (ii), an unstable closed loop, or a closed loop whose
        poles are not the designed ones plus the plant's (verification failed).
    """
    rate_hz = check_rate(rate_hz)
    unknown = sorted(set(tolerances) - set(DEFAULT_TOLERANCES))
    if unknown:
        raise DesignError(f"unknown tolerance(s) {unknown}; allowed: {sorted(DEFAULT_TOLERANCES)}")
    tol = {**DEFAULT_TOLERANCES, **tolerances}
    for key, value in tol.items():
        if not (isinstance(value, (int, float)) and 0.0 < value < 1.0):
            raise DesignError(f"tolerance {key} must be in (0, 1), got {value!r}")
    transfer = transfer_matrix(
        aircraft.F, aircraft.G, aircraft.H, cleanup_rtol=tol["cleanup_rtol"], cancel_rtol=tol["cancel_rtol"]
    )
    entries = decoupler(transfer, aircraft.channels, cancel_rtol=tol["cancel_rtol"])
    plants = decoupled_channels(transfer, aircraft.channels, cancel_rtol=tol["cancel_rtol"])
    channels = tuple(design_channel(plant) for plant in plants)
    continuous = controller_realization(
        _controller_columns(transfer, aircraft, channels), minreal_rtol=tol["minreal_rtol"], cancel_rtol=tol["cancel_rtol"]
    )
    dt_s = 1.0 / rate_hz
    discrete = tustin(continuous, dt_s, prewarp_rad_s=prewarp_rad_s)
    verification = verify(aircraft.F, aircraft.G, aircraft.H, channels, continuous, discrete, dt_s, samples=samples)
    if not verification.pole_match_error <= tol["pole_rtol"]:
        raise DesignError(
            f"verification failed: the closed-loop eigenvalues differ from the roots of t_i p_i by "
            f"{verification.pole_match_error:.3g} (relative), allowed {tol['pole_rtol']:g}"
        )
    if not verification.hidden_match_plant_error <= tol["pole_rtol"]:
        raise DesignError(
            f"verification failed: the hidden closed-loop modes {np.round(verification.hidden_poles, 6).tolist()} "
            f"are not modes the design cancelled (plant poles {np.round(verification.plant_poles, 6).tolist()} "
            "or roots cancelled from a channel) "
            f"(relative distance {verification.hidden_match_plant_error:.3g}, allowed {tol['pole_rtol']:g})"
        )
    if not verification.stable:
        unstable = [complex(p) for p in verification.poles if p.real >= 0]
        raise DesignError(f"the continuous closed loop is unstable: poles {unstable} (hidden plant modes cannot be moved by N)")
    if not verification.discrete_stable:
        raise DesignError(
            f"the sampled closed loop at {rate_hz:g} Hz is unstable (spectral radius "
            f"{verification.discrete_spectral_radius:.6g} >= 1); raise the rate"
        )
    return ControllerDesign(
        aircraft=aircraft,
        rate_hz=rate_hz,
        dt_s=dt_s,
        prewarp_rad_s=prewarp_rad_s,
        transfer=transfer,
        decoupler=entries,
        channels=channels,
        continuous=continuous,
        discrete=discrete,
        verification=verification,
        tolerances=tol,
    )


def _controller_columns(
    transfer: TransferMatrix, aircraft: Aircraft, channels: tuple[ChannelDesign, ...]
) -> list[tuple[list[np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """Column ``j`` of ``K = N diag(a/c)``: numerators ``adj G0[i][j] k_j n_j a_j``, denominator factors ``(d_j, c_j)``."""
    m = transfer.size
    columns = []
    for j, (choice, channel) in enumerate(zip(aircraft.channels, channels)):
        nums = [polynomials.multiply(transfer.adj_G0[i][j], [choice.k], choice.n, channel.a) for i in range(m)]
        columns.append((nums, (choice.d, channel.c)))
    return columns
