"""``analyze --plot``: did it fly as designed, in one PNG.

Rows, on one flight-time axis: airspeed and pitch (setpoint, flown,
design-predicted; pitch in degrees on the right axis); their tracking errors
(flown − predicted, flown − setpoint); elevator and throttle (commanded,
requested before limits, ticks held by a limit, the position limits when they
are near what was flown, else named in the panel); loop timing against the
tick period. Dotted lines mark the setpoint steps (grey) and the scenario's
disturbances (red) on every panel.

matplotlib is the optional extra ``plot`` (``pip install 'hil-autopilot[plot]'``);
it is imported only here, when a plot is asked for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from logs.analysis import ACTUATORS, CHANNELS
from logs.channels import COMMAND, CONTROLLER_STATE, EVENTS, LOOP_TIMING, SETPOINT
from logs.errors import LogError

_MEASURED, _PREDICTED, _SETPOINT, _REQUESTED, _LIMIT = "#1e88e5", "#ff9100", "#616161", "#ab47bc", "#e53935"


@dataclass(frozen=True)
class PlotContext:
    """What the plot says beyond the arrays: actuator ``limits`` (name -> (min, max)), the tick
    ``period_s``, the setpoint step and disturbance times (s)."""

    limits: Mapping[str, tuple[float, float]]
    period_s: float | None
    steps_s: Sequence[float] = ()
    disturbances_s: Sequence[float] = ()


def plot_run(
    arrays: Mapping[str, Mapping[str, np.ndarray]],
    predicted: np.ndarray | None,
    path: str | Path,
    *,
    title: str = "",
    context: PlotContext | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the PNG; refuses an existing ``path`` unless ``overwrite``. Returns the path written."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise LogError(f"refusing to overwrite existing file {path}; choose another path or pass --force")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise LogError("--plot needs matplotlib: pip install 'hil-autopilot[plot]'") from exc
    context = context or PlotContext(limits={}, period_s=None)
    fig = plt.figure(figsize=(14, 11))
    grid = fig.add_gridspec(4, 2)
    first = fig.add_subplot(grid[0, 0])
    axes = np.array(
        [[first if (r, c) == (0, 0) else fig.add_subplot(grid[r, c], sharex=first) for c in range(2)] for r in range(3)]
    )
    timing = fig.add_subplot(grid[3, :], sharex=first)
    _tracking(axes, arrays, predicted)
    _actuators(axes[2], arrays[COMMAND.topic], context)
    _timing(timing, arrays.get(LOOP_TIMING.topic), context)
    for ax in (*axes.flat, timing):
        for t in context.steps_s:
            ax.axvline(t, color=_SETPOINT, ls=":", lw=1)
        for t in context.disturbances_s:
            ax.axvline(t, color=_LIMIT, ls=":", lw=1)
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise LogError(f"cannot write plot {path}: {exc}") from exc
    finally:
        plt.close(fig)
    return path


def _tracking(axes: Any, arrays: Mapping[str, Mapping[str, np.ndarray]], predicted: np.ndarray | None) -> None:
    """Rows 0 and 1: each channel's response, and its tracking errors below it."""
    sp, state = arrays[SETPOINT.topic], arrays[CONTROLLER_STATE.topic]
    t_sp, t_state = sp["flight_time_s"], state["flight_time_s"]
    for j, (name, field, measured, unit) in enumerate(CHANNELS):
        ax, err = axes[0, j], axes[1, j]
        ax.plot(t_state, state[measured], color=_MEASURED, lw=2.2, label="flown")
        if predicted is not None:
            ax.plot(t_sp, predicted[:, j], color=_PREDICTED, lw=1.4, label="predicted")
        ax.plot(t_sp, sp[field], color=_SETPOINT, ls="--", lw=1, label="setpoint")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(loc="best", fontsize="small")
        if unit == "rad":
            ax.secondary_yaxis("right", functions=(np.degrees, np.radians)).set_ylabel(f"{name} [deg]")
        flown = np.interp(t_sp, t_state, state[measured])
        if predicted is not None:
            err.plot(t_sp, flown - predicted[:, j], color=_PREDICTED, lw=1.4, label="flown − predicted")
        err.plot(t_sp, flown - sp[field], color=_SETPOINT, lw=1, label="flown − setpoint")
        err.axhline(0.0, color="black", lw=0.5)
        err.set_ylabel(f"{name} error [{unit}]")
        err.legend(loc="best", fontsize="small")


