"""Read an .rrd back with rerun's own reader into plain numpy, per entity and component."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa

TIMELINE = "flight_time"


def rrd_columns(path: Path) -> dict[str, dict[str, tuple[np.ndarray, list]]]:
    """``entity -> component -> (flight_time_s sorted, values)`` of the time-varying data.

    Each row's value is the row's list of component values (a one-element
    list for a scalar); rows are sorted by time, ties by value.
    """
    from rerun.chunk import RrdReader

    rows: dict[str, dict[str, list[tuple[float, object]]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).store().stream():
        if chunk.is_static or TIMELINE not in chunk.timeline_names:
            continue
        record_batch = chunk.to_record_batch()
        times_ns = record_batch.column(TIMELINE).cast(pa.int64()).to_numpy()
        times = (times_ns * 1e-9).tolist()
        entity = chunk.entity_path.lstrip("/")
        for name in record_batch.schema.names:
            if name in (TIMELINE, "rerun.controls.RowId"):
                continue
            rows[entity][name].extend(zip(times, record_batch.column(name).to_pylist()))
    out: dict[str, dict[str, tuple[np.ndarray, list]]] = {}
    for entity, components in rows.items():
        out[entity] = {}
        for name, pairs in components.items():
            pairs.sort(key=lambda p: (p[0], repr(p[1])))
            out[entity][name] = (np.array([p[0] for p in pairs]), [p[1] for p in pairs])
    return out


def scalars(columns: dict, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """``(flight_time_s, value)`` of a scalar series."""
    times, values = columns[entity]["Scalars:scalars"]
    return times, np.array([v[0] for v in values], dtype=float)


def static_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path.lstrip("/") for c in RrdReader(path).store().stream() if c.is_static}


def blueprint_views(path: Path) -> dict[str, str]:
    """``space origin -> view class`` of the views in the file's (one) blueprint."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    views: dict[str, str] = {}
    for chunk in reader.store(store=blueprint).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "ViewBlueprint:space_origin" in names and "ViewBlueprint:class_identifier" in names:
            for origin, kind in zip(
                batch.column("ViewBlueprint:space_origin").to_pylist(),
                batch.column("ViewBlueprint:class_identifier").to_pylist(),
            ):
                views[origin[0].lstrip("/")] = kind[0]
    return views


def blueprint_properties(path: Path) -> dict[str, dict[str, list]]:
    """``entity -> component -> value`` of the file's (one) blueprint; views under ``view/<origin>``.

    A view's properties (``view/<id>/TimeAxis`` ...) are filed under its
    space origin: ``view/<origin>/TimeAxis`` etc.
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    raw: dict[str, dict[str, list]] = defaultdict(dict)
    for chunk in reader.store(store=blueprint).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(":view_range"):
                raw[chunk.entity_path.strip("/")][name] = _time_range(batch.column(name))
            elif name not in ("blueprint", "log_time", "rerun.controls.RowId"):
                raw[chunk.entity_path.strip("/")][name] = batch.column(name).to_pylist()[-1]
    origins = {
        entity.split("/")[1]: components["ViewBlueprint:space_origin"][0].lstrip("/")
        for entity, components in raw.items()
        if "ViewBlueprint:space_origin" in components
    }
    out: dict[str, dict[str, list]] = {}
    for entity, components in raw.items():
        parts = entity.split("/")
        if parts[0] == "view" and len(parts) > 1 and parts[1] in origins:
            entity = "/".join(["view", origins[parts[1]], *parts[2:]])
        out[entity] = components
    return out


def _time_range(column: pa.Array) -> dict[str, tuple[str, float]]:
    """The last row's time range as ``{"start": (kind, seconds), "end": (kind, seconds)}``.

    ``kind`` is the boundary's union member (``CursorRelative``, ``Absolute``,
    ``Infinite``), which ``to_pylist`` would drop.
    """
    ranges = column.chunk(0) if isinstance(column, pa.ChunkedArray) else column
    struct = ranges.flatten()
    out = {}
    for side in ("start", "end"):
        union = struct.field(side)
        i = len(union) - 1
        code = union.type_codes[i].as_py()
        kind = union.type.field(union.type.type_codes.index(code)).name
        value = union[i].as_py()
        out[side] = (kind, None if value is None else value * 1e-9)
    return out


def static_components(path: Path, entity: str) -> dict[str, list]:
    """The static components logged at ``entity`` (e.g. a series' names, colours, widths)."""
    from rerun.chunk import RrdReader

    found: dict[str, list] = {}
    for chunk in RrdReader(path).store().stream():
        if chunk.is_static and chunk.entity_path.lstrip("/") == entity:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name != "rerun.controls.RowId":
                    found[name] = batch.column(name).to_pylist()[-1]
    return found
