"""The end-of-flight summary: flown versus design-predicted, actuators, timing.

The metrics are those of ``autopilot analyze`` (``logs.analysis``: rise
time, overshoot, 2 % settling time and steady-state error per setpoint step,
actuator peaks and time saturated, loop-timing percentiles), computed here
from the flight's in-memory series, so the table is there even without a
run log and agrees with ``analyze`` on the log.

The prediction is ``design.prediction.sampled_loop_outputs`` (the sampled
loop of ``simulate_sampled_loop`` by a prefix scan, equal to rounding): the
controller file's own discrete controller on its own plant model, fed the
flown setpoints, with the scenario's impulse disturbances added as the output
disturbance the design assumes, ``w_i = L⁻¹[t_i/ψ_i] e0_i`` (paper (3), with
``t_i`` and ``ψ_i`` from the controller file's ``design.channels``), starting
one tick after the tick that sent it (when the simulator applies it).
It has no limits and no actuator lags: differences show what those did.

Windows: each scenario step is judged from its start to the next scenario
event of any channel (another step, a disturbance) or the end of the
flight, so one step's metrics never include another's response.

Decoupling: for each step, the largest move of the *other* channel over the
step's window, as a fraction of the step size.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autopilot.flight_series import FlightResult
from autopilot.scenario import Scenario


def flight_arrays(result: FlightResult) -> dict[str, dict[str, np.ndarray]]:
    """The flight as ``topic -> field -> array``, the shape ``logs.analysis`` reads."""
    s = result.series
    ticks = np.arange(len(s.flight_time_s))
    t = np.asarray(s.flight_time_s, dtype=float)
    mono = np.asarray(s.tick_mono_ns, dtype=np.int64)
    events = s.events
    return {
        "/setpoint": {
            "tick": ticks,
            "flight_time_s": t,
            "log_time_ns": mono,
            "airspeed_m_s": np.asarray(s.setpoint_airspeed_m_s, dtype=float),
            "pitch_rad": np.asarray(s.setpoint_pitch_rad, dtype=float),
        },
        "/controller_state": {
            "tick": ticks,
            "measured_airspeed_m_s": np.asarray(s.measured_airspeed_m_s, dtype=float),
            "measured_pitch_rad": np.asarray(s.measured_pitch_rad, dtype=float),
        },
        "/command": {
            "tick": ticks,
            "flight_time_s": t,
            "engaged": np.asarray(s.engaged, dtype=bool),
            "elevator_rad": np.asarray(s.elevator_rad, dtype=float),
            "throttle_norm": np.asarray(s.throttle_norm, dtype=float),
            "elevator_unlimited_rad": np.asarray(s.elevator_unlimited_rad, dtype=float),
            "throttle_unlimited_norm": np.asarray(s.throttle_unlimited_norm, dtype=float),
            "elevator_saturated": np.asarray(s.elevator_saturated, dtype=bool),
            "throttle_saturated": np.asarray(s.throttle_saturated, dtype=bool),
        },
        "/loop_timing": {
            "log_time_ns": mono,
            "lateness_us": np.asarray(s.lateness_us, dtype=float),
            "compute_us": np.asarray(s.compute_us, dtype=float),
            "telemetry_to_command_us": np.asarray(s.telemetry_to_command_us, dtype=float),
            "overruns": np.asarray(s.overruns, dtype=np.int64),
        },
        "/events": {
            "log_time_ns": np.array([e[0] for e in events], dtype=np.int64),
            "name": np.array([e[1] for e in events], dtype=object),
            "level": np.array([e[2] for e in events], dtype=np.int64),
            "message": np.array([e[3] for e in events], dtype=object),
        },
    }


def disturbance_model(controller: Any, scenario: Scenario, t_s: np.ndarray, *, sent: bool) -> np.ndarray:
    """Output disturbance ``w`` (model units, ``(N, m)``) of the scenario's impulses at ticks ``t_s``.

    ``design.prediction.impulse_output_disturbance``: paper (3) on the tick
    grid from a few matrix exponentials (not one per tick).
    """
    from design.prediction import impulse_output_disturbance

    if not sent or not scenario.disturbances:
        return np.zeros((len(t_s), len(controller.inputs)))
    return impulse_output_disturbance(controller, [(d.at_s, d.e0) for d in scenario.disturbances], t_s)


def predicted(controller: Any, scenario: Scenario, result: FlightResult, *, disturbances_sent: bool) -> tuple[np.ndarray, str]:
    """The design-predicted outputs (engineering units, ``(N, 2)``) for the flown setpoints."""
    from design.prediction import sampled_loop_outputs

    s = result.series
    t = np.asarray(s.flight_time_s, dtype=float)
    sp = np.column_stack([np.asarray(s.setpoint_airspeed_m_s), np.asarray(s.setpoint_pitch_rad)])
    trim = np.array([sig.trim for sig in controller.inputs])
    scale = np.array([sig.per_model_unit for sig in controller.inputs])
    w = disturbance_model(controller, scenario, t, sent=disturbances_sent)
    y_model = sampled_loop_outputs(controller, (sp - trim) / scale, output_disturbance_model=w)
    note = f"design.prediction of controller {controller.sha256[:12]} at {controller.rate_hz:g} Hz"
    if disturbances_sent and scenario.disturbances:
        note += ", impulse disturbances through the design's t_i/psi_i"
    return trim + scale * y_model, note


def coupling(
    arrays: dict[str, dict[str, np.ndarray]],
    steps: list[dict[str, Any]],
    *,
    controller: Any,
    predicted_y: np.ndarray,
) -> None:
    """Add ``coupling`` to each step: the other channel's largest departure from its own prediction.

    In model units, as a fraction of the step size: ``max |y_j - ŷ_j| / |Δr_i|`` over the step's window,
    where ``ŷ`` (the design prediction, decoupled by construction) already holds channel ``j``'s own
    steps and disturbances, so what remains is what channel ``i``'s step did to ``j``. The design's own
    figure is the controller file's ``predicted.coupling_per_unit_step``.
    """
    names = ("airspeed", "pitch")
    scale = np.array([sig.per_model_unit for sig in controller.inputs])
    measured = np.column_stack(
        [arrays["/controller_state"]["measured_airspeed_m_s"], arrays["/controller_state"]["measured_pitch_rad"]]
    )
    t = arrays["/setpoint"]["flight_time_s"]
    design = controller.document.get("predicted", {}).get("coupling_per_unit_step")
    for step in steps:
        j = names.index(step["channel"])
        other = 1 - j
        start = int(np.searchsorted(t, step["flight_time_s"] - 1e-9))
        end = int(np.searchsorted(t, step["flight_time_s"] + step["window_s"] + 1e-9, side="right"))
        size_model = abs(step["size"]) / scale[j]
        value = None
        if size_model > 0 and end > start:
            departure = np.abs(measured[start:end, other] - predicted_y[start:end, other]) / scale[other]
            value = float(np.nanmax(departure) / size_model)
        step["coupling"] = {"measured": value, "design": design}


_PER_TICK_TOPICS = ("/setpoint", "/controller_state", "/command")


def _slice(arrays: dict[str, dict[str, np.ndarray]], window: slice) -> dict[str, dict[str, np.ndarray]]:
    return {topic: {k: v[window] for k, v in arrays[topic].items()} for topic in _PER_TICK_TOPICS}


def windowed_steps(
    arrays: dict[str, dict[str, np.ndarray]], scenario: Scenario, y_pred: np.ndarray
) -> list[dict[str, Any]]:
    """``logs.analysis`` step metrics, each step in its own window (see the module docstring)."""
    from logs.analysis import analyze_arrays

    t = arrays["/setpoint"]["flight_time_s"]
    names = ("airspeed", "pitch")
    events = sorted({seg.at_s for _, seg in scenario.steps()} | {d.at_s for d in scenario.disturbances})
    steps: list[dict[str, Any]] = []
    for channel, segment in scenario.steps():
        if not len(t) or segment.at_s <= t[0]:
            continue  # before the retained series (a flight longer than the series' capacity)
        later = [e for e in events if e > segment.at_s + 1e-9]
        start = max(int(np.searchsorted(t, segment.at_s - 1e-9)) - 1, 0)
        end = int(np.searchsorted(t, later[0] - 1e-9)) if later else len(t)
        if end - start < 3:
            continue
        window = slice(start, end)
        result = analyze_arrays(_slice(arrays, window), predicted=y_pred[window])
        steps += [step for step in result["steps"] if step["channel"] == names[channel]]
    return steps


def summarize(result: FlightResult, controller: Any, scenario: Scenario, bridge: Any) -> dict[str, Any]:
    """The summary as a JSON-ready dict (``logs.analysis`` results plus decoupling and counters)."""
    from logs.analysis import analyze_arrays

    arrays = flight_arrays(result)
    if len(result.series.flight_time_s) == 0:
        return {"ticks": 0, "ended": result.ended}
    y_pred, note = predicted(controller, scenario, result, disturbances_sent=bridge.config.simulator.disturbances)
    summary = analyze_arrays(arrays, predicted=y_pred)
    summary["steps"] = windowed_steps(arrays, scenario, y_pred)
    coupling(arrays, summary["steps"], controller=controller, predicted_y=y_pred)
    counters = bridge.counters
    summary.update(
        run={"file": "this flight", "finished": True},
        prediction=note,
        ended=result.ended,
        achieved_rate_hz=result.achieved_rate_hz,
        wall_s=result.wall_s,
        lockstep=result.lockstep,
        series_note=(
            f"the summary covers the last {len(result.series)} of {result.series.ticks} ticks"
            if result.series.wrapped
            else None
        ),
        counters={
            "messages": counters.messages,
            "bad_data": counters.bad_data,
            "other_system": counters.other_system,
            "rejected": dict(counters.rejected),
            "engages": counters.engages,
            "failsafes": counters.failsafes,
        },
    )
    return summary


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.3g} %"


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as the table ``autopilot fly`` prints."""
    from logs.summary import format_analysis

    if summary.get("ticks", 0) == 0:
        return f"No tick flown ({summary.get('ended')})."
    lines = [
        format_analysis(summary),
        "",
        "decoupling (other channel's largest departure from its prediction / step size, model units: flown | design)",
    ]
    for step in summary["steps"]:
        c = step["coupling"]
        lines.append(
            f"  {step['channel']:<9} step at {step['flight_time_s']:8.2f} s   {_percent(c['measured']):>10} | {_percent(c['design']):>10}"
        )
    speed = summary["flight_time_s"] / summary["wall_s"] if summary["wall_s"] > 0 else float("nan")
    clock = f"lockstep, {speed:.1f}x real time" if summary["lockstep"] else f"achieved rate {summary['achieved_rate_hz']:.4f} Hz"
    counters = summary["counters"]
    if summary.get("series_note"):
        lines.append(f"note            {summary['series_note']}")
    lines += [
        "",
        f"flight          ended: {summary['ended']}; {clock}; {summary['wall_s']:.2f} s wall",
        f"link            {counters['messages']} messages, {counters['bad_data']} bad, "
        f"{counters['other_system']} from other systems, rejected {counters['rejected'] or 'none'}; "
        f"{counters['engages']} engage(s), {counters['failsafes']} failsafe(s)",
    ]
    return "\n".join(lines)
