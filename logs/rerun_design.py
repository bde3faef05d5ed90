"""What the view draws from the controller file that flies: its actuator limits and its design prediction.

:class:`OutputLimits` are the elevator and throttle limits of the controller
file's ``outputs``; :func:`design_predictor` gives the :data:`Predictor` that
runs the flown setpoints through the design's sampled closed loop
(``design.prediction``). Both the live sink (``logs/rerun_live.py``) and the
conversion of a run log (``logs/rerun_log.py``) hand them to
:class:`logs.rerun_convert.RerunConverter`. Nothing here imports ``rerun``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from logs.errors import LogError

if TYPE_CHECKING:
    from design.controller_file import ControllerFile

#: ``predictor(flight_time_s, airspeed_setpoint_m_s, pitch_setpoint_rad)`` ->
#: ``(airspeed_predicted_m_s, pitch_predicted_rad)``, arrays of the same length.
Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class OutputLimits:
    """Actuator position limits to draw, in the command's units, and the rate limits to name.

    Elevator in rad (positive trailing edge down), throttle ``0..1``; rate
    limits per second (``None``: not known).
    """

    elevator_min_rad: float
    elevator_max_rad: float
    throttle_min_norm: float
    throttle_max_norm: float
    elevator_rate_per_s: float | None = None
    throttle_rate_per_s: float | None = None

    def __post_init__(self) -> None:
        for name, low, high in (
            ("elevator", self.elevator_min_rad, self.elevator_max_rad),
            ("throttle", self.throttle_min_norm, self.throttle_max_norm),
        ):
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise LogError(f"{name} limits must be finite with min < max, got min={low!r}, max={high!r}")

    @classmethod
    def from_controller(cls, controller: Mapping[str, Any]) -> OutputLimits:
        """The limits of the ``outputs`` named ``elevator`` and ``throttle`` of a controller file."""
        try:
            outputs = {str(o["name"]): o for o in controller["outputs"]}
            elevator, throttle = outputs["elevator"], outputs["throttle"]
            return cls(
                elevator_min_rad=float(elevator["min"]),
                elevator_max_rad=float(elevator["max"]),
                throttle_min_norm=float(throttle["min"]),
                throttle_max_norm=float(throttle["max"]),
                elevator_rate_per_s=_optional_float(elevator.get("rate_limit_per_s")),
                throttle_rate_per_s=_optional_float(throttle.get("rate_limit_per_s")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(
                f"controller file has no usable elevator/throttle limits in 'outputs' ({exc!r}); "
                "expected entries named 'elevator' and 'throttle' with numeric 'min' and 'max'"
            ) from exc


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def design_predictor(controller: ControllerFile) -> Predictor:
    """The design-predicted airspeed and pitch for the setpoints flown.

    Setpoints become model units, ``r = (setpoint - trim) / per_model_unit``
    per controller input; ``design.prediction.sampled_loop_outputs`` runs the
    sampled loop by a prefix scan (plant and controller from trim, zero state, one row per
    tick at the controller's rate, no limits); its outputs go back to
    engineering units, ``trim + per_model_unit * y``.
    """
    from design.prediction import sampled_loop_outputs

    names = [signal.name for signal in controller.inputs]
    if names != ["airspeed", "pitch"]:
        raise LogError(f"the controller's inputs are {names}; the view predicts ['airspeed', 'pitch']")
    trim = np.array([signal.trim for signal in controller.inputs], dtype=np.float64)
    scale = np.array([signal.per_model_unit for signal in controller.inputs], dtype=np.float64)

    def predict(
        flight_time_s: np.ndarray, airspeed_m_s: np.ndarray, pitch_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        del flight_time_s  # one row per tick: the sampled loop's own clock
        setpoints = np.column_stack([airspeed_m_s, pitch_rad])
        outputs = trim + scale * sampled_loop_outputs(controller, (setpoints - trim) / scale)
        return outputs[:, 0], outputs[:, 1]

    return predict

