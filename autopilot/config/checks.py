"""The checks every config group runs at construction, and the one error shape they raise.

A :class:`~autopilot.errors.ConfigFileError` (a ``ConfigError`` and a
:class:`design.errors.FileError`, the shape of every file a user writes):
``config: KEY: got VALUE; allowed: WHAT``, ``KEY`` being the key's path in the
file (``timing.rate_hz``). Read from a file, the file's name replaces
``config`` (:mod:`autopilot.config.toml_text`).
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Any, TypeVar

from autopilot.errors import ConfigFileError

_Enum = TypeVar("_Enum", bound=StrEnum)


#: The file name of a config built in code (a file's own name replaces it when one is read).
SOURCE = "config"


def fail(key: str, value: Any, allowed: str) -> ConfigFileError:
    return ConfigFileError(SOURCE, key, value, allowed)


def check_number(
    key: str, value: Any, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False
) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(key, value, "a finite number")
    if lo is not None and (value < lo or (open_lo and value == lo)):
        raise fail(key, value, f"{'>' if open_lo else '>='} {lo}" + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and value > hi:
        raise fail(key, value, f"<= {hi}" + (f" and >= {lo}" if lo is not None else ""))


def check_int(key: str, value: Any, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise fail(key, value, f"an integer from {lo} to {hi}")


def check_bools(group: Any, prefix: str, *names: str) -> None:
    for name in names:
        value = getattr(group, name)
        if not isinstance(value, bool):
            raise fail(f"{prefix}.{name}", value, "true or false")


def check_optional_str(key: str, value: Any) -> None:
    if value is not None and (not isinstance(value, str) or not value):
        raise fail(key, value, "a non-empty string")


def set_enum(group: Any, prefix: str, name: str, cls: type[_Enum]) -> None:
    """Convert ``group.name`` to a member of ``cls`` in place, or refuse it naming the choices."""
    value = getattr(group, name)
    try:
        member = cls(value)
    except ValueError:
        raise fail(f"{prefix}.{name}", value, " or ".join(repr(m.value) for m in cls)) from None
    object.__setattr__(group, name, member)


def check_table(key: str, value: Any, cls: type) -> None:
    if not isinstance(value, cls):
        raise fail(key, value, f"a [{key}] table")