def _actuators(axes: Any, command: Mapping[str, np.ndarray], context: PlotContext) -> None:
    """Row 2: commanded, requested and held-by-limit ticks, scaled to what the actuator did."""
    t = command["flight_time_s"]
    for ax, (name, field, unlimited, saturated, unit) in zip(axes, ACTUATORS, strict=True):
        flown = np.concatenate([command[field], command[unlimited]])
        flown = flown[np.isfinite(flown)]
        ax.plot(t, command[field], color=_MEASURED, lw=2.2, label="commanded")
        ax.plot(t, command[unlimited], color=_REQUESTED, lw=1, label="requested (before limits)")
        held = np.asarray(command[saturated], dtype=bool)
        if held.any():
            ax.plot(
                t[held], command[field][held], "x", color=_LIMIT, ms=4, label=f"held by a limit ({held.sum()} ticks)"
            )
        low, high = (float(flown.min()), float(flown.max())) if flown.size else (0.0, 1.0)
        span = max(high - low, 1e-3)
        ax.set_ylim(low - 0.15 * span, high + 0.35 * span)
        limits = context.limits.get(name)
        if limits is not None:
            shown = [v for v in limits if low - 0.15 * span <= v <= high + 0.35 * span]
            for value in shown:
                ax.axhline(value, color=_LIMIT, lw=1, ls="--")
            ax.set_title(
                f"{name}: limits {limits[0]:g} … {limits[1]:g}{'' if unit == '1' else ' ' + unit}"
                + ("" if len(shown) == 2 else " (off this scale)"),
                fontsize="small",
            )
        ax.set_ylabel(f"{name} [{'0..1' if unit == '1' else unit}]")
        if unit == "rad":
            ax.secondary_yaxis("right", functions=(np.degrees, np.radians)).set_ylabel(f"{name} [deg]")
        ax.legend(loc="best", fontsize="small")


def _timing(left: Any, timing: Mapping[str, np.ndarray] | None, context: PlotContext) -> None:
    """Row 3, both columns: wake lateness and telemetry to command against the tick period."""
    if timing is None or "flight_time_s" not in timing:
        left.text(0.5, 0.5, "loop timing not recorded", ha="center", transform=left.transAxes)
        return
    t = timing["flight_time_s"]
    samples = [timing[f] for f in ("lateness_us", "telemetry_to_command_us") if f in timing]
    left.plot(t, timing["lateness_us"], color=_MEASURED, lw=2.0, label="wake lateness")
    if "telemetry_to_command_us" in timing:
        left.plot(t, timing["telemetry_to_command_us"], color=_REQUESTED, lw=0.6, label="telemetry → command")
    top = float(np.nanpercentile(np.concatenate(samples), 99.0)) if samples else 1.0
    if context.period_s is not None:
        period_us = context.period_s * 1e6
        left.axhline(period_us, color=_LIMIT, lw=1.2, label=f"tick period {period_us:.0f} µs")
        top = max(top, 1.3 * period_us)
    peak = float(np.nanmax(np.concatenate(samples))) if samples else 0.0
    left.set_ylim(0.0, 1.15 * top)
    if peak > 1.15 * top:
        left.set_title(
            f"loop timing: max {peak:.0f} µs off this scale (scaled to p99 and the period)", fontsize="small"
        )
    left.set_ylabel("loop timing [µs]")
    left.set_xlabel("flight time [s]")
    left.legend(loc="upper right", fontsize="small")


def context_from_run(
    arrays: Mapping[str, Mapping[str, np.ndarray]],
    result: Mapping[str, Any],
    controller: Mapping[str, Any] | None,
) -> PlotContext:
    """Limits and tick period from the attached controller file, steps from ``analyze``'s result,
    disturbances from the ``disturbance`` events (placed on the tick clock by log time)."""
    limits: dict[str, tuple[float, float]] = {}
    period_s = None
    if controller is not None:
        for output in controller.get("outputs", ()):
            if "min" in output and "max" in output:
                limits[str(output["name"])] = (float(output["min"]), float(output["max"]))
        rate = controller.get("rate_hz")
        period_s = 1.0 / float(rate) if rate else None
    steps = sorted({float(step["flight_time_s"]) for step in result.get("steps", ())})
    disturbances: list[float] = []
    events, sp = arrays.get(EVENTS.topic), arrays[SETPOINT.topic]
    if events is not None and "log_time_ns" in events and "log_time_ns" in sp:
        mask = np.asarray(events["name"]) == "disturbance"
        disturbances = np.interp(
            np.asarray(events["log_time_ns"], dtype=float)[mask],
            np.asarray(sp["log_time_ns"], dtype=float),
            np.asarray(sp["flight_time_s"], dtype=float),
        ).tolist()
    return PlotContext(limits=limits, period_s=period_s, steps_s=steps, disturbances_s=disturbances)


def plot_title(info: Mapping[str, Any], controller_sha: str | None) -> str:
    """``run · aircraft · controller · start (UTC)`` from ``logs.summary.run_info``."""
    parts = [str(info.get("file", "run"))]
    if info.get("aircraft"):
        parts.append(f"aircraft {info['aircraft']}")
    parts.append(f"controller {controller_sha[:12]}" if controller_sha else "no controller attached")
    if info.get("start_time_utc"):
        parts.append(f"flown {info['start_time_utc']}")
    return " · ".join(parts)


__all__ = ["PlotContext", "context_from_run", "plot_run", "plot_title"]
