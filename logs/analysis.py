"""Judge a run against its design: step metrics, actuators, failsafes, loop timing.

Pure functions from a run's arrays (``logs.reader.Run.arrays``) to plain
result dicts (JSON-ready). The design-predicted response is handed in as
an array, so this module needs nothing from ``design/``; ``logs/prediction.py``
computes it from the run's attached controller file.

Steps. A *transition* of a setpoint channel starts at a tick whose setpoint
differs from the previous tick's by more than ``step_tolerance`` (in the
channel's unit) and extends over the following ticks that keep changing
(a ramp is one transition). It runs from the setpoint before, ``r0``, to
the setpoint after, ``r1``; its response window lasts until the next
transition of either channel, the next ``disturbance`` event (the
scenario's impulse disturbances), or the end of the run, so one step's
metrics never include another's response (as ``autopilot fly``'s summary
judges them). With
``z(t) = (y(t) - r0) / (r1 - r0)`` the normalised response (``y`` measured
or predicted, on the tick clock ``flight_time_s``, ``t`` from the start of
the transition):

* rise time: first time ``z >= 0.9`` minus first time ``z >= 0.1``
  (``None`` if ``z`` never reaches 0.9);
* overshoot: ``100 * max(0, max z - 1)`` percent;
* settling time (2 %): the end of the last sample with ``|z - 1| > 0.02``
  (``settling_band`` keyword), i.e. from then on the response stays in the
  band; ``None`` if it is still outside at the end of the window;
* steady-state error: ``r1 - mean(y)`` over the last ``steady_fraction``
  (default 10 %) of the window, in the channel's unit.

RMS flown-vs-predicted: root mean square of ``y_measured - y_predicted``
over the engaged ticks (and per window).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from logs.channels import COMMAND, CONTROLLER_STATE, EVENTS, LEVEL_WARNING, LOOP_TIMING, SETPOINT

#: Topics ``analyze`` cannot do without.
REQUIRED_TOPICS = (SETPOINT.topic, COMMAND.topic, CONTROLLER_STATE.topic)
#: Topics it uses when present.
OPTIONAL_TOPICS = (LOOP_TIMING.topic, EVENTS.topic)

#: Setpoint channels: name, setpoint field, measurement field (/controller_state), unit.
CHANNELS = (
    ("airspeed", "airspeed_m_s", "measured_airspeed_m_s", "m/s"),
    ("pitch", "pitch_rad", "measured_pitch_rad", "rad"),
)
#: Actuators: name, command field, unlimited field, saturation flag, unit.
ACTUATORS = (
    ("elevator", "elevator_rad", "elevator_unlimited_rad", "elevator_saturated", "rad"),
    ("throttle", "throttle_norm", "throttle_unlimited_norm", "throttle_saturated", "1"),
)
TIMING_FIELDS = ("lateness_us", "compute_us", "telemetry_to_command_us")
_TICK = ("tick", "flight_time_s")
#: The fields analyze reads of each topic (``Run.arrays_many(..., fields=FIELDS)``).
FIELDS: dict[str, tuple[str, ...]] = {
    SETPOINT.topic: (*_TICK, *(f for _, f, _, _ in CHANNELS)),
    CONTROLLER_STATE.topic: (*_TICK, *(m for _, _, m, _ in CHANNELS)),
    COMMAND.topic: (*_TICK, "engaged", *(x for a in ACTUATORS for x in a[1:4])),
    LOOP_TIMING.topic: (*_TICK, *TIMING_FIELDS, "overruns", "early"),
    EVENTS.topic: ("name", "level", "message"),
}
PERCENTILES = (50.0, 90.0, 99.0, 99.9, 100.0)



@dataclass(frozen=True)
class StepMetricsConfig:
    """Tolerances of the step metrics (see module docstring)."""

    step_tolerance: float = 1e-9
    settling_band: float = 0.02
    rise_low: float = 0.1
    rise_high: float = 0.9
    steady_fraction: float = 0.1

    def __post_init__(self) -> None:
        if not self.step_tolerance >= 0.0:
            raise ValueError(f"step_tolerance must be >= 0, got {self.step_tolerance}")
        if not 0.0 < self.settling_band < 1.0:
            raise ValueError(f"settling_band must be in (0, 1), got {self.settling_band}")
        if not 0.0 <= self.rise_low < self.rise_high <= 1.0:
            raise ValueError(f"need 0 <= rise_low < rise_high <= 1, got {self.rise_low}, {self.rise_high}")
        if not 0.0 < self.steady_fraction <= 1.0:
            raise ValueError(f"steady_fraction must be in (0, 1], got {self.steady_fraction}")


def analyze_arrays(
    arrays: Mapping[str, Mapping[str, np.ndarray]],
    *,
    predicted: np.ndarray | None = None,
    config: StepMetricsConfig = StepMetricsConfig(),
) -> dict[str, Any]:
    """The analysis of one run from its arrays (topic -> field -> array).

    ``arrays`` must hold ``REQUIRED_TOPICS``; ``OPTIONAL_TOPICS`` are used
    when present. ``predicted`` is the design-predicted response to the
    logged setpoints, an ``(n, 2)`` array in engineering units (columns in
    ``CHANNELS`` order, one row per ``/setpoint`` record); without it the
    ``predicted`` entries are ``None``.
    """
    setpoint = arrays[SETPOINT.topic]
    state = arrays[CONTROLLER_STATE.topic]
    command = arrays[COMMAND.topic]
    ticks = np.asarray(setpoint["tick"])
    t = np.asarray(setpoint["flight_time_s"], dtype=float)
    sp = np.column_stack([np.asarray(setpoint[f], dtype=float) for _, f, _, _ in CHANNELS])
    measured = np.column_stack([_align(ticks, state["tick"], state[m]) for _, _, m, _ in CHANNELS])
    engaged = _align(ticks, command["tick"], command["engaged"].astype(float)) > 0.5

    if predicted is not None:
        predicted = np.asarray(predicted, dtype=float)
        if predicted.shape != sp.shape:
            raise ValueError(f"predicted response has shape {predicted.shape}, expected {sp.shape}")

    transitions = [_transitions(sp[:, j], config.step_tolerance) for j in range(len(CHANNELS))]
    cuts = sorted({start for channel in transitions for start, _, _, _ in channel} | set(_disturbance_ticks(arrays, setpoint)))
    steps = []
    rms = {}
    for j, (name, field, _, unit) in enumerate(CHANNELS):
        y_pred = predicted[:, j] if predicted is not None else None
        for start, _, r0, r1 in transitions[j]:
            later = [c for c in cuts if c > start]
            end = later[0] if later else len(t)
            steps.append(_step(name, field, unit, t, ticks, measured[:, j], y_pred, start, end, r0, r1, config))
        rms[name] = _rms(measured[:, j], y_pred, engaged) if y_pred is not None else None
    steps.sort(key=lambda step: (step["tick"], step["channel"]))

    return {
        "ticks": int(len(ticks)),
        "flight_time_s": float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        "engaged_fraction": float(engaged.mean()) if len(engaged) else 0.0,
        "steps": steps,
        "rms_flown_vs_predicted": rms,
        "actuators": _actuators(command),
        "failsafes": _events(arrays.get(EVENTS.topic), setpoint),
        "loop_timing": _timing(arrays.get(LOOP_TIMING.topic)),
    }


def step_metrics(
    t_s: np.ndarray, y: np.ndarray, r0: float, r1: float, *, config: StepMetricsConfig = StepMetricsConfig()
) -> dict[str, float | None]:
    """Rise time, overshoot, settling time and steady-state error of one response window.

    ``t_s`` starts at the transition (``t_s[0]`` is its first tick); see the
    module docstring for the definitions.
    """
    t_s = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    valid = np.isfinite(y)
    t_s, y = t_s[valid], y[valid]
    if len(y) == 0 or r1 == r0:
        return {"rise_time_s": None, "overshoot_pct": None, "settling_time_s": None, "steady_state_error": None}
    z = (y - r0) / (r1 - r0)
    t_rel = t_s - t_s[0]
    rise = None
    low = np.flatnonzero(z >= config.rise_low)
    high = np.flatnonzero(z >= config.rise_high)
    if len(low) and len(high):
        rise = float(t_rel[high[0]] - t_rel[low[0]])
    overshoot = float(100.0 * max(0.0, float(z.max()) - 1.0))
    outside = np.flatnonzero(np.abs(z - 1.0) > config.settling_band)
    if len(outside) == 0:
        settling: float | None = 0.0
    elif outside[-1] == len(z) - 1:
        settling = None
    else:
        settling = float(t_rel[outside[-1] + 1])
    n_tail = max(1, int(round(config.steady_fraction * len(y))))
    sse = float(r1 - y[-n_tail:].mean())
    return {"rise_time_s": rise, "overshoot_pct": overshoot, "settling_time_s": settling, "steady_state_error": sse}


def _disturbance_ticks(arrays: Mapping[str, Mapping[str, np.ndarray]], setpoint: Mapping[str, np.ndarray]) -> list[int]:
    """Indices (into ``/setpoint``) of the ticks that logged a ``disturbance`` event."""
    events = arrays.get(EVENTS.topic)
    if events is None or "name" not in events or not len(events["name"]):
        return []
    times = np.asarray(events["log_time_ns"])[np.asarray(events["name"]) == "disturbance"]
    return [int(k) for k in np.searchsorted(np.asarray(setpoint["log_time_ns"]), times)]


def _transitions(r: np.ndarray, tolerance: float) -> list[tuple[int, int, float, float]]:
    """``(start, end, r0, r1)``: index range of each response window and its setpoints."""
    if len(r) < 2:
        return []
    changing = np.abs(np.diff(r)) > tolerance  # changing[k]: r[k+1] != r[k]
    idx = np.flatnonzero(changing) + 1
    if len(idx) == 0:
        return []
    starts = [int(idx[0])]
    ends_of_change = []
    for a, b in itertools.pairwise(idx):
        if b != a + 1:
            ends_of_change.append(int(a))
            starts.append(int(b))
    ends_of_change.append(int(idx[-1]))
    out = []
    for n, (s, last) in enumerate(zip(starts, ends_of_change)):
        end = starts[n + 1] if n + 1 < len(starts) else len(r)
        out.append((s, end, float(r[s - 1]), float(r[last])))
    return out


def _step(
    name: str,
    field: str,
    unit: str,
    t: np.ndarray,
    ticks: np.ndarray,
    y: np.ndarray,
    y_pred: np.ndarray | None,
    start: int,
    end: int,
    r0: float,
    r1: float,
    config: StepMetricsConfig,
) -> dict[str, Any]:
    window = slice(start, end)
    result: dict[str, Any] = {
        "channel": name,
        "field": field,
        "unit": unit,
        "tick": int(ticks[start]),
        "flight_time_s": float(t[start]),
        "window_s": float(t[end - 1] - t[start]),
        "from": r0,
        "to": r1,
        "size": r1 - r0,
        "measured": step_metrics(t[window], y[window], r0, r1, config=config),
        "predicted": None,
        "rms_flown_vs_predicted": None,
    }
    if y_pred is not None:
        result["predicted"] = step_metrics(t[window], y_pred[window], r0, r1, config=config)
        result["rms_flown_vs_predicted"] = _rms(y[window], y_pred[window], np.ones(end - start, dtype=bool))
    return result


def _rms(y: np.ndarray, y_pred: np.ndarray, mask: np.ndarray) -> float | None:
    d = (y - y_pred)[mask]
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if len(d) else None


def _align(ticks: np.ndarray, other_ticks: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (indexed by ``other_ticks``) at ``ticks``; NaN where a tick is missing."""
    other_ticks = np.asarray(other_ticks)
    values = np.asarray(values, dtype=float)
    if np.array_equal(other_ticks, ticks) and bool(np.all(ticks[1:] > ticks[:-1])):
        return values.copy()  # the usual case, one record per tick on both channels: nothing to look up
    out = np.full(len(ticks), np.nan)
    if len(other_ticks) == 0:
        return out
    order = np.argsort(other_ticks, kind="stable")
    sorted_ticks = other_ticks[order]
    pos = np.clip(np.searchsorted(sorted_ticks, ticks), 0, len(sorted_ticks) - 1)
    hit = sorted_ticks[pos] == ticks
    out[hit] = values[order][pos[hit]]
    return out


