"""Reading the files a user writes: one mechanism, one error shape.

Every file kind (aircraft file, controller file, scenario, fly config, the
aircraft file's ``[simulator]`` table) is read the same way:

1. the text is parsed (:func:`parse_toml`, :func:`parse_json`);
2. the parsed data is converted by msgspec into a tree of :class:`Table`
   structs (:func:`decode`): every key must be a field (unknown keys are
   refused, with the nearest known key suggested), every value of the field's
   type and within its bounds (:data:`Finite`, :func:`number`, ...);
3. rules tying several keys together (``min < max``, a matrix's shape, a
   polynomial that must be Hurwitz) are checked by the file's reader after
   decoding, raising the same error.

Whatever is refused raises a :class:`~design.errors.FileError` (or the
subclass the caller passes as ``error``) naming the file, the key path
(``simulator.actuators.elevator_time_constant_s``, ``inputs[0].min``), the
value seen and what is allowed there, in words derived from the struct's
types. :func:`read_toml` does all of it for a file on disk.

A struct's field may say what is allowed in words of its own with
:func:`allowed` (for example "seconds in 0..0.1, 0 = off").

A file whose keys override values set elsewhere (a config file over the
defaults, the command line over the file) declares its fields
``T | msgspec.UnsetType = msgspec.UNSET``; :func:`given` then lists the keys
the file set.
"""

from __future__ import annotations

import difflib
import json
import re
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import msgspec.inspect as mi

from design.errors import MISSING, FileError, short_repr

T = TypeVar("T")

_BIG = sys.float_info.max
#: A finite float (``inf`` and ``nan`` are refused; an integer is taken as a float).
Finite = Annotated[float, msgspec.Meta(ge=-_BIG, le=_BIG)]
#: A finite float > 0.
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=_BIG)]
#: A finite float >= 0.
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=_BIG)]
#: A string with at least one character.
NonEmpty = Annotated[str, msgspec.Meta(min_length=1)]


