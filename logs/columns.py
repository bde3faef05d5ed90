"""One channel's messages as numpy columns: decoded batch by batch, joined once, in time order.

:class:`TopicColumns` owns the array types of ``Run.arrays`` (the module
docstring of ``logs/reader.py`` lists them): numbers as float64 with ``NaN``
for ``null``, integers int64, booleans bool, strings and uneven lists object
arrays, equal-length number lists 2-D float64, nested objects flattened as
``<field>_<subfield>``, raw channels a ``data`` column of ``bytes``; plus
:data:`TIME_KEYS`. Parallel decoding hands a builder's partial columns
between processes (:meth:`TopicColumns.take`, :meth:`TopicColumns.merge`).
"""

from __future__ import annotations

import operator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from logs.errors import LogFormatError

if TYPE_CHECKING:
    from logs.reader import ChannelInfo

#: Keys added to every ``arrays()`` result beside the schema's fields.
TIME_KEYS = ("log_time_ns", "time_s")


class TopicColumns:
    """Builds one topic's numpy columns batch by batch (bounded temporaries, one concatenation at the end).

    JSON messages are decoded with msgspec into a struct of only the wanted
    fields (others are skipped, about three times faster than decoding dicts
    and picking fields). Messages are gathered over chunks into batches of
    about ``batch_bytes`` of JSON, each decoded in one call and turned into
    numpy arrays at once, so the per-call costs are paid per batch, not per
    chunk.
    """

    def __init__(
        self,
        info: ChannelInfo,
        wanted: list[str] | None,
        *,
        path: Path,
        first: bytes | None,
        batch_bytes: int = 4 << 20,
    ) -> None:
        import msgspec

        self.topic, self.path, self.raw = info.topic, path, info.schema is None
        self.times: list[np.ndarray] = []
        self.parts: dict[str, list[np.ndarray]] = {}
        self.batch: list[bytes] = []
        self.batch_bytes, self.pending_bytes = batch_bytes, 0
        if self.raw:
            return
        properties: dict[str, Any] = dict(info.schema.get("properties", {}))
        if not properties and first is not None:
            properties = {key: {} for key in decode_objects([first], topic=info.topic, path=path)[0]}
        if wanted is not None:
            properties = {name: properties.get(name, {}) for name in wanted}
        self.names = [name for name in properties if name not in TIME_KEYS]
        self.properties = properties
        row = msgspec.defstruct(
            "Row",
            [(f"f{i}", object, None) for i in range(len(self.names))],
            rename={f"f{i}": n for i, n in enumerate(self.names)},
            gc=False,  # rows are not tracked by the cyclic GC: no collections while decoding a million
        )
        self.decoder = msgspec.json.Decoder(list[row])
        self.getters = [operator.attrgetter(f"f{i}") for i in range(len(self.names))]

    def _columns_of(self, values: list[Any], name: str) -> dict[str, list[Any]]:
        prop = self.properties[name]
        if prop.get("type") == "object" and "properties" in prop:
            return {
                f"{name}_{sub}": [v.get(sub) if isinstance(v, dict) else None for v in values]
                for sub in prop["properties"]
            }
        return {name: values}

    def _prop(self, column: str) -> dict[str, Any]:
        if column in self.properties:
            return self.properties[column]
        name, sub = next((n, column[len(n) + 1 :]) for n in self.names if column.startswith(f"{n}_"))
        return self.properties[name]["properties"][sub]

    def add(self, log_times: np.ndarray, datas: list[bytes]) -> None:
        if not datas:
            return
        self.times.append(log_times)
        if self.raw:
            data = np.empty(len(datas), dtype=object)
            data[:] = datas
            self.parts.setdefault("data", []).append(data)
            return
        piece = b",".join(datas)
        self.batch.append(piece)
        self.pending_bytes += len(piece)
        if self.pending_bytes >= self.batch_bytes:
            self._decode_batch()

    def _decode_batch(self) -> None:
        import msgspec

        if not self.batch:
            return
        text = b"[" + b",".join(self.batch) + b"]"
        self.batch, self.pending_bytes = [], 0
        try:
            rows = self.decoder.decode(text)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise LogFormatError(
                f"channel {self.topic!r} of {self.path} holds a message that is not a JSON object: {exc}"
            ) from exc
        del text
        for name, getter in zip(self.names, self.getters):
            for column, values in self._columns_of(list(map(getter, rows)), name).items():
                try:
                    array = _column(values, self._prop(column))
                except (TypeError, ValueError) as exc:
                    raise LogFormatError(
                        f"field {column!r} of channel {self.topic!r} in {self.path} holds a value of another type "
                        f"than its schema's {self._prop(column).get('type')!r}: {exc}"
                    ) from exc
                self.parts.setdefault(column, []).append(array)

    def take(self) -> tuple[list[np.ndarray], dict[str, list[np.ndarray]]]:
        """What was gathered so far, ``(times, parts)``, handed over (see ``merge``) and cleared here."""
        self._decode_batch()
        state = (self.times, self.parts)
        self.times, self.parts = [], {}
        return state

    def merge(self, state: tuple[list[np.ndarray], dict[str, list[np.ndarray]]]) -> None:
        """Append a ``take`` of later chunks."""
        times, parts = state
        self.times.extend(times)
        for column, arrays in parts.items():
            self.parts.setdefault(column, []).extend(arrays)

    def finish(self, wall_ns0: int) -> dict[str, np.ndarray]:
        self._decode_batch()
        times = np.concatenate(self.times).astype(np.int64) if self.times else np.zeros(0, dtype=np.int64)
        in_order = bool(np.all(times[1:] >= times[:-1]))  # then the stable sort below is the identity
        order = None if in_order else np.argsort(times, kind="stable")
        out: dict[str, np.ndarray] = {"log_time_ns": times if in_order else times[order]}
        out["time_s"] = (out["log_time_ns"] - wall_ns0) / 1e9
        if self.raw:
            columns = ["data"]
        else:
            columns = [c for name in self.names for c in self._columns_of([], name)]
        for column in columns:
            parts = self.parts.get(column)
            if not parts:
                array = np.empty(0, dtype=object) if self.raw else _column([], self._prop(column))
            else:
                array = _concatenate(parts)
            out[column] = array if in_order else array[order]
        return out


