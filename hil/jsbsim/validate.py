"""Validation before writing: the linear model against the nonlinear one, from the same trim.

Two small experiments, each flown by the nonlinear JSBSim model (a fresh
trimmed copy) and predicted by the linear model with its measured actuators
(first-order lag and transport delay per input, :mod:`hil.jsbsim.actuators`),
both on JSBSim's own step ``dt`` with the command held over each step
(zero-order hold, stepped exactly)::

    elevator doublet:  +a for doublet_s, then -a for doublet_s, from t = start_s
    throttle step:     +b from t = start_s

The nonlinear response is the forced flight minus an unforced flight from the
same trim. For every response ``r`` (airspeed of the file's kind, pitch, angle of attack,
pitch rate, deviations from trim) the error is::

    error % = 100 * RMS(r_linear - r_nonlinear) / max |r_nonlinear|

and :func:`check` refuses the model when an error of a design output
(airspeed, pitch) is above ``max_error_pct`` (10 %).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from hil.jsbsim.actuators import ActuatorFit
from hil.jsbsim.condition import KNOT_M_S, SPEED_PROPERTY_KTS
from hil.jsbsim.errors import ValidationError
from hil.jsbsim.linearize import LinearModel

RESPONSES = ("airspeed", "pitch", "alpha", "q")
RESPONSE_UNITS = ("m/s", "rad", "rad", "rad/s")
#: The responses the design controls; the others are reported only.
CHECKED = ("airspeed", "pitch")


@dataclass(frozen=True)
class Experiment:
    """One input history: per-step deviations of [elevator, throttle] from trim."""

    name: str
    commands: np.ndarray  # (steps, 2)
    dt_s: float


@dataclass(frozen=True)
class Comparison:
    """Linear vs nonlinear responses of one experiment and the error figures."""

    experiment: Experiment
    linear: np.ndarray  # (steps, 4) in RESPONSES order
    nonlinear: np.ndarray
    error_pct: dict[str, float]
    peak: dict[str, float]


def doublet(
    dt_s: float, *, amplitude: float = 0.02, doublet_s: float = 1.0, start_s: float = 0.5, horizon_s: float = 10.0
) -> Experiment:
    t = dt_s * np.arange(round(horizon_s / dt_s))
    cmd = np.zeros((len(t), 2))
    cmd[(t >= start_s) & (t < start_s + doublet_s), 0] = amplitude
    cmd[(t >= start_s + doublet_s) & (t < start_s + 2 * doublet_s), 0] = -amplitude
    return Experiment(f"elevator doublet {amplitude:+g} for {doublet_s:g} s + {doublet_s:g} s", cmd, dt_s)


def throttle_step(dt_s: float, *, amplitude: float = 0.05, start_s: float = 0.5, horizon_s: float = 20.0) -> Experiment:
    t = dt_s * np.arange(round(horizon_s / dt_s))
    cmd = np.zeros((len(t), 2))
    cmd[t >= start_s, 1] = amplitude
    return Experiment(f"throttle step {amplitude:+g}", cmd, dt_s)


def zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` held over ``dt_s`` (exact, one matrix exponential)."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    phi = expm(block * dt_s)
    return phi[:n, :n], phi[:n, n:]


def augmented(F: np.ndarray, G: np.ndarray, actuators: Sequence[ActuatorFit]) -> tuple[np.ndarray, np.ndarray]:
    """Plant plus one lag state per lagged actuator: commands in, plant inputs = lag outputs (delays not included)."""
    lagged = [i for i, a in enumerate(actuators) if a.has_dynamics]
    n, m = G.shape
    na = n + len(lagged)
    a = np.zeros((na, na))
    b = np.zeros((na, m))
    a[:n, :n] = F
    for j in range(m):
        if j not in lagged:
            b[:n, j] = G[:, j]
    for k, j in enumerate(lagged):
        tau = actuators[j].time_constant_s
        a[:n, n + k] = G[:, j]
        a[n + k, n + k] = -1.0 / tau
        b[n + k, j] = 1.0 / tau
    return a, b


def predict(
    model: LinearModel, actuators: tuple[ActuatorFit, ActuatorFit], experiment: Experiment, kind: str
) -> np.ndarray:
    """The linear model's responses (RESPONSES order), zero-order hold at ``dt_s``, delays as whole steps."""
    a, b = augmented(model.F, model.G, actuators)
    na = a.shape[0]
    ad, bd = zoh(a, b, experiment.dt_s)
    cmd = experiment.commands.copy()
    for j, act in enumerate(actuators):
        shift = round(act.delay_s / experiment.dt_s)
        if shift:
            cmd[:, j] = np.concatenate([np.zeros(shift), cmd[:-shift, j]])[: len(cmd)]
    x = np.zeros(na)
    out = np.empty((len(cmd), 4))
    for k, u in enumerate(cmd):
        x = ad @ x + bd @ u
        out[k] = (model.airspeed_per_v[kind] * x[0], x[3], x[1], x[2])
    return out


