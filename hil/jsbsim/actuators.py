"""Actuator descriptions measured from the nonlinear model's own responses.

Neither JSBSim's ``FGLinearization`` nor the rigid-body reduction keeps the
dynamics between a command and its effect (the FCS may hold servo filters;
a piston engine's thrust follows the propeller's RPM), so they are measured
on a trimmed copy of the model:

* elevator: a command step of ``elevator_step_norm`` and the surface position
  ``fcs/elevator-pos-norm`` (``-rad`` where the model has no ``-norm``);
* engine: the airframe frozen at trim (JSBSim's rate and position integrators
  set to none, so airspeed and attitude stay put and only the engines and FCS
  run), a throttle step of ``throttle_step_norm`` on every engine and the
  summed thrust.

Each response ``r(t)`` is fitted by least squares with a first-order lag and
a transport delay::

    r(t) = K (1 - exp(-(t - delay_s) / time_constant_s))   for t > delay_s, else 0

and, for settings that know only a lag, by a lag alone (``lag_only_time_constant_s``).
A response that reaches 95 % of its final value in the first JSBSim step is
direct (``kind = "direct"``, no lag).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

#: JSBSim integrator code for "no integration" (``simulation/integrator/...``).
_INTEGRATOR_NONE = 0
_INTEGRATORS = (
    "simulation/integrator/rate/rotational",
    "simulation/integrator/rate/translational",
    "simulation/integrator/position/rotational",
    "simulation/integrator/position/translational",
)


@dataclass(frozen=True)
class ActuatorFit:
    """A measured actuator: first-order lag plus transport delay, or direct.

    ``gain`` is the final response per unit command (engine: newtons of thrust
    per unit throttle; elevator: surface units per command unit). ``rms_fit_pct``
    is the fit's RMS error in % of the final response.
    """

    name: str
    kind: str  # "first_order" or "direct"
    time_constant_s: float
    delay_s: float
    lag_only_time_constant_s: float
    gain: float
    rms_fit_pct: float
    measured: str  # what was stepped and read

    @property
    def has_dynamics(self) -> bool:
        return self.kind == "first_order"


def fit_first_order(
    t_s: np.ndarray, response: np.ndarray, *, direct_fraction: float = 0.95
) -> tuple[str, float, float, float, float, float]:
    """Fit ``K (1 - exp(-(t - d) / tau))``; returns kind, tau, d, tau of a lag-only fit, K, RMS % of K.

    ``t_s`` are the sample times after the step (the first is one step after it).
    """
    final = float(np.mean(response[-max(1, len(response) // 20) :]))
    if final == 0.0:
        return "direct", 0.0, 0.0, 0.0, 0.0, 0.0
    if abs(response[0]) >= direct_fraction * abs(final):
        rms = float(np.sqrt(np.mean((response - final) ** 2)) / abs(final) * 100.0)
        return "direct", 0.0, 0.0, 0.0, final, rms

    def model(p: np.ndarray, with_delay: bool) -> np.ndarray:
        gain, tau = p[0], p[1]
        delay = p[2] if with_delay else 0.0
        return gain * (1.0 - np.exp(-np.clip(t_s - delay, 0.0, None) / tau))

    span = float(t_s[-1])
    lag_only = least_squares(
        lambda p: model(p, False) - response, [final, span / 5.0], bounds=([-np.inf, 1e-4], [np.inf, 10 * span])
    )
    full = least_squares(
        lambda p: model(p, True) - response,
        [final, lag_only.x[1], 0.0],
        bounds=([-np.inf, 1e-4, 0.0], [np.inf, 10 * span, span / 2]),
    )
    rms = float(np.sqrt(np.mean(full.fun**2)) / abs(full.x[0]) * 100.0)
    return "first_order", float(full.x[1]), float(full.x[2]), float(lag_only.x[1]), float(full.x[0]), rms


def freeze_airframe(fdm: Any) -> None:
    """Set JSBSim's rate and position integrators to none: airspeed and attitude stay put, engines and FCS run."""
    for prop in _INTEGRATORS:
        fdm[prop] = _INTEGRATOR_NONE


def _engines(fdm: Any) -> int:
    return int(fdm.get_propulsion().get_num_engines())


def total_thrust_n(fdm: Any) -> float:
    """Summed thrust of every engine, newtons."""
    return sum(fdm[f"propulsion/engine[{i}]/thrust-lbs"] for i in range(_engines(fdm))) * 4.4482216


def measure_engine(fdm: Any, *, throttle_step_norm: float = 0.02, duration_s: float = 8.0) -> ActuatorFit:
    """The engine's thrust response to a throttle step, airframe frozen at trim (``fdm`` is used up)."""
    freeze_airframe(fdm)
    n = _engines(fdm)
    start = fdm["fcs/throttle-cmd-norm[0]"]
    step = throttle_step_norm if start + throttle_step_norm <= 1.0 else -throttle_step_norm
    before = total_thrust_n(fdm)
    for i in range(n):
        fdm[f"fcs/throttle-cmd-norm[{i}]"] = start + step
    dt = fdm.get_delta_t()
    count = round(duration_s / dt)
    response = np.empty(count)
    for k in range(count):
        fdm.run()
        response[k] = total_thrust_n(fdm) - before
    t_s = dt * np.arange(1, count + 1)
    kind, tau, delay, tau_lag, gain, rms = fit_first_order(t_s, response)
    return ActuatorFit(
        "throttle",
        kind,
        tau,
        delay,
        tau_lag,
        gain / step,
        rms,
        f"summed thrust after a {step:+g} throttle step, airframe frozen at trim",
    )


def elevator_position_property(fdm: Any) -> str:
    """The surface position property the model has: ``fcs/elevator-pos-norm`` or ``-rad``."""
    catalog = fdm.query_property_catalog("fcs/elevator-pos")
    return "fcs/elevator-pos-norm" if "fcs/elevator-pos-norm" in catalog else "fcs/elevator-pos-rad"


def measure_elevator(fdm: Any, *, elevator_step_norm: float = 0.05, duration_s: float = 1.0) -> ActuatorFit:
    """The elevator surface's response to a command step from trim, airframe frozen (``fdm`` is used up)."""
    freeze_airframe(fdm)
    prop = elevator_position_property(fdm)
    before = fdm[prop]
    fdm["fcs/elevator-cmd-norm"] = fdm["fcs/elevator-cmd-norm"] + elevator_step_norm
    dt = fdm.get_delta_t()
    count = round(duration_s / dt)
    response = np.empty(count)
    for k in range(count):
        fdm.run()
        response[k] = fdm[prop] - before
    t_s = dt * np.arange(1, count + 1)
    kind, tau, delay, tau_lag, gain, rms = fit_first_order(t_s, response)
    return ActuatorFit(
        "elevator",
        kind,
        tau,
        delay,
        tau_lag,
        gain / elevator_step_norm,
        rms,
        f"{prop} after a {elevator_step_norm:+g} fcs/elevator-cmd-norm step",
    )