def _actuators(command: Mapping[str, np.ndarray]) -> dict[str, Any]:
    t = np.asarray(command["flight_time_s"], dtype=float)
    dt = np.diff(t, append=t[-1]) if len(t) else t
    if len(dt) > 1:
        dt[-1] = float(np.median(dt[:-1]))
    out: dict[str, Any] = {}
    for name, field, unlimited, saturated, unit in ACTUATORS:
        x = np.asarray(command[field], dtype=float)
        entry: dict[str, Any] = {
            "unit": unit,
            "min": float(np.nanmin(x)) if len(x) else None,
            "max": float(np.nanmax(x)) if len(x) else None,
            "peak_abs": float(np.nanmax(np.abs(x))) if len(x) else None,
        }
        if unlimited in command:
            u = np.asarray(command[unlimited], dtype=float)
            entry["unlimited_min"] = float(np.nanmin(u)) if len(u) and np.isfinite(u).any() else None
            entry["unlimited_max"] = float(np.nanmax(u)) if len(u) and np.isfinite(u).any() else None
        if saturated in command:
            sat = np.asarray(command[saturated], dtype=bool)
            entry["saturated_ticks"] = int(sat.sum())
            entry["saturated_s"] = float(dt[sat].sum())
            entry["saturated_fraction"] = float(sat.mean()) if len(sat) else 0.0
        out[name] = entry
    if "engaged" in command:
        engaged = np.asarray(command["engaged"], dtype=bool)
        out["disengaged_ticks"] = int((~engaged).sum())
        out["disengaged_s"] = float(dt[~engaged].sum())
    return out


