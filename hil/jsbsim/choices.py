"""Starter design choices for both channels, picked by a stated rule the design accepts.

The rule: the choice structure of ``design/aircraft/navion.toml`` (a
general-aviation aircraft), with every designer pole and zero multiplied by a
time-scale factor ``sigma`` (airspeed and pitch channel alike)::

    airspeed: k = 0.01, n = s + 0.8 sigma, d = s (s + 0.5 sigma)(s + sigma),
              t = (s + 0.3 sigma)(s + 1.5 sigma), q = 10
    pitch:    k = 0.1,  n = 1, d = s (s + 2 sigma)(s + 3 sigma),
              t = (s + 1.2 sigma)(s + 4 sigma), q = 20

taking, of the ``sigma`` in :data:`SCALES` that ``design.pipeline.design_controller``
accepts at ``rate_hz``, the one whose sampled loop *with the measured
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
from hil.jsbsim.actuators import ActuatorFit
from hil.jsbsim.errors import JSBSimError
from hil.jsbsim.validate import augmented, zoh

#: Time-scale factors tried, slowest first.
SCALES = (0.5, 0.7, 1.0, 1.5, 2.0)


def channels(sigma: float) -> list[dict[str, Any]]:
    """The two ``[[design.channels]]`` tables for time-scale ``sigma`` (see module doc)."""
    s = float(sigma)
    return [
        {"output": "airspeed", "k": 0.01, "n": {"roots": [-0.8 * s]}, "d": {"roots": [0.0, -0.5 * s, -1.0 * s]},
         "t": {"roots": [-0.3 * s, -1.5 * s]}, "q": 10.0},
        {"output": "pitch", "k": 0.1, "n": {"coefficients": [1.0]}, "d": {"roots": [0.0, -2.0 * s, -3.0 * s]},
         "t": {"roots": [-1.2 * s, -4.0 * s]}, "q": 20.0},
    ]


def rule_text(sigma: float, rate_hz: float) -> str:
    return (f"navion.toml's choices with every designer root scaled by sigma = {sigma:g}: of {list(SCALES)}, "
            f"the one the design accepts at {rate_hz:g} Hz whose sampled loop with the measured actuator lags "
            "and delays has the smallest spectral radius (hil/jsbsim/choices.py)")


def loop_radius_with_actuators(aircraft: Aircraft, design: ControllerDesign, actuators: Sequence[ActuatorFit]) -> float:
    """Spectral radius of the sampled loop: plant + actuator lags (ZOH), delays as shift registers, discrete K."""
    a, b = augmented(aircraft.F, aircraft.G, actuators)
    h = np.hstack([aircraft.H, np.zeros((aircraft.H.shape[0], a.shape[0] - aircraft.F.shape[0]))])
    dt = design.dt_s
    phi, gam = zoh(a, b, dt)
    shifts = [int(round(act.delay_s / dt)) for act in actuators]
    n, m, nd = phi.shape[0], gam.shape[1], sum(shifts)
    kd = design.discrete
    nk = kd.A.shape[0]
    total = n + nd + nk
    big = np.zeros((total, total))
    big[:n, :n] = phi
    # the controller's command u[k] = C xk[k] - D H x[k] (e = r - y with r = 0), per input delayed or direct
    u_rows = np.hstack([-kd.D @ h, np.zeros((m, nd)), kd.C])   # command as a function of the loop state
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
    big[n + nd:, :n] = -kd.B @ h
    big[n + nd:, n + nd:] = kd.A
    return float(np.max(np.abs(np.linalg.eigvals(big))))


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
    for sigma in SCALES:
        chosen = channels(sigma)
        try:
            aircraft = build(chosen)
            design = design_controller(aircraft, rate_hz=rate_hz)
        except DesignError as exc:
            tried.append(f"sigma {sigma:g}: design refused ({exc})")
            continue
        radius = loop_radius_with_actuators(aircraft, design, actuators)
        tried.append(f"sigma {sigma:g}: loop with actuators spectral radius {radius:.6f}")
        if radius < 1.0 and (best is None or radius < best.loop_radius_with_actuators):
            best = StarterChoice(sigma, chosen, radius, rule_text(sigma, rate_hz))
    if best is None:
        raise JSBSimError("no starter design choice passed: " + "; ".join(tried))
    return best
