"""``analyze`` end to end on an opened run: read the arrays it needs, predict, analyse."""

from __future__ import annotations

import json
import warnings
from typing import Any

import numpy as np

from logs.analysis import FIELDS, OPTIONAL_TOPICS, REQUIRED_TOPICS, analyze_arrays
from logs.channels import COMMAND, SETPOINT
from logs.foreign.analysis import IMPORT_KEY, hold_setpoints, imported_actuators
from logs.prediction import SentDisturbances, predicted_response
from logs.reader import Run


def analyze_run(
    run: Run, *, disturbances: SentDisturbances
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]], np.ndarray | None]:
    """``(results, arrays, predicted)`` for ``run``; ``LogFormatError`` if it lacks the channels analyze needs.

    ``disturbances``: the impulses the run's vehicle was sent, predicted with
    the steps (``autopilot.run_log.sent_disturbances`` reads them from the
    run's scenario and config).
    """
    run.require(REQUIRED_TOPICS, purpose="analyze")
    topics = [*REQUIRED_TOPICS, *(t for t in OPTIONAL_TOPICS if run.counts.get(t, 0))]
    imported = IMPORT_KEY in run.run_metadata
    imported_command = ("tick", "flight_time_s", "engaged", "elevator_norm", "throttle_norm")
    fields = {**FIELDS, COMMAND.topic: imported_command} if imported else FIELDS
    arrays = run.arrays_many(topics, fields=fields)
    steps_note = hold_setpoints(arrays) if imported else None
    predicted, note = predicted_response(run, arrays[SETPOINT.topic], disturbances=disturbances)
    if imported:
        with warnings.catch_warnings():  # the limited/unlimited commands are not in a foreign log: all NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            placeholders = {**arrays, COMMAND.topic: _placeholders(arrays[COMMAND.topic])}
            result = analyze_arrays(placeholders, predicted=predicted)
        missing = json.loads(run.run_metadata.get("import_missing", "{}"))
        result["actuators"] = imported_actuators(arrays[COMMAND.topic], missing)
    else:
        result = analyze_arrays(arrays, predicted=predicted)
    result = {
        "run": {"file": run.path.name, "finished": run.finished, "recovered": run.recovered, "recovery_note": run.recovery_note},
        "prediction": note,
        **({"steps_from": steps_note} if imported else {}),
        **result,
    }
    return result, arrays, predicted


def _placeholders(command: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The actuator columns ``analyze_arrays`` reads, NaN: its actuator summary is replaced for an imported log."""
    nan = np.full(len(command["tick"]), np.nan)
    return {**command, "elevator_rad": nan, "throttle_norm": nan}
