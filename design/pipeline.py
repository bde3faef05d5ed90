"""The whole design, steps 1-5, from an :class:`~design.aircraft_file.Aircraft` to a :class:`ControllerDesign`.

1. ``G(s) = G0/Δ`` (23), ``adj G0``, ``det G0`` — :mod:`design.transfer`.
2. Decoupler ``N`` (24) and channels ``ψ_i, m_i`` (25) — :mod:`design.decoupling`.
3. Per channel ``p`` (6), ``a, c`` (11), ``b`` (7), ``J*`` (20) — :mod:`design.channel`.
4. ``K(s) = N(s) diag(a_i/c_i)`` minimal — :mod:`design.statespace`; Tustin
   at ``rate_hz`` — :mod:`design.discretize`.
5. Closed-loop verification — :mod:`design.verification`.
6. The loop as it flies (actuators, delays, limits): margins, authority,
   hidden modes and the verdict — :mod:`design.assessment`.

Steps 1-5 run on the design model: the aircraft's plant, or with
``actuators = "in-model"`` (the default when the file describes lags or
servos) the plant augmented with them (:mod:`design.actuators`), to which the
paper's method is applied unchanged. The design refuses (DesignError) a
design-model loop that is unstable, continuous or sampled; step 6 judges the
design against the aircraft with its actuators and says fly / fly with care /
do not fly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from design import polynomials
from design.actuators import actuator_poles, augment_plant, has_dynamics
from design.aircraft_file import Aircraft, ChannelChoice
from design.assessment import AssessmentOptions, assess
from design.channel import ChannelDesign, design_channel
from design.decoupling import DecouplerEntry, decoupled_channels, decoupler
from design.degrees import DEFAULT_FAST_POLE_FACTOR, added_pole_roots, degree_shortfall, fast_pole_rad_s, raise_degrees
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


#: Values of the ``actuators`` argument of :func:`design_controller` (None: the aircraft file's ``[design] actuators``).
ACTUATOR_MODES = ("in-model", "ignore")


@dataclass(frozen=True)
class ControllerDesign:
    """Everything the design produced, for the report and the controller file.

    ``continuous`` is ``K(s)`` from the error ``e = r - y`` (model units, in
    output order) to the actuator commands ``u`` (deviations, model units, in
    input order); ``discrete`` its Tustin realization for ``dt_s = 1 / rate_hz``.
    ``actuator_mode`` says whether the actuators' lags and servos were in the
    design model (``"in-model"``: ``plant_F, plant_G, plant_H`` are the
    augmented plant of :func:`design.actuators.augment_plant`) or not
    (``"ignore"``: the aircraft's rigid-body plant). ``choices`` are the
    channel choices the design used (the file's, or with fast poles added,
    ``added_poles[j]`` rad/s, by :func:`design.degrees.raise_degrees`).
    ``assessment`` is :func:`design.assessment.assess` of the design: the loop
    as it flies, with the actuators, whatever ``actuator_mode`` is.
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
    actuator_mode: str = "ignore"
    choices: tuple[ChannelChoice, ...] = ()
    added_poles: tuple[tuple[float, ...], ...] = ()
    plant_F: np.ndarray | None = None
    plant_G: np.ndarray | None = None
    plant_H: np.ndarray | None = None
    assessment: Any = None


def _tolerances(tolerances: dict[str, float]) -> dict[str, float]:
    unknown = sorted(set(tolerances) - set(DEFAULT_TOLERANCES))
    if unknown:
        raise DesignError(f"unknown tolerance(s) {unknown}; allowed: {sorted(DEFAULT_TOLERANCES)}")
    tol = {**DEFAULT_TOLERANCES, **tolerances}
    for key, value in tol.items():
        if not (isinstance(value, (int, float)) and 0.0 < value < 1.0):
            raise DesignError(f"tolerance {key} must be in (0, 1), got {value!r}")
    return tol


def design_plant(aircraft: Aircraft, actuators: str | None) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """``(mode, F, G, H)`` the design uses: the aircraft's plant, augmented by its actuators when ``"in-model"``.

    ``actuators`` None takes the aircraft file's ``[design] actuators``
    (default ``"in-model"``); a file without lags or servos designs against
    the rigid plant either way and reports ``"ignore"``.
    """
    mode = aircraft.design_actuators if actuators is None else actuators
    if mode not in ACTUATOR_MODES:
        raise DesignError(f"actuators = {mode!r}; allowed: {list(ACTUATOR_MODES)}")
    if mode == "in-model" and aircraft.actuators and has_dynamics(aircraft.actuators):
        return (mode, *augment_plant(aircraft.F, aircraft.G, aircraft.H, aircraft.actuators))
    return "ignore", aircraft.F, aircraft.G, aircraft.H


def _choices(
    aircraft: Aircraft, transfer: TransferMatrix, F: np.ndarray, *, raise_to_proper: bool, factor: float,
    cancel_rtol: float, mode: str,
) -> tuple[tuple[ChannelChoice, ...], tuple[tuple[float, ...], ...]]:
    """The channel choices to design with: the file's, or raised (:mod:`design.degrees`) when asked and needed."""
    shortfall = degree_shortfall(transfer, aircraft.channels, cancel_rtol=cancel_rtol)
    if not any(shortfall):
        return aircraft.channels, tuple(() for _ in aircraft.channels)
    if not raise_to_proper:
        needs = "; ".join(
            f"d_{j + 1} ({c.output}) has degree {polynomials.degree(c.d)}, the lowest that works is "
            f"{polynomials.degree(c.d) + k}"
            for j, (c, k) in enumerate(zip(aircraft.channels, shortfall, strict=True)) if k
        )
        plant = "the plant with its actuators in the model" if mode == "in-model" else "the plant"
        raise DesignError(
            f"N(s) (24) would be improper for {plant}: {needs}; raise them in [[design.channels]] or pass "
            f"raise_degrees=True (--raise-degrees) to add fast poles ({factor:g} x the fastest actuator pole)"
        )
    actuator = actuator_poles(aircraft.actuators) if mode == "in-model" else np.zeros(0)
    mu = fast_pole_rad_s(actuator, np.linalg.eigvals(F), factor=factor)
    added = tuple(added_pole_roots(k, mu) for k in shortfall)
    return raise_degrees(aircraft.channels, shortfall, mu), added


def design_controller(
    aircraft: Aircraft,
    *,
    rate_hz: float = 50.0,
    prewarp_rad_s: float | None = None,
    samples: int = DEFAULT_SAMPLES,
    actuators: str | None = None,
    raise_degrees: bool = False,
    fast_pole_factor: float = DEFAULT_FAST_POLE_FACTOR,
    assessment: AssessmentOptions | None = None,
    **tolerances: float,
) -> ControllerDesign:
    """Design, realise, discretize, verify and assess the controller of ``aircraft``.

    Parameters
    ----------
    aircraft : a validated aircraft file.
    rate_hz : float, default 50
        Loop rate the discrete controller is for, 10..400 Hz.
    prewarp_rad_s : float or None, default None
        Tustin pre-warping frequency (None: plain Tustin, see :mod:`design.discretize`).
    samples : int, default 1500
        Steps of each channel's verification time grid.
    actuators : "in-model", "ignore" or None (default: the file's ``[design] actuators``, itself "in-model")
        Whether the actuators' lags and servos are in the design model (:func:`design_plant`).
    raise_degrees : bool, default False
        When ``N`` (24) would be improper, add fast poles to ``d_j`` (and ``t_j``)
        instead of refusing (:mod:`design.degrees`; ``fast_pole_factor`` default 10).
    assessment : the thresholds of :func:`design.assessment.assess` (default :class:`AssessmentOptions()`).
    **tolerances
        ``cleanup_rtol`` (1e-10), ``cancel_rtol`` (1e-8), ``minreal_rtol``
        (1e-9), ``pole_rtol`` (1e-8: largest relative distance allowed between
        the roots of ``t_i p_i`` and the closed-loop eigenvalues, and between
        the hidden modes and the plant's poles); see :data:`DEFAULT_TOLERANCES`.

    Raises
    ------
    DesignError
        For a rate outside 10..400 Hz, an unknown tolerance, a singular plant,
        broken assumption (ii), an improper ``N`` (unless ``raise_degrees``),
        an unstable closed loop of the design model, or a closed loop whose
        poles are not the designed ones plus the plant's (verification failed). A loop stable as
        designed but not with the actuators is *not* refused: its assessment says "do not fly".
    """
    rate_hz = check_rate(rate_hz)
    tol = _tolerances(tolerances)
    mode, F, G, H = design_plant(aircraft, actuators)
    transfer = transfer_matrix(F, G, H, cleanup_rtol=tol["cleanup_rtol"], cancel_rtol=tol["cancel_rtol"])
    choices, added = _choices(aircraft, transfer, F, raise_to_proper=raise_degrees, factor=fast_pole_factor,
                              cancel_rtol=tol["cancel_rtol"], mode=mode)
    channels, continuous, discrete = _regulator(transfer, choices, tol, 1.0 / rate_hz, prewarp_rad_s)
    verification = verify(F, G, H, channels, continuous, discrete, 1.0 / rate_hz, samples=samples)
    _check(verification, tol, rate_hz)
    design = ControllerDesign(
        aircraft=aircraft, rate_hz=rate_hz, dt_s=1.0 / rate_hz, prewarp_rad_s=prewarp_rad_s, transfer=transfer,
        decoupler=decoupler(transfer, choices, cancel_rtol=tol["cancel_rtol"]), channels=channels,
        continuous=continuous, discrete=discrete, verification=verification, tolerances=tol, actuator_mode=mode,
        choices=choices, added_poles=added, plant_F=F, plant_G=G, plant_H=H,
    )
    return replace(design, assessment=assess(design, assessment or AssessmentOptions()))


def _regulator(
    transfer: TransferMatrix, choices: tuple[ChannelChoice, ...], tol: dict[str, float], dt_s: float,
    prewarp_rad_s: float | None,
) -> tuple[tuple[ChannelDesign, ...], StateSpace, StateSpace]:
    """Channels (25), their designs (6), (11), (7), (20), and ``K(s)`` realised and discretized."""
    plants = decoupled_channels(transfer, choices, cancel_rtol=tol["cancel_rtol"])
    channels = tuple(design_channel(plant) for plant in plants)
    continuous = controller_realization(
        _controller_columns(transfer, choices, channels), minreal_rtol=tol["minreal_rtol"],
        cancel_rtol=tol["cancel_rtol"],
    )
    return channels, continuous, tustin(continuous, dt_s, prewarp_rad_s=prewarp_rad_s)


def _check(verification: Verification, tol: dict[str, float], rate_hz: float) -> None:
    """Refuse a design model loop whose poles are not the designed ones, or that is unstable."""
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
        raise DesignError(
            f"the continuous closed loop is unstable: poles {unstable} (hidden plant modes cannot be moved by N)"
        )
    if not verification.discrete_stable:
        raise DesignError(
            f"the sampled closed loop at {rate_hz:g} Hz is unstable (spectral radius "
            f"{verification.discrete_spectral_radius:.6g} >= 1); raise the rate"
        )


def _controller_columns(
    transfer: TransferMatrix, choices: tuple[ChannelChoice, ...], channels: tuple[ChannelDesign, ...]
) -> list[tuple[list[np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """Column ``j`` of ``K = N diag(a/c)``: numerators ``adj G0[i][j] k_j n_j a_j``, denominator ``(d_j, c_j)``."""
    m = transfer.size
    columns = []
    for j, (choice, channel) in enumerate(zip(choices, channels, strict=True)):
        nums = [polynomials.multiply(transfer.adj_G0[i][j], [choice.k], choice.n, channel.a) for i in range(m)]
        columns.append((nums, (choice.d, channel.c)))
    return columns