class Table(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Base of every table of a user's file: unknown keys are refused.

    Required fields come before optional ones, or the subclass says ``kw_only=True``
    (msgspec's rule; ``kw_only`` is not inherited).
    """


def number(*, ge: float | None = None, gt: float | None = None, le: float | None = None,
           lt: float | None = None) -> Any:
    """A finite float type with the given bounds (``ge`` / ``gt`` low, ``le`` / ``lt`` high)."""
    low = {"gt": gt} if gt is not None else {"ge": -_BIG if ge is None else ge}
    high = {"lt": lt} if lt is not None else {"le": _BIG if le is None else le}
    return Annotated[float, msgspec.Meta(**low, **high)]


def integer(lo: int, hi: int) -> Any:
    """An integer type from ``lo`` to ``hi`` inclusive."""
    return Annotated[int, msgspec.Meta(ge=lo, le=hi)]


def allowed(type_: Any, text: str) -> Any:
    """``type_``, with ``text`` as what an error says is allowed there."""
    return Annotated[type_, msgspec.Meta(extra={"allowed": text})]


def read_text(path: str | Path, *, error: type[FileError] = FileError, kind: str = "file") -> str:
    """The UTF-8 text of ``path``; an unreadable file raises ``error`` naming it."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error(str(path), "", problem=f"cannot read {kind}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise error(str(path), "", problem=f"cannot read {kind}: not UTF-8 text ({exc.reason})") from exc


def parse_toml(text: str, *, source: str, error: type[FileError] = FileError) -> dict[str, Any]:
    """The TOML ``text`` as a dict; a syntax error raises ``error`` naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(source, "", problem=f"not valid TOML: {exc}") from exc


def parse_json(text: str, *, source: str, error: type[FileError] = FileError) -> Any:
    """The JSON ``text`` decoded; a syntax error raises ``error`` naming ``source``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(source, "", problem=f"not valid JSON: {exc}") from exc


def read_toml(path: str | Path, type_: type[T], *, error: type[FileError] = FileError, kind: str = "file") -> T:
    """Read the TOML file at ``path`` and decode it into ``type_`` (:func:`decode`)."""
    source = str(path)
    data = parse_toml(read_text(path, error=error, kind=kind), source=source, error=error)
    return decode(data, type_, source=source, error=error)


def decode(data: Any, type_: type[T] | Any, *, source: str, at: str = "", error: type[FileError] = FileError) -> T:
    """Convert parsed ``data`` into ``type_``; anything that does not fit raises ``error``.

    ``source`` names the file; ``at`` is the key path of ``data`` inside it
    (``"simulator"`` when decoding the aircraft file's ``[simulator]`` table),
    prefixed to every key path an error names.
    """
    try:
        return msgspec.convert(data, type_, strict=True)
    except msgspec.ValidationError as exc:
        raise _translate(str(exc), data, type_, source=source, at=at, error=error) from None


def given(table: msgspec.Struct) -> dict[str, Any]:
    """The fields of a decoded ``table`` that are not ``msgspec.UNSET``; nested tables as dicts of theirs."""
    out = {}
    for f in msgspec.structs.fields(table):
        value = getattr(table, f.name)
        if value is not msgspec.UNSET:
            out[f.name] = given(value) if isinstance(value, msgspec.Struct) else value
    return out


def join(at: str, key: str | int) -> str:
    """The key path ``key`` (a name or a list index) below ``at``."""
    if isinstance(key, int):
        return f"{at}[{key}]"
    if not re.fullmatch(r"[A-Za-z0-9_-]+", key):
        key = json.dumps(key)
    return f"{at}.{key}" if at else key


def known_keys(type_: Any) -> list[str]:
    """The keys a struct type takes (its tag first, if tagged), in declaration order."""
    return _struct_keys(mi.type_info(type_))


def unknown_key(source: str, key: str, value: Any, known: Sequence[str], *, error: type[FileError] = FileError,
                name: str | None = None) -> FileError:
    """The error of an unknown key ``key`` (last part ``name``), the nearest of ``known`` suggested."""
    last = key.rsplit(".", 1)[-1] if name is None else name
    close = difflib.get_close_matches(last, list(known), n=1, cutoff=0.6)
    return error(source, key, value, "one of the keys " + ", ".join(known) if known else "no keys here",
                 problem=f"unknown key (value {short_repr(value)})", suggestion=close[0] if close else None)


_MESSAGE = re.compile(r"^(?P<what>.*?)(?: - at `(?P<path>\$[^`]*)`)?$", re.DOTALL)
_SEGMENT = re.compile(r"\.([^.\[]+)|\[(\d+)\]|\[\.\.\.\]")


def _translate(message: str, data: Any, type_: Any, *, source: str, at: str, error: type[FileError]) -> FileError:
    match = _MESSAGE.match(message)
    assert match is not None  # the pattern matches any text
    what, path = match.group("what"), match.group("path") or "$"
    key, value, info = at, data, mi.type_info(type_)
    for seg in _SEGMENT.finditer(path[1:]):
        name, index = seg.group(1), seg.group(2)
        if index is not None:
            i = int(index)
            key, value, info = join(key, i), _item(value, i), _item_info(_pick(info, value), i)
        elif name is not None:
            key, value, info = join(key, name), _get(value, name), _field_info(info, name, value)
        else:
            info = _pick(info, value)
            dict_key = _failing_dict_key(value, info)
            key, value, info = join(key, dict_key), _get(value, dict_key), _value_info(info)
    unknown = re.match(r"Object contains unknown field `(.*)`$", what, re.DOTALL)
    if unknown:
        name = unknown.group(1)
        struct = _pick(info, value)
        return unknown_key(source, join(key, name), _get(value, name), _struct_keys(struct), error=error, name=name)
    missing = re.match(r"Object missing required field `(.*)`$", what, re.DOTALL)
    if missing:
        name = missing.group(1)
        field_info = _field_info(info, name, value)
        return error(source, join(key, name), MISSING, describe(field_info) if field_info else "")
    return error(source, key, value, describe(info) if info is not None else what)


def _get(value: Any, name: str) -> Any:
    return value.get(name, MISSING) if isinstance(value, dict) else MISSING


def _item(value: Any, index: int) -> Any:
    return value[index] if isinstance(value, (list, tuple)) and index < len(value) else MISSING


def _unwrap(info: Any) -> Any:
    while isinstance(info, mi.Metadata):
        info = info.type
    return info


def _pick(info: Any, value: Any) -> Any:
    """The member of a union the value was meant as (by struct tag, then by kind of value)."""
    info = _unwrap(info)
    if not isinstance(info, mi.UnionType):
        return info
    members = [_unwrap(t) for t in info.types if not isinstance(_unwrap(t), mi.NoneType)]
    if isinstance(value, dict):
        tables = [t for t in members if isinstance(t, (mi.StructType, mi.DictType))]
        tagged = [t for t in tables if isinstance(t, mi.StructType) and t.tag_field and value.get(t.tag_field) == t.tag]
        return (tagged or tables or [info])[0]
    if isinstance(value, list):
        arrays = [t for t in members if isinstance(t, (mi.ListType, mi.VarTupleType, mi.TupleType))]
        return (arrays or [info])[0]
    return info


def _struct_keys(info: Any) -> list[str]:
    if not isinstance(info, mi.StructType):
        return []
    return ([info.tag_field] if info.tag_field else []) + [f.encode_name for f in info.fields]


def _field_info(info: Any, name: str, value: Any) -> Any:
    """The type of key ``name`` of a table of type ``info`` holding ``value``."""
    info = _unwrap(info)
    if isinstance(info, mi.UnionType):
        tagged = [_unwrap(t) for t in info.types if isinstance(_unwrap(t), mi.StructType) and _unwrap(t).tag_field]
        if tagged and name == tagged[0].tag_field:
            return mi.LiteralType(values=tuple(t.tag for t in tagged))
        info = _pick(info, value)
    if isinstance(info, mi.StructType):
        if info.tag_field == name:
            return mi.LiteralType(values=(info.tag,))
        for f in info.fields:
            if f.encode_name == name:
                return f.type
    if isinstance(info, mi.DictType):
        return info.value_type
    return None


def _item_info(info: Any, index: int) -> Any:
    info = _unwrap(info)
    if isinstance(info, (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)):
        return info.item_type
    if isinstance(info, mi.TupleType) and index < len(info.item_types):
        return info.item_types[index]
    return None


def _value_info(info: Any) -> Any:
    info = _unwrap(info)
    return info.value_type if isinstance(info, mi.DictType) else None


def _failing_dict_key(value: Any, info: Any) -> str:
    """The key of the first entry of a dict that does not convert (msgspec says only ``[...]``)."""
    info = _unwrap(info)
    if isinstance(value, dict) and isinstance(info, mi.DictType):
        value_type = _python_type(info.value_type)
        for key, item in value.items():
            try:
                msgspec.convert(item, value_type, strict=True)
            except msgspec.ValidationError:
                return str(key)
    return "[...]"


def _python_type(info: Any) -> Any:
    info = _unwrap(info)
    if isinstance(info, mi.StructType):
        return info.cls
    if isinstance(info, mi.FloatType):
        return Annotated[float, msgspec.Meta(**_bounds(info))]
    if isinstance(info, mi.IntType):
        return Annotated[int, msgspec.Meta(**_bounds(info))]
    if isinstance(info, mi.DictType):
        return dict[str, _python_type(info.value_type)]  # type: ignore[misc]
    if isinstance(info, mi.ListType):
        return list[_python_type(info.item_type)]  # type: ignore[misc]
    return Any


def _bounds(info: Any) -> dict[str, float]:
    return {k: getattr(info, k) for k in ("gt", "ge", "lt", "le") if getattr(info, k) is not None}


def describe(info: Any) -> str:
    """What a msgspec type (from :func:`msgspec.inspect.type_info`) allows, in words."""
    if isinstance(info, mi.Metadata):
        if info.extra and "allowed" in info.extra:
            return str(info.extra["allowed"])
        return describe(info.type)
    if isinstance(info, mi.FloatType):
        return _describe_number("a finite number", info)
    if isinstance(info, mi.IntType):
        return _describe_number("an integer", info)
    if isinstance(info, mi.BoolType):
        return "true or false"
    if isinstance(info, mi.StrType):
        return "a non-empty string" if info.min_length else "a string"
    if isinstance(info, mi.LiteralType):
        return " or ".join(repr(v) for v in info.values)
    if isinstance(info, (mi.ListType, mi.VarTupleType)):
        return _describe_array(info)
    if isinstance(info, mi.DictType):
        return f"a table of {describe(info.value_type)}"
    if isinstance(info, mi.StructType):
        keys = [f.encode_name + (" (required)" if f.required else "") for f in info.fields]
        return "a table with keys " + ", ".join(keys) if keys else "an empty table"
    if isinstance(info, mi.UnionType):
        members = [describe(t) for t in info.types if not isinstance(_unwrap(t), mi.NoneType)]
        return " or ".join(members)
    return "any value"


def _describe_array(info: Any) -> str:
    lo, hi = info.min_length, info.max_length
    if lo is not None and lo == hi:
        size = f"an array of {lo}"
    elif lo == 1 and hi is None:
        size = "a non-empty array"
    elif lo is None and hi is None:
        size = "an array"
    else:
        size = f"an array of {lo or 0} to {hi}" if hi is not None else f"an array of at least {lo}"
    return f"{size}, each {describe(info.item_type)}"


def _describe_number(kind: str, info: Any) -> str:
    if info.ge is not None and info.le is not None and info.ge > -_BIG and info.le < _BIG:
        return f"{kind} from {_fmt(info.ge)} to {_fmt(info.le)}"
    bounds = []
    if info.gt is not None:
        bounds.append(f"> {_fmt(info.gt)}")
    elif info.ge is not None and info.ge > -_BIG:
        bounds.append(f">= {_fmt(info.ge)}")
    if info.lt is not None:
        bounds.append(f"< {_fmt(info.lt)}")
    elif info.le is not None and info.le < _BIG:
        bounds.append(f"<= {_fmt(info.le)}")
    return " ".join([kind, " and ".join(bounds)]) if bounds else kind


def _fmt(bound: float) -> str:
    return f"{bound:g}" if isinstance(bound, float) else str(bound)
