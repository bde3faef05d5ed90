"""Starter design choices for both channels, picked by a stated rule the design accepts.

The rule: the choice structure of ``design/aircraft/navion.toml`` (a
general-aviation aircraft), with every designer pole and zero multiplied by a
time-scale factor ``sigma`` (airspeed and pitch channel alike)::

    airspeed: n = s + 0.8 sigma, d = s (s + 0.5 sigma)(s + sigma),
              t = (s + 0.3 sigma)(s + 1.5 sigma), q = 10
    pitch:    n = 1, d = s (s + 2 sigma)(s + 3 sigma),
              t = (s + 1.2 sigma)(s + 4 sigma), q = 20

and each decoupler gain ``k_i`` chosen so that the decoupled channel (25)
``k_i n_i det G0 / (d_i Delta)`` has magnitude 1 at the channel's slowest
``t`` root, ``omega_i = 0.3 sigma`` (airspeed) and ``1.2 sigma`` (pitch) rad/s
(navion's fixed k = 0.01, 0.1 suit only navion's units and size: on the 737
they leave a closed-loop pole at -0.0004 1/s);

taking, of the ``sigma`` in :data:`SCALES` that ``design.pipeline.design_controller``
accepts at ``rate_hz`` and whose predicted peak actuator demand for the
reference steps (1 m/s of airspeed, 1 degree of pitch) stays within each
actuator's headroom ``min(max - trim, trim - min)``, the one whose sampled loop *with the measured
actuators* (each first-order lag a state, each transport delay a shift
register of whole controller steps) has the smallest spectral radius, which
must be below 1 (ties: the slower). The design itself does not see the
actuators yet (issue 19); this is what keeps an engine lag from making the
starter choice oscillate. (Measured on c172p at 100 KCAS/4000 ft, engine lag
1.1 s + 0.36 s delay: radius 0.99985 at sigma 0.7, 0.99964 at 1, 0.99950 at
1.5, 0.99951 at 2; the hidden phugoid alone is 0.99945.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from design.aircraft_file import Aircraft
from design.errors import DesignError
from design.pipeline import ControllerDesign, design_controller
from design.transfer import transfer_matrix
from hil.jsbsim.actuators import ActuatorFit
from hil.jsbsim.errors import JSBSimError
from hil.jsbsim.validate import augmented, zoh

#: Time-scale factors tried, slowest first.
SCALES = (0.5, 0.7, 1.0, 1.5, 2.0)


#: Where each channel's decoupled magnitude is set to 1: its slowest t root, per unit sigma (rad/s).
_UNIT_GAIN_AT = (0.3, 1.2)


def channels(sigma: float, k: Sequence[float] = (0.01, 0.1)) -> list[dict[str, Any]]:
    """The two ``[[design.channels]]`` tables for time-scale ``sigma`` and gains ``k`` (see module doc)."""
    s = float(sigma)
    return [
        {
            "output": "airspeed",
            "k": float(k[0]),
            "n": {"roots": [-0.8 * s]},
            "d": {"roots": [0.0, -0.5 * s, -1.0 * s]},
            "t": {"roots": [-0.3 * s, -1.5 * s]},
            "q": 10.0,
        },
        {
            "output": "pitch",
            "k": float(k[1]),
            "n": {"coefficients": [1.0]},
            "d": {"roots": [0.0, -2.0 * s, -3.0 * s]},
            "t": {"roots": [-1.2 * s, -4.0 * s]},
            "q": 20.0,
        },
    ]


def unit_gains(aircraft: Aircraft, sigma: float) -> tuple[float, float]:
    """``k_i`` with ``|k_i n_i det G0 / (d_i Delta)| = 1`` at ``s = j w_i``, ``w_i`` of :data:`_UNIT_GAIN_AT`."""
    tm = transfer_matrix(aircraft.F, aircraft.G, aircraft.H)
    gains = []
    for table, at in zip(channels(sigma), _UNIT_GAIN_AT, strict=True):
        s = 1j * at * sigma
        n = np.polyval(_poly(table["n"]), s)
        d = np.polyval(_poly(table["d"]), s)
        magnitude = abs(n * np.polyval(tm.det_G0, s) / (d * np.polyval(tm.delta, s)))
        if not np.isfinite(magnitude) or magnitude == 0.0:
            raise JSBSimError(
                f"the decoupled {table['output']} channel has no gain at {at * sigma:g} rad/s (det G0 = 0 there)"
            )
        gains.append(1.0 / magnitude)
    return gains[0], gains[1]


def _poly(table: dict[str, Any]) -> np.ndarray:
    return np.poly(table["roots"]) if "roots" in table else np.asarray(table["coefficients"], dtype=float)


def rule_text(sigma: float, rate_hz: float) -> str:
    return (
        f"navion.toml's choices with every designer root scaled by sigma = {sigma:g} and each k_i giving the "
        f"decoupled channel unit gain at its slowest t root: of sigma in {list(SCALES)}, "
        f"the one the design accepts at {rate_hz:g} Hz, "
        "within the actuators' headroom for 1 m/s and 1 deg steps, whose sampled loop with the measured actuator lags "
        "and delays has the smallest spectral radius (hil/jsbsim/choices.py)"
    )


def loop_radius_with_actuators(aircraft: Aircraft, design: ControllerDesign, actuators: Sequence[ActuatorFit]) -> float:
    """Spectral radius of the sampled loop: plant + actuator lags (ZOH), delays as shift registers, discrete K."""
    a, b = augmented(aircraft.F, aircraft.G, actuators)
    h = np.hstack([aircraft.H, np.zeros((aircraft.H.shape[0], a.shape[0] - aircraft.F.shape[0]))])
    dt = design.dt_s
    phi, gam = zoh(a, b, dt)
    shifts = [round(act.delay_s / dt) for act in actuators]
    n, m, nd = phi.shape[0], gam.shape[1], sum(shifts)
    kd = design.discrete
    nk = kd.A.shape[0]
    total = n + nd + nk
    big = np.zeros((total, total))
    big[:n, :n] = phi
    # the controller's command u[k] = C xk[k] - D H x[k] (e = r - y with r = 0), per input delayed or direct
    u_rows = np.hstack([-kd.D @ h, np.zeros((m, nd)), kd.C])  # command as a function of the loop state
    offset = n
    for j, shift in enumerate(shifts):
        if shift == 0:
            big[:n] += np.outer(gam[:, j], u_rows[j])
            continue
        # register r_1..r_shift: r_1[k+1] = u_j[k], r_i[k+1] = r_{i-1}[k]; the plant sees r_shift
        big[offset, :] += u_rows[j]
        for i in range(1, shift):
            big[offset + i, offset + i - 1] = 1.0
        big[:n, offset + shift - 1] += gam[:, j]
        offset += shift
    big[n + nd :, :n] = -kd.B @ h
    big[n + nd :, n + nd :] = kd.A
    return float(np.max(np.abs(np.linalg.eigvals(big))))


#: Reference steps of the authority check, engineering units per output (m/s, rad).
REFERENCE_STEPS = {"airspeed": 1.0, "pitch": np.radians(1.0)}


def _authority_exceeded(aircraft: Aircraft, design: ControllerDesign) -> str:
    """'' if every reference step's peak actuator demand fits the headroom, else what does not."""
    problems = []
    for output, metrics in zip(aircraft.outputs, design.verification.step, strict=True):
        step_model = REFERENCE_STEPS[output.name] / output.per_model_unit
        for signal, peak in zip(aircraft.inputs, metrics.peak_actuator, strict=True):
            demand = abs(float(peak)) * step_model * signal.per_model_unit
            headroom = min(signal.max - signal.trim, signal.trim - signal.min)
            if demand > headroom:
                problems.append(
                    f"a {REFERENCE_STEPS[output.name]:.3g} {output.unit} {output.name} step needs {demand:.3g} "
                    f"{signal.unit} of {signal.name}, headroom {headroom:.3g}"
                )
    return "; ".join(problems)


