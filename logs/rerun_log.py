"""A run log to a Rerun recording, for ``autopilot view``: the same converter the live view uses.

:func:`convert_run` reads a run log's messages in log-time order, maps their
MCAP log times back to the bridge's monotonic clock (``Run.run_clock``), and
feeds them to :class:`logs.rerun_convert.RerunConverter` through
:func:`convert_records`; the run's attached controller file gives the
actuator limits and the design prediction (``logs/rerun_design.py``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import rerun as rr

from logs import channels
from logs.errors import LogError
from logs.rerun_convert import MONO_TOPICS, RAW_IN, TICK_TOPICS, RerunConverter
from logs.rerun_design import OutputLimits, Predictor, design_predictor

if TYPE_CHECKING:
    from logs.reader import Run


def convert_records(
    records: Iterable[tuple[str, int, Mapping[str, Any]]],
    recording: rr.RecordingStream,
    *,
    limits: OutputLimits | None = None,
    predictor: Predictor | None = None,
    batch_records: int = 50_000,
) -> tuple[int, int]:
    """Convert ``(topic, mono_ns, payload)`` records, in recorded order.

    Returns ``(rows sent, records skipped as off their schema)``.
    ``batch_records`` records are taken between two sends (default 50 000:
    columns of a few MB each).
    """
    if batch_records < 1:
        raise LogError(f"batch_records must be at least 1, got {batch_records}")
    converter = RerunConverter(limits=limits, predictor=predictor)
    converter.begin(recording)
    rows = skipped = 0
    for count, (topic, mono_ns, payload) in enumerate(records, start=1):
        try:
            converter.add(topic, mono_ns, payload)
        except (KeyError, TypeError, ValueError, AttributeError):
            skipped += 1
        if count % batch_records == 0:
            rows += converter.send(recording)
    rows += converter.finish(recording)
    converter.send_layout(recording)
    return rows, skipped + converter.unplaceable



@dataclass(frozen=True)
class Conversion:
    """What :func:`convert_run` drew: rows sent, records skipped as off their
    schema, whether limits were drawn, where the prediction came from."""

    rows: int
    skipped: int
    limits: bool
    prediction: str



def convert_run(
    run: Run,
    recording: rr.RecordingStream,
    *,
    predict: bool = True,
    batch_records: int = 50_000,
) -> Conversion:
    """Convert a run log opened with ``logs.reader.open_run`` to ``recording``.

    Messages are read in log-time order; their MCAP log time is mapped back
    to the bridge's monotonic clock with the run's clock metadata
    (``Run.run_clock``). The controller file attached to the run gives the
    actuator limits and, with ``predict``, the design prediction
    (:func:`design_predictor`); a run without a usable one (missing, or
    refused by ``design.controller_file``) is drawn without them, and
    :attr:`Conversion.prediction` says why.
    """
    limits, predictor, note = None, None, f"none: the run has no {channels.ATTACHMENT_CONTROLLER} attachment"
    attachment = run.attachments.get(channels.ATTACHMENT_CONTROLLER)
    if attachment is not None:
        from design.controller_file import parse_controller_document
        from design.errors import DesignError

        try:
            controller = parse_controller_document(
                attachment.data.decode("utf-8"), source=f"{run.path}:{channels.ATTACHMENT_CONTROLLER}"
            )
        except (DesignError, UnicodeDecodeError) as exc:
            note = f"none: the attached controller file is not usable ({exc})"
        else:
            limits = OutputLimits.from_controller(controller.document)
            if predict:
                predictor = design_predictor(controller)
                note = f"design.prediction of controller {controller.sha256[:12]} at {controller.rate_hz:g} Hz"
            else:
                note = "none: not asked for"
    topics = [t for t in run.topics if t in TICK_TOPICS or t in MONO_TOPICS or (t == RAW_IN and limits is not None)]
    rows, skipped = convert_records(
        _run_records(run, topics), recording, limits=limits, predictor=predictor, batch_records=batch_records
    )
    return Conversion(rows=rows, skipped=skipped, limits=limits is not None, prediction=note)



def _run_records(run: Run, topics: list[str]) -> Iterable[tuple[str, int, Mapping[str, Any]]]:
    """``(topic, mono_ns, payload)`` of a run's messages in log-time order.

    ``mono_ns = log_time - wall_ns0 + mono_ns0`` (``logs/recorder.py``). A run
    without its clock metadata takes the offset from its first tick record
    (stamped at its ``tick_mono_ns`` or just after) and skips the records
    logged before that one.
    """
    clock = run.run_clock
    offset: int | None = None if clock is None else clock[0] - clock[1]
    for message in run.iter_messages(topics):
        payload = message.payload
        if offset is None:
            if message.topic not in TICK_TOPICS or not isinstance(payload, Mapping) or "tick_mono_ns" not in payload:
                continue
            offset = message.log_time_ns - int(payload["tick_mono_ns"])
        yield message.topic, message.log_time_ns - offset, payload