def _concatenate(parts: list[np.ndarray]) -> np.ndarray:
    """Chunks' arrays of one field as one; rows of unequal width become an object array of lists."""
    if all(p.ndim == 1 and p.dtype != object for p in parts) or all(p.dtype == object for p in parts):
        return np.concatenate(parts)
    widths = {p.shape[1] for p in parts if p.ndim == 2 and len(p)}
    if all(p.ndim == 2 or len(p) == 0 for p in parts) and len(widths) <= 1:
        width = widths.pop() if widths else 0
        return np.concatenate([p.reshape(len(p), width) for p in parts])
    rows: list[Any] = []
    for p in parts:
        rows.extend(p.tolist())
    column = np.empty(len(rows), dtype=object)
    column[:] = rows
    return column


def decode_objects(datas: list[bytes], *, topic: str, path: Path) -> list[Any]:
    """``datas`` decoded as one JSON array (msgspec: ~3x the stdlib's speed)."""
    import msgspec

    if not datas:
        return []
    try:
        return msgspec.json.decode(b"[" + b",".join(datas) + b"]")
    except msgspec.DecodeError as exc:
        raise LogFormatError(f"channel {topic!r} of {path} holds a message that is not JSON: {exc}") from exc


def _column(values: list[Any], prop: dict[str, Any]) -> np.ndarray:
    kinds = prop.get("type")
    kinds = set(kinds) if isinstance(kinds, list) else {kinds}
    kinds.discard("null")
    if kinds == {"integer"}:
        if None not in values:
            return np.array(values, dtype=np.int64)
        return np.array(values, dtype=np.float64)
    if kinds == {"number"}:
        return np.array(values, dtype=np.float64)
    if kinds == {"boolean"}:
        return np.array(list(map(bool, values)), dtype=bool)
    if kinds == {"array"}:
        lengths = {len(v) for v in values if isinstance(v, list)}
        if len(lengths) == 1 and all(isinstance(v, list) for v in values):
            return np.array(values, dtype=np.float64).reshape(len(values), lengths.pop())
        if not values:
            return np.zeros((0, 0), dtype=np.float64)
    column = np.empty(len(values), dtype=object)
    column[:] = values
    return column