def fly(fdm: Any, experiment: Experiment, kind: str) -> np.ndarray:
    """The nonlinear model's responses from its trimmed state (``fdm`` is used up)."""
    engines = int(fdm.get_propulsion().get_num_engines())
    speed_prop = SPEED_PROPERTY_KTS[kind]

    def read() -> tuple[float, float, float, float]:
        return (
            fdm[speed_prop] * KNOT_M_S,
            fdm["attitude/theta-rad"],
            fdm["aero/alpha-rad"],
            fdm["velocities/q-rad_sec"],
        )

    trim_values = np.array(read())
    elevator0 = fdm["fcs/elevator-cmd-norm"]
    throttle0 = [fdm[f"fcs/throttle-cmd-norm[{i}]"] for i in range(engines)]
    out = np.empty((len(experiment.commands), 4))
    for k, (de, dt) in enumerate(experiment.commands):
        fdm["fcs/elevator-cmd-norm"] = elevator0 + de
        for i in range(engines):
            fdm[f"fcs/throttle-cmd-norm[{i}]"] = throttle0[i] + dt
        fdm.run()
        out[k] = read()
    return out - trim_values


def compare(
    model: LinearModel,
    actuators: tuple[ActuatorFit, ActuatorFit],
    experiment: Experiment,
    kind: str,
    fresh_fdm: Callable[[], Any],
) -> Comparison:
    """Fly and predict ``experiment``; the error of each response in % of its nonlinear peak.

    The nonlinear response is the forced flight minus an unforced one from the
    same trim (same steps, no input): what the trimmed model does on its own
    (fuel burn changing the mass, the trim's residuals) is not the input's response.
    """
    unforced = Experiment("unforced", np.zeros_like(experiment.commands), experiment.dt_s)
    nonlinear = fly(fresh_fdm(), experiment, kind) - fly(fresh_fdm(), unforced, kind)
    linear = predict(model, actuators, experiment, kind)
    peak = np.max(np.abs(nonlinear), axis=0)
    rms = np.sqrt(np.mean((linear - nonlinear) ** 2, axis=0))
    error = {name: float(100.0 * r / p) if p > 0.0 else 0.0 for name, r, p in zip(RESPONSES, rms, peak, strict=True)}
    return Comparison(experiment, linear, nonlinear, error, dict(zip(RESPONSES, map(float, peak), strict=True)))


def check(comparisons: list[Comparison], *, model: str, max_error_pct: float = 10.0) -> None:
    """Refuse when a checked response's error is above ``max_error_pct`` (default 10 %)."""
    bad = [
        f"{c.experiment.name}: {name} {c.error_pct[name]:.1f} %"
        for c in comparisons
        for name in CHECKED
        if not c.error_pct[name] <= max_error_pct
    ]
    if bad:
        raise ValidationError(
            f"the linear model of {model!r} does not match the nonlinear model (RMS error in % of the peak response, "
            f"allowed {max_error_pct:g} %): {'; '.join(bad)}"
        )