@dataclass(frozen=True)
class StarterChoice:
    sigma: float
    channels: list[dict[str, Any]]
    loop_radius_with_actuators: float
    rule: str


def pick(
    build: Callable[[list[dict[str, Any]]], Aircraft],
    actuators: Sequence[ActuatorFit],
    *,
    rate_hz: float = 50.0,
) -> StarterChoice:
    """The scale of :data:`SCALES` picked by the rule (module doc); :class:`JSBSimError` if none passes."""
    tried = []
    best: StarterChoice | None = None
    plant = build(channels(1.0))
    for sigma in SCALES:
        try:
            chosen = channels(sigma, unit_gains(plant, sigma))
            aircraft = build(chosen)
            design = design_controller(aircraft, rate_hz=rate_hz)
        except DesignError as exc:
            tried.append(f"sigma {sigma:g}: design refused ({exc})")
            continue
        over = _authority_exceeded(aircraft, design)
        if over:
            tried.append(f"sigma {sigma:g}: {over}")
            continue
        radius = loop_radius_with_actuators(aircraft, design, actuators)
        tried.append(f"sigma {sigma:g}: loop with actuators spectral radius {radius:.6f}")
        if radius < 1.0 and (best is None or radius < best.loop_radius_with_actuators):
            best = StarterChoice(sigma, chosen, radius, rule_text(sigma, rate_hz))
    if best is None:
        raise JSBSimError("no starter design choice passed: " + "; ".join(tried))
    return best
