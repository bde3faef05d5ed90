"""``analyze`` on an imported log: steps from the held targets, actuators as the log gives them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from logs.channels import SETPOINT
from logs.foreign.steps import BANDS, MIN_HOLD_S, held_on_plateaus

#: ``run`` metadata key that marks an imported log (``logs.foreign.convert``).
IMPORT_KEY = "import_format"


def hold_setpoints(arrays: dict[str, dict[str, np.ndarray]]) -> str:
    """Replace the ``/setpoint`` fields of ``arrays`` by their plateau-held values; the note says how."""
    setpoint = arrays[SETPOINT.topic]
    t = np.asarray(setpoint["flight_time_s"], dtype=float)
    for field, band in BANDS.items():
        setpoint[field] = held_on_plateaus(t, setpoint[field], band=band)
    bands = ", ".join(f"{f} {b:g}" for f, b in BANDS.items())
    return (
        f"from the log's own targets held on plateaus (within {bands}, at least {MIN_HOLD_S:g} s; logs.foreign.steps)"
    )


def imported_actuators(command: Mapping[str, np.ndarray], missing: Mapping[str, str]) -> dict[str, Any]:
    """The logged outputs' ranges in their own units; limits and saturation are not in a foreign log."""
    out: dict[str, Any] = {}
    for name, field, unit in (
        ("elevator", "elevator_norm", "-1..1 (elevator_norm)"),
        ("throttle", "throttle_norm", "0..1"),
    ):
        x = np.asarray(command.get(field, np.zeros(0)), dtype=float)
        x = x[np.isfinite(x)]
        if not len(x):
            out[name] = {
                "unit": unit,
                "min": None,
                "max": None,
                "peak_abs": None,
                "missing": missing.get(f"output {field}", "not in the log"),
            }
            continue
        out[name] = {"unit": unit, "min": float(x.min()), "max": float(x.max()), "peak_abs": float(np.abs(x).max())}
    engaged = np.asarray(command["engaged"], dtype=bool)
    out["disengaged_ticks"] = int((~engaged).sum())
    out["note"] = "imported: 'disengaged' = no output logged yet; the log has no limits or saturation flags"
    return out


def format_imported_actuators(actuators: Mapping[str, Any]) -> list[str]:
    """The lines ``format_analysis`` prints for :func:`imported_actuators`."""
    lines = []
    for name in ("elevator", "throttle"):
        a = actuators[name]
        if a["min"] is None:
            lines.append(f"  {name:<9} not in the log: {a['missing']}")
        else:
            lines.append(f"  {name:<9} min {a['min']:.4f} max {a['max']:.4f} {a['unit']}")
    lines.append(f"  disengaged {actuators['disengaged_ticks']} ticks")
    lines.append(f"  ({actuators['note']})")
    return lines