def _events(events: Mapping[str, np.ndarray] | None, setpoint: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Event counts and the failsafe/warning+ events, timed on the tick clock (interpolated by log time)."""
    if events is None or len(events.get("log_time_ns", ())) == 0:
        return {"count": 0, "failsafe_count": 0, "events": []}
    names = events.get("name", np.array([], dtype=object))
    levels = events.get("level", np.zeros(len(names), dtype=np.int64))
    flight_time_s = np.interp(
        np.asarray(events["log_time_ns"], dtype=float),
        np.asarray(setpoint["log_time_ns"], dtype=float),
        np.asarray(setpoint["flight_time_s"], dtype=float),
    )
    listed = []
    failsafes = 0
    for k in range(len(names)):
        name = str(names[k])
        if name == "failsafe":
            failsafes += 1
        if name == "failsafe" or int(levels[k]) >= LEVEL_WARNING:
            listed.append(
                {"flight_time_s": float(flight_time_s[k]), "name": name, "level": int(levels[k]), "message": str(events["message"][k])}
            )
    return {"count": int(len(names)), "failsafe_count": failsafes, "events": listed}


def _timing(timing: Mapping[str, np.ndarray] | None) -> dict[str, Any] | None:
    if timing is None or len(timing.get("log_time_ns", ())) == 0:
        return None
    out: dict[str, Any] = {"ticks": int(len(timing["log_time_ns"]))}
    for field in TIMING_FIELDS:
        if field not in timing:
            continue
        x = np.asarray(timing[field], dtype=float)
        x = x[np.isfinite(x)]
        if not len(x):
            out[field] = None
            continue
        out[field] = {_label(p): float(v) for p, v in zip(PERCENTILES, np.percentile(x, PERCENTILES))}
    if "overruns" in timing:
        out["overruns"] = int(np.max(timing["overruns"]))
    early = timing.get("early")
    if early is not None and len(early) and all(isinstance(v, (bool, np.bool_)) for v in early[:1]):
        out["early_ticks"] = int(np.count_nonzero(np.asarray(early, dtype=bool)))  # logs of earlier versions: absent
    return out


def _label(percentile: float) -> str:
    return "max" if percentile == 100.0 else f"p{percentile:g}"
