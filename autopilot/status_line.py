"""The live status line of ``autopilot fly``, fitted to the terminal's width.

:func:`status_line` formats one tick's values in the widest of its forms
that fits ``columns - 1`` characters (the last column is left free so the
terminal never wraps the line), else the narrowest one cut to fit. Pitch and
elevator are in rad in the wide forms and in degrees in the narrow one.
:func:`setpoint_changes` says which setpoints changed, so the fly command can
print every setpoint change live beside the loop's own events.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: Names and units of the two setpoint channels, in setpoint order.
CHANNELS = (("airspeed", "m/s"), ("pitch", "rad"))


def status_line(
    flight_time_s: float,
    duration_s: float,
    measured: Sequence[float] | None,
    setpoint: Sequence[float],
    command: Sequence[float],
    *,
    columns: int,
) -> str:
    """One status line no longer than ``columns - 1`` characters (at least 20 columns are assumed)."""
    width = max(columns, 20) - 1
    time = f"t {flight_time_s:6.1f}/{duration_s:.0f} s"
    elevator, throttle = command[0], command[1]
    if measured is None:
        forms = [f"{time}  not engaged  elev {elevator:+.4f} rad  thr {throttle:.3f}", f"{time}  not engaged"]
    else:
        v, theta = measured[0], measured[1]
        v_sp, theta_sp = setpoint[0], setpoint[1]
        forms = [
            f"{time}  airspeed {v:8.3f} m/s (sp {v_sp:8.3f})  pitch {theta:+.4f} rad (sp {theta_sp:+.4f})  "
            f"elev {elevator:+.4f} rad  thr {throttle:.3f}",
            f"{time}  V {v:.3f} | sp {v_sp:.3f} m/s  θ {theta:+.4f} | sp {theta_sp:+.4f} rad  "
            f"elev {elevator:+.4f} rad  thr {throttle:.3f}",
            f"{time}  V {v:.2f}|{v_sp:.2f} m/s  θ {math.degrees(theta):+.2f}|{math.degrees(theta_sp):+.2f}°  "
            f"elev {math.degrees(elevator):+.2f}°  thr {throttle:.2f}",
        ]
    for form in forms:
        if len(form) <= width:
            return form
    return forms[-1][:width]


def setpoint_changes(
    previous: Sequence[float] | None, setpoint: Sequence[float], *, tolerance: float = 1e-9
) -> list[str]:
    """``"setpoint airspeed 201.0000 -> 201.5000 m/s"`` for each channel that changed since ``previous``."""
    if previous is None:
        return []
    lines = []
    for (name, unit), before, now in zip(CHANNELS, previous, setpoint, strict=True):
        if abs(now - before) > tolerance:
            degrees = f" ({math.degrees(before):+.2f}° → {math.degrees(now):+.2f}°)" if unit == "rad" else ""
            lines.append(f"setpoint {name} {before:.4f} → {now:.4f} {unit}{degrees}")
    return lines
