"""Straight-and-level trim with JSBSim's own ``FGTrim`` (full mode), checked.

``trim(fdm, condition)`` sets the initial condition (altitude above MSL, the
airspeed of the stated kind, flight-path angle 0, wings level), starts the
engines, and runs ``FGFDMExec.do_trim(1)`` (``tFull``: udot with throttle,
wdot with alpha, qdot with pitch trim, plus the lateral axes). A failed trim
is refused with the axis that did not converge, read from JSBSim's own trim
report, and what it means:

* udot not trimmable: thrust cannot balance drag with the throttle in [0, 1]
  (too fast, or too high for the engine) -> :class:`EnvelopeError`;
* wdot not trimmable: lift cannot balance weight at any angle of attack
  (below the level-flight stall speed at that altitude) -> :class:`EnvelopeError`;
* anything else (qdot: the elevator and pitch trim cannot balance the pitching
  moment; lateral axes) -> :class:`TrimError`.

A trim JSBSim calls converged is still refused if a residual acceleration is
above the documented tolerance or a control sits on its stop.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from hil.jsbsim.condition import FOOT_M, IC_PROPERTY_KTS, KNOT_M_S, FlightCondition
from hil.jsbsim.errors import EnvelopeError, TrimError
from hil.jsbsim.models import MessageLog, import_jsbsim

#: JSBSim ``TrimMode`` value of ``tFull``.
TRIM_FULL = 1
_NOT_TRIMMABLE = re.compile(r"Sorry,\s+(\w+) doesn't appear to be trimmable")
_MEANING = {
    "udot": "thrust cannot balance drag with the throttle between idle and full (too fast, or too high for the engine)",
    "wdot": (
        "lift cannot balance weight at any angle of attack "
        "(below the level-flight stall speed at this altitude, or too high)"
    ),
    "qdot": "the elevator and pitch trim cannot balance the pitching moment",
}
_ENVELOPE_AXES = ("udot", "wdot")


@dataclass(frozen=True)
class TrimResult:
    """The trimmed state (SI, radians) and the residual accelerations after trim.

    ``elevator_norm`` is the total pitch command JSBSim's FCS sums,
    ``fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm`` (positive trailing edge
    down, nose down); ``throttle_norm`` the throttle of every engine (0..1).
    """

    model: str
    condition: FlightCondition
    true_airspeed_m_s: float
    calibrated_airspeed_m_s: float
    equivalent_airspeed_m_s: float
    mach: float
    alpha_rad: float
    theta_rad: float
    gamma_rad: float
    elevator_norm: float
    pitch_trim_norm: float
    throttle_norm: float
    engines: int
    mass_kg: float
    residual_linear_m_s2: tuple[float, float, float]  # udot, vdot, wdot (body axes)
    residual_angular_rad_s2: tuple[float, float, float]  # pdot, qdot, rdot

    def airspeed_m_s(self, kind: str) -> float:
        """The trimmed airspeed of ``kind`` (true, indicated = calibrated, equivalent)."""
        return {
            "true": self.true_airspeed_m_s,
            "indicated": self.calibrated_airspeed_m_s,
            "equivalent": self.equivalent_airspeed_m_s,
        }[kind]


def set_condition(fdm: Any, condition: FlightCondition, *, heading_deg: float = 90.0) -> None:
    """Write the straight-and-level initial condition and start the engines."""
    fdm["ic/h-sl-ft"] = condition.altitude_ft
    fdm[IC_PROPERTY_KTS[condition.airspeed_kind]] = condition.airspeed_kts
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/beta-deg"] = 0.0
    fdm["ic/phi-deg"] = 0.0
    fdm["ic/psi-true-deg"] = heading_deg
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1


def trim(
    fdm: Any,
    model: str,
    condition: FlightCondition,
    log: MessageLog,
    *,
    max_linear_residual_m_s2: float = 0.01,
    max_angular_residual_rad_s2: float = 0.001,
) -> TrimResult:
    """Trim ``fdm`` straight and level at ``condition``; refuse a failed or loose trim.

    Tolerances (keyword, defaults documented): every body-axis linear
    acceleration residual at most ``max_linear_residual_m_s2`` (0.01 m/s^2,
    about 0.001 g) and every angular one at most ``max_angular_residual_rad_s2``
    (0.001 rad/s^2).
    """
    jsbsim = import_jsbsim()
    engines = fdm.get_propulsion().get_num_engines()
    if engines == 0:
        raise TrimError(
            f"JSBSim model {model!r} has no engine: straight and level flight needs thrust, "
            "and there is no throttle to linearize"
        )
    set_condition(fdm, condition)
    start = len(log.records)
    try:
        fdm.do_trim(TRIM_FULL)
    except jsbsim.TrimFailureError as exc:
        raise _failure(model, condition, log.text()[_offset(log, start) :]) from exc
    result = _read(fdm, model, condition, engines)
    _check(result, max_linear_residual_m_s2, max_angular_residual_rad_s2)
    return result


def _offset(log: MessageLog, start: int) -> int:
    return sum(len(text) for _, text in log.records[:start])


def _failure(model: str, condition: FlightCondition, report: str) -> TrimError:
    axes = _NOT_TRIMMABLE.findall(report)
    failed = [line.strip() for line in report.splitlines() if line.strip().endswith("Failed")]
    axis = axes[-1] if axes else None
    meaning = _MEANING.get(axis or "", "JSBSim's trim did not converge")
    where = f"JSBSim model {model!r} cannot fly straight and level at {condition.describe()}"
    detail = f"; JSBSim: {axis} not trimmable" if axis else ""
    lines = f"; failed axes: {' | '.join(failed)}" if failed else ""
    if axis in _ENVELOPE_AXES:
        return EnvelopeError(f"{where}: outside its level-flight envelope: {meaning}{detail}{lines}")
    return TrimError(f"{where}: trim did not converge: {meaning}{detail}{lines}")


def _read(fdm: Any, model: str, condition: FlightCondition, engines: int) -> TrimResult:
    ft_s2 = FOOT_M
    return TrimResult(
        model=model,
        condition=condition,
        true_airspeed_m_s=fdm["velocities/vt-fps"] * FOOT_M,
        calibrated_airspeed_m_s=fdm["velocities/vc-kts"] * KNOT_M_S,
        equivalent_airspeed_m_s=fdm["velocities/ve-kts"] * KNOT_M_S,
        mach=fdm["velocities/mach"],
        alpha_rad=fdm["aero/alpha-rad"],
        theta_rad=fdm["attitude/theta-rad"],
        gamma_rad=fdm["flight-path/gamma-rad"],
        elevator_norm=fdm["fcs/elevator-cmd-norm"] + fdm["fcs/pitch-trim-cmd-norm"],
        pitch_trim_norm=fdm["fcs/pitch-trim-cmd-norm"],
        throttle_norm=fdm["fcs/throttle-cmd-norm[0]"],
        engines=engines,
        mass_kg=fdm["inertia/mass-slugs"] * 14.593903,
        residual_linear_m_s2=tuple(fdm[f"accelerations/{a}dot-ft_sec2"] * ft_s2 for a in "uvw"),
        residual_angular_rad_s2=tuple(fdm[f"accelerations/{a}dot-rad_sec2"] for a in "pqr"),
    )


def _check(result: TrimResult, linear_tol: float, angular_tol: float) -> None:
    where = f"JSBSim model {result.model!r} at {result.condition.describe()}"
    for names, values, tol, unit in (
        ("udot vdot wdot", result.residual_linear_m_s2, linear_tol, "m/s^2"),
        ("pdot qdot rdot", result.residual_angular_rad_s2, angular_tol, "rad/s^2"),
    ):
        for name, value in zip(names.split(), values, strict=True):
            if not (math.isfinite(value) and abs(value) <= tol):
                raise TrimError(
                    f"{where}: trim did not converge to tolerance: "
                    f"residual {name} = {value:.3g} {unit}, allowed {tol:g}"
                )
    if not 0.0 < result.throttle_norm < 1.0:
        raise EnvelopeError(
            f"{where}: outside its level-flight envelope: "
            f"the trim needs the throttle on its stop ({result.throttle_norm:.3f})"
        )
    if not -1.0 < result.elevator_norm < 1.0:
        raise EnvelopeError(
            f"{where}: outside its level-flight envelope: "
            f"the trim needs the elevator on its stop ({result.elevator_norm:.3f})"
        )
