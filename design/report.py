"""The design report as plain data (JSON-able): what ``autopilot design`` prints, or prints as ``--json``.

Beside the design itself: the actuators, what the controller file holds,
the assessment of the loop as it flies (margins, authority, hidden modes,
verdict; :mod:`design.assessment`) and a companion design (rigid-body vs with
the actuators), so the paper's printed-vs-computed table stays for its
rigid-body design whichever design the file holds.

Polynomials are coefficient lists, highest power first; complex numbers are
``[re, im]``; metrics are per unit input in model units, with the peak
actuator use also given in engineering units per engineering unit of step.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np

from design.actuators import augmented_state_names
from design.reference import compare_with_reference

if TYPE_CHECKING:
    from design.pipeline import ControllerDesign


def _poly(p: np.ndarray) -> list[float]:
    return [float(x) for x in p]


def _roots(p: np.ndarray) -> list[list[float]]:
    roots = np.roots(p) if len(p) > 1 else np.zeros(0)
    return [[float(z.real), float(z.imag)] for z in sorted(roots, key=lambda z: (z.real, z.imag))]


def _complex(values: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in sorted(values, key=lambda z: (z.real, z.imag))]


def _actuators(design: ControllerDesign) -> list[dict[str, Any]]:
    return [
        {"name": a.name, "kind": a.kind, "time_constant_s": a.time_constant_s,
         "natural_frequency_rad_s": a.natural_frequency_rad_s, "damping": a.damping, "delay_s": a.delay_s,
         "rate_limit_per_s": a.rate_limit_per_s, "min": a.min, "max": a.max, "trim": a.trim}
        for a in design.aircraft.actuators
    ]


def _design_model(design: ControllerDesign) -> dict[str, Any]:
    names = design.aircraft.state_names
    if design.actuator_mode == "in-model":
        names = augmented_state_names(names, design.aircraft.actuators)
    return {"actuators": design.actuator_mode, "states": len(names), "state_names": list(names)}


def holds(design: ControllerDesign) -> str:
    """What the controller file of ``design`` holds, in words."""
    if design.actuator_mode == "in-model":
        raised = " with fast poles added to d_j" if any(design.added_poles) else ""
        return f"the design with the actuators in the model{raised}"
    dynamics = any(a.order for a in design.aircraft.actuators)
    if dynamics:
        return "the rigid-body design (actuators ignored in the design model)"
    return "the design (no actuator dynamics described)"


def companion_summary(design: ControllerDesign | None, error: str | None = None) -> dict[str, Any] | None:
    """The other design (rigid vs with actuators) shown beside the one the controller file holds."""
    if design is None:
        return None if error is None else {"error": error}
    a = design.assessment
    return {
        "holds": holds(design),
        "actuator_mode": design.actuator_mode,
        "added_poles": [list(p) for p in design.added_poles],
        "designed_poles": [_complex(p) for p in design.verification.designed_poles],
        "pole_match_error": design.verification.pole_match_error,
        "residuals": [{"(6)": c.residual_6, "(7)": c.residual_7, "(11)": c.residual_11} for c in design.channels],
        "assessment": a.as_dict() if a is not None else None,
        "reference": [asdict(row) for row in compare_with_reference(design)],
    }


def design_report(design: ControllerDesign, *, companion: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything ``autopilot design`` reports about ``design`` (a :class:`design.pipeline.ControllerDesign`).

    ``companion`` (:func:`companion_summary`) is the other design, shown
    beside it: the rigid-body one for the printed-vs-computed table when
    ``design`` has the actuators in the model, or the one with the actuators
    when ``design`` ignores them.
    """
    aircraft = design.aircraft
    transfer = design.transfer
    v = design.verification
    channels = []
    for i, (choice, ch) in enumerate(zip(design.choices or aircraft.channels, design.channels, strict=True)):
        out_sig = aircraft.outputs[i]
        step = v.step[i]
        channels.append(
            {
                "output": choice.output,
                "k": choice.k,
                "n": _poly(choice.n),
                "d": _poly(choice.d),
                "q": choice.q,
                "psi": _poly(ch.plant.psi),
                "m": _poly(ch.plant.m),
                "t": _poly(ch.plant.t),
                "cancelled": _poly(ch.plant.cancelled),
                "cancelled_roots": _roots(ch.plant.cancelled),
                "t_shared_roots": _roots(ch.plant.t_shared),
                "added_poles": list(design.added_poles[i]) if design.added_poles else [],
                "p": _poly(ch.p),
                "p_roots": _roots(ch.p),
                "a": _poly(ch.a),
                "b": _poly(ch.b),
                "c": _poly(ch.c),
                "J": ch.J,
                "J_direct": ch.J_direct,
                "residuals": {"(6)": ch.residual_6, "(7)": ch.residual_7, "(8)": ch.residual_8, "(11)": ch.residual_11},
                "u_star": {"num": _poly(-ch.a), "den": _poly(ch.c), "meaning": "u*_i = (num/den) y*_i (12)"},
                "y_star": {"num": _poly(ch.c), "den": _poly(ch.p), "meaning": "y*_i = (num/den) e0_i (21)"},
                "designed_poles": _complex(v.designed_poles[i]),
                "step": asdict(step),
                "step_peak_actuator_eng_per_eng": [
                    peak * aircraft.inputs[j].per_model_unit / out_sig.per_model_unit
                    for j, peak in enumerate(step.peak_actuator)
                ],
                "impulse": asdict(v.impulse[i]),
            }
        )
    reference = [asdict(row) for row in compare_with_reference(design)]
    return {
        "aircraft": {"name": aircraft.name, "source": aircraft.source, "description": aircraft.description},
        "inputs": [s.name for s in aircraft.outputs],
        "outputs": [s.name for s in aircraft.inputs],
        "rate_hz": design.rate_hz,
        "dt_s": design.dt_s,
        "discretization": {"method": "tustin", "prewarp_rad_s": design.prewarp_rad_s},
        "tolerances": dict(design.tolerances),
        "transfer": {
            "delta": _poly(transfer.delta),
            "delta_roots": _roots(transfer.delta),
            "det_G0": _poly(transfer.det_G0),
            "det_G0_roots": _roots(transfer.det_G0),
            "G0": [[_poly(e) for e in row] for row in transfer.G0],
            "hidden_roots_nonminimal": _complex(transfer.hidden_roots),
        },
        "decoupler": [
            [{"num": _poly(e.num), "den": _poly(e.den), "num_roots": _roots(e.num), "den_roots": _roots(e.den)} for e in row]
            for row in design.decoupler
        ],
        "channels": channels,
        "controller": {
            "order": design.continuous.order,
            "poles": _complex(np.linalg.eigvals(design.continuous.A)),
            "discrete_eigenvalue_moduli_max": float(np.max(np.abs(np.linalg.eigvals(design.discrete.A)))),
        },
        "closed_loop": {
            "poles": _complex(v.poles),
            "hidden_poles": _complex(v.hidden_poles),
            "plant_poles": _complex(v.plant_poles),
            "designed_match_error": v.pole_match_error if np.isfinite(v.pole_match_error) else None,
            "hidden_match_plant_error": v.hidden_match_plant_error if np.isfinite(v.hidden_match_plant_error) else None,
            "stable": v.stable,
            "discrete_spectral_radius": v.discrete_spectral_radius,
            "coupling_per_unit_step": v.coupling,
        },
        "reference": reference,
        "actuators": _actuators(design),
        "design_model": _design_model(design),
        "controller_file_holds": holds(design),
        "assessment": design.assessment.as_dict() if design.assessment is not None else None,
        "companion": companion,
    }
