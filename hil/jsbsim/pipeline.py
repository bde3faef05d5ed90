"""From a JSBSim model and a condition to a validated linear model: load, trim, linearize, measure, validate.

Every stage works on its own freshly loaded and trimmed copy of the model
(loading and trimming take tens of milliseconds; ``FGLinearization`` and the
actuator measurements change the copy they run on), all from one private
root with the model's input/output directives stripped (:mod:`hil.jsbsim.models`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hil.jsbsim import actuators, validate
from hil.jsbsim.condition import FlightCondition
from hil.jsbsim.linearize import LinearModel, linearize
from hil.jsbsim.models import Directive, MessageLog, ModelSource, import_jsbsim, open_fdm, prepared_model
from hil.jsbsim.trim import TrimResult, trim


@dataclass(frozen=True)
class SurfaceRange:
    """The elevator surface at the ends of the total pitch command (-1, +1), radians."""

    at_minus_one_rad: float
    at_plus_one_rad: float


@dataclass(frozen=True)
class Linearization:
    """Everything ``autopilot linearize`` reports and writes."""

    source: ModelSource
    jsbsim_version: str
    stripped: tuple[Directive, ...]
    trim: TrimResult
    model: LinearModel
    elevator: actuators.ActuatorFit
    engine: actuators.ActuatorFit
    surface: SurfaceRange
    comparisons: tuple[validate.Comparison, ...]
    dt_s: float
    seconds: dict[str, float]


def _surface_range(fdm: Any, pitch_trim: float) -> SurfaceRange:
    """Surface position (rad) with the total pitch command at -1 and +1, airframe frozen."""
    actuators.freeze_airframe(fdm)
    ends = []
    for total in (-1.0, 1.0):
        fdm["fcs/elevator-cmd-norm"] = total - pitch_trim
        for _ in range(round(2.0 / fdm.get_delta_t())):  # 2 s: through any servo lag
            fdm.run()
        ends.append(float(fdm["fcs/elevator-pos-rad"]))
    return SurfaceRange(*ends)


def linearize_model(
    model: str,
    condition: FlightCondition,
    *,
    strip_directives: bool = True,
    validate_model: bool = True,
    max_error_pct: float = 10.0,
) -> Linearization:
    """Trim, linearize, measure the actuators and validate ``model`` at ``condition``.

    Raises the :mod:`hil.jsbsim.errors` of each stage: the model not found or
    refused, the trim failed or outside the envelope, the validation error
    above ``max_error_pct``.
    """
    jsbsim = import_jsbsim()
    seconds: dict[str, float] = {}
    clock = time.perf_counter()
    with prepared_model(model, strip_directives=strip_directives) as prepared:
        name = prepared.source.name

        def trimmed() -> Any:
            log = MessageLog()
            fdm = open_fdm(prepared, log)
            trim(fdm, name, condition, log)
            return fdm

        log = MessageLog()
        first = open_fdm(prepared, log)
        trim_result = trim(first, name, condition, log)
        dt_s = first.get_delta_t()
        seconds["load_and_trim"] = _lap(seconds, clock)
        linear = linearize(first, model=name)
        seconds["linearize"] = _lap(seconds, clock)
        elevator = actuators.measure_elevator(trimmed())
        engine = actuators.measure_engine(trimmed())
        surface = _surface_range(trimmed(), trim_result.pitch_trim_norm)
        seconds["actuators"] = _lap(seconds, clock)
        comparisons = _validate(linear, (elevator, engine), trim_result, dt_s, trimmed)
        seconds["validate"] = _lap(seconds, clock)
        if validate_model:
            validate.check(list(comparisons), model=name, max_error_pct=max_error_pct)
        return Linearization(
            source=prepared.source,
            jsbsim_version=str(jsbsim.__version__),
            stripped=prepared.stripped,
            trim=trim_result,
            model=linear,
            elevator=elevator,
            engine=engine,
            surface=surface,
            comparisons=comparisons,
            dt_s=dt_s,
            seconds=seconds,
        )


def _validate(
    linear: LinearModel,
    acts: tuple[actuators.ActuatorFit, actuators.ActuatorFit],
    trim_result: TrimResult,
    dt_s: float,
    trimmed: Callable[[], Any],
    *,
    throttle_step_norm: float = 0.05,
) -> tuple[validate.Comparison, ...]:
    """The doublet and the throttle step, the step toward the throttle's larger headroom (it must not saturate)."""
    up = trim_result.throttle_norm + throttle_step_norm <= 1.0
    experiments = (
        validate.doublet(dt_s),
        validate.throttle_step(dt_s, amplitude=throttle_step_norm if up else -throttle_step_norm),
    )
    kind = trim_result.condition.airspeed_kind
    return tuple(validate.compare(linear, acts, e, kind, trimmed) for e in experiments)


def _lap(seconds: dict[str, float], start: float) -> float:
    """Seconds since ``start`` not yet counted in ``seconds``."""
    return time.perf_counter() - start - sum(seconds.values())
