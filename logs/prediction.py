"""The design-predicted response of a run: the attached controller file flown on its own plant model.

``predicted_response(run, setpoint_arrays, disturbances=...)`` parses the run's
``controller.json`` attachment (``design.controller_file``), converts the
logged setpoints to model units (``(setpoint - trim) / per_model_unit`` per
controller input), computes the outputs of the sampled loop of
``design.prediction`` (discrete controller at the logged rate on the plant
model of the file, zero-order hold, starting at trim) and converts them back
to engineering units. The impulse disturbances the vehicle was sent come
from the caller as plain data (:class:`SentDisturbances`). It returns the ``(n, 2)`` array
``logs.analysis.analyze_arrays`` expects, or ``None`` with a reason when the
run has no usable controller attachment.

Speed: the loop is ``design.prediction.sampled_loop_outputs`` (a prefix scan
in numpy, about 0.2 s for an hour at 100 Hz, where the tick-by-tick
``simulate_sampled_loop`` takes about 4 s) and the scenario's impulse
disturbances ``design.prediction.impulse_output_disturbance`` (a grid of
matrix exponentials, milliseconds, where one ``expm`` per tick takes about
25 s for an hour); both equal their tick-by-tick definitions to rounding
(``tests/logs/test_logs_analysis.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from logs.analysis import CHANNELS
from logs.channels import ATTACHMENT_CONTROLLER
from logs.errors import LogFormatError
from logs.reader import Run


@dataclass(frozen=True)
class SentDisturbances:
    """The impulse disturbances a run's vehicle was sent, as plain data.

    The run's ``scenario.toml`` and ``config.toml`` attachments say which;
    they are the loop's files, parsed by the loop's parsers, so the caller
    that can read them hands the result here (``autopilot.run_log.sent_disturbances``):
    ``logs/`` does not import the loop.

    ``impulses``: ``(flight time s, e0 in model units * s per controller
    input)`` of each impulse sent, in scenario order; empty when none was sent.
    ``note``: when none was sent, why, appended to the prediction's note
    (e.g. ``"; the scenario's disturbances were not sent (sim_disturbances off)"``);
    ``""`` when the run had none to send.
    """

    impulses: tuple[tuple[float, tuple[float, ...]], ...] = ()
    note: str = ""


#: A run that sent no disturbance (or one whose scenario had none).
NO_DISTURBANCES = SentDisturbances()


def predicted_response(
    run: Run, setpoint: Mapping[str, np.ndarray], *, disturbances: SentDisturbances
) -> tuple[np.ndarray | None, str]:
    """``(predicted outputs in engineering units or None, a note saying where they came from)``."""
    attachment = run.attachments.get(ATTACHMENT_CONTROLLER)
    if attachment is None:
        return None, f"none: the run has no {ATTACHMENT_CONTROLLER} attachment"
    from design.controller_file import parse_controller_document
    from design.errors import DesignError
    from design.prediction import sampled_loop_outputs

    try:
        controller = parse_controller_document(
            attachment.data.decode("utf-8"), source=f"{run.path}:{ATTACHMENT_CONTROLLER}"
        )
    except (DesignError, UnicodeDecodeError) as exc:
        return None, f"none: the attached controller file is not usable ({exc})"
    names = [signal.name for signal in controller.inputs]
    wanted = [name for name, _, _, _ in CHANNELS]
    if names != wanted:
        raise LogFormatError(f"the attached controller's inputs are {names}; analyze compares {wanted}")
    sp = np.column_stack([np.asarray(setpoint[field], dtype=float) for _, field, _, _ in CHANNELS])
    trim = np.array([s.trim for s in controller.inputs])
    scale = np.array([s.per_model_unit for s in controller.inputs])
    w, disturbance_note = _disturbances(controller, disturbances, np.asarray(setpoint["flight_time_s"], dtype=float))
    y_model = sampled_loop_outputs(controller, (sp - trim) / scale, output_disturbance_model=w)
    note = f"sampled loop of controller {controller.sha256[:12]} at {controller.rate_hz:g} Hz (design.prediction)"
    return trim + scale * y_model, note + disturbance_note


def _disturbances(controller: Any, sent: SentDisturbances, t_s: np.ndarray) -> tuple[np.ndarray | None, str]:
    """The impulses sent as the design's output disturbance, as ``autopilot fly`` predicts them.

    ``w_i = L⁻¹[t_i/ψ_i] e0_i`` (paper (3)) from one tick after the
    disturbance's time (``design.prediction.impulse_output_disturbance``, the
    convention of ``autopilot.summary.disturbance_model``).
    """
    if not sent.impulses:
        return None, sent.note
    from design.prediction import impulse_output_disturbance

    w = impulse_output_disturbance(controller, list(sent.impulses), t_s)
    return w, ", impulse disturbances through the design's t_i/psi_i"
