"""Open-loop what-if on an imported real autopilot's log: what this controller would have commanded.

``what_if(run, controller_text)`` takes a run log imported from a ``.tlog``,
``.bin`` or ``.ulg`` (``logs.foreign.convert``) and flies the controller
file's law (``autopilot.law.ControlLaw``: limits, rate limits, conditioning
anti-windup with gain 1, the loop's defaults) at the controller's own rate
over the log's span. Each tick reads the latest logged measurement and
target at or before it (zero-order hold, as the loop reads the freshest
telemetry); where the log has no target for a channel, the controller's
trim is the setpoint, and the result says so. The law engages bumplessly at
the outputs' trim on the first tick. The vehicle is not re-simulated: the
telemetry is the flown one whatever the controller commands.

The result compares the controller's commands with the logged ones in the
units both have: ``elevator_norm`` (-1..1 over the controller's elevator
limits; the logged one over the other autopilot's servo range) and
``throttle_norm``, and says how far the flown operating point is from the
controller's trim (a controller designed for another aircraft sees large
errors and saturates: that is an answer, not a fault).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autopilot.errors import ConfigError
from autopilot.law import ControlLaw
from autopilot.outputs import normalised
from logs.channels import COMMAND, CONTROLLER_STATE, SETPOINT
from logs.errors import LogFormatError
from logs.reader import Run

_SETPOINTS = ("airspeed_m_s", "pitch_rad")
_MEASURED = ("measured_airspeed_m_s", "measured_pitch_rad")
_LOGGED = ("elevator_norm", "throttle_norm")


def _law(controller: Any) -> ControlLaw:
    outputs = controller.outputs
    return ControlLaw(
        A=np.asarray(controller.A, dtype=float),
        B=np.asarray(controller.B, dtype=float),
        C=np.asarray(controller.C, dtype=float),
        D=np.asarray(controller.D, dtype=float),
        dt_s=float(controller.dt_s),
        input_per_model_unit=[s.per_model_unit for s in controller.inputs],
        output_trim=[s.trim for s in outputs],
        output_per_model_unit=[s.per_model_unit for s in outputs],
        output_min=[s.min for s in outputs],
        output_max=[s.max for s in outputs],
        output_rate_limit_per_s=[s.rate_limit_per_s for s in outputs],
    )


def _held(t_log: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    index = np.searchsorted(t_log, t, side="right") - 1
    return np.asarray(values, dtype=float)[np.clip(index, 0, None)]


def what_if(run: Run, controller_text: str, *, source: str = "controller") -> dict[str, Any]:
    """The what-if of ``controller_text`` on the imported ``run`` (see module docstring), JSON-ready."""
    from design.controller_file import parse_controller_document
    from design.errors import DesignError

    try:
        controller = parse_controller_document(controller_text, source=source)
    except DesignError as exc:
        raise ConfigError(str(exc)) from exc
    names = [s.name for s in controller.inputs], [s.name for s in controller.outputs]
    if names != (["airspeed", "pitch"], ["elevator", "throttle"]):
        raise ConfigError(
            f"{source}: inputs {names[0]} and outputs {names[1]}; the what-if flies airspeed/pitch to elevator/throttle"
        )
    run.require([SETPOINT.topic, CONTROLLER_STATE.topic, COMMAND.topic], purpose="replay")
    a = run.arrays_many(
        [SETPOINT.topic, CONTROLLER_STATE.topic, COMMAND.topic],
        fields={
            SETPOINT.topic: ("flight_time_s", *_SETPOINTS),
            CONTROLLER_STATE.topic: ("flight_time_s", *_MEASURED),
            COMMAND.topic: ("flight_time_s", *_LOGGED),
        },
    )
    t_log = np.asarray(a[SETPOINT.topic]["flight_time_s"], dtype=float)
    if len(t_log) < 2:
        raise LogFormatError(f"run log {run.path} has {len(t_log)} ticks; the what-if needs at least 2")
    t = np.arange(t_log[0], t_log[-1], float(controller.dt_s))
    trims = [s.trim for s in controller.inputs]
    sp = np.column_stack([_held(t_log, a[SETPOINT.topic][f], t) for f in _SETPOINTS])
    no_target = ~np.isfinite(sp)
    sp = np.where(no_target, np.asarray(trims), sp)
    y = np.column_stack([_held(t_log, a[CONTROLLER_STATE.topic][f], t) for f in _MEASURED])
    logged = np.column_stack([_held(t_log, a[COMMAND.topic][f], t) for f in _LOGGED])
    replayed, saturated = _fly(_law(controller), sp, y)
    elevator = controller.outputs[0]
    replayed_norm = np.column_stack([normalised(replayed[:, 0], elevator.min, elevator.max), replayed[:, 1]])
    return _result(controller, t, sp, y, no_target, replayed, replayed_norm, saturated, logged, run)


def _fly(law: ControlLaw, sp: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = np.empty((len(sp), 2))
    saturated = np.zeros((len(sp), 2), dtype=bool)
    law.engage(law.error_model(sp[0], y[0]), law.trim)
    for k in range(len(sp)):
        step = law.step(law.error_model(sp[k], y[k]))
        out[k] = step.command
        saturated[k] = step.saturated
    return out, saturated


def _difference(replayed: np.ndarray, logged: np.ndarray) -> dict[str, Any]:
    ok = np.isfinite(logged)
    if not ok.any():
        return {"compared_ticks": 0, "max_abs": None, "rms": None, "note": "the log has no such output"}
    d = replayed[ok] - logged[ok]
    return {
        "compared_ticks": int(ok.sum()),
        "max_abs": float(np.abs(d).max()),
        "rms": float(np.sqrt(np.mean(d * d))),
        "logged_min": float(logged[ok].min()),
        "logged_max": float(logged[ok].max()),
    }


def _result(
    controller: Any,
    t: np.ndarray,
    sp: np.ndarray,
    y: np.ndarray,
    no_target: np.ndarray,
    replayed: np.ndarray,
    replayed_norm: np.ndarray,
    saturated: np.ndarray,
    logged: np.ndarray,
    run: Run,
) -> dict[str, Any]:
    meta = run.run_metadata
    channels = []
    for j, s in enumerate(controller.inputs):
        error = (sp[:, j] - y[:, j]) / s.per_model_unit
        channels.append(
            {
                "input": s.name,
                "trim": s.trim,
                "measured_mean": float(np.nanmean(y[:, j])),
                "ticks_without_target": int(no_target[:, j].sum()),
                "error_model_rms": float(np.sqrt(np.nanmean(error * error))),
            }
        )
    commands = []
    for j, (s, field) in enumerate(zip(controller.outputs, _LOGGED, strict=True)):
        commands.append(
            {
                "field": field,
                "replayed_min": float(replayed_norm[:, j].min()),
                "replayed_max": float(replayed_norm[:, j].max()),
                "saturated_ticks": int(saturated[:, j].sum()),
                "replayed_engineering_min": float(replayed[:, j].min()),
                "replayed_engineering_max": float(replayed[:, j].max()),
                "unit": s.unit,
                **_difference(replayed_norm[:, j], logged[:, j]),
            }
        )
    return {
        "what_if": True,
        "imported_from": meta.get("import_source"),
        "format": meta.get("import_format"),
        "controller_sha256": str(controller.sha256),
        "rate_hz": float(controller.rate_hz),
        "ticks": len(t),
        "flight_time_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "inputs": channels,
        "commands": commands,
    }


def format_what_if(result: dict[str, Any]) -> str:
    """``what_if``'s result as text."""
    lines = [
        f"what-if         {result['imported_from']} ({result['format']}): {result['ticks']} ticks at "
        f"{result['rate_hz']:g} Hz over {result['flight_time_s']:.2f} s, "
        "open loop (the flown telemetry, not re-simulated)",
        f"controller      {result['controller_sha256'][:12]}",
    ]
    for c in result["inputs"]:
        lines.append(
            f"  {c['input']:<9} measured mean {c['measured_mean']:.4g} (controller trim {c['trim']:.4g}), "
            f"rms error {c['error_model_rms']:.3g} model units"
            + (
                f"; {c['ticks_without_target']} ticks without a target in the log: setpoint = trim"
                if c["ticks_without_target"]
                else ""
            )
        )
    for c in result["commands"]:
        diff = (
            ("not comparable: " + c["note"])
            if c["compared_ticks"] == 0
            else (
                f"logged {c['logged_min']:.3f}..{c['logged_max']:.3f}, max |replayed - logged| {c['max_abs']:.3f}, "
                f"rms {c['rms']:.3f} over {c['compared_ticks']} ticks"
            )
        )
        lines.append(
            f"  {c['field']:<14} replayed {c['replayed_min']:.3f}..{c['replayed_max']:.3f} "
            f"({c['replayed_engineering_min']:.4g}..{c['replayed_engineering_max']:.4g} {c['unit']}), "
            f"saturated {c['saturated_ticks']} ticks; {diff}"
        )
    return "\n".join(lines)
