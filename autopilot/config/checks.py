"""The checks every config group runs at construction, and the one error shape they raise.

``config KEY: got VALUE, allowed: WHAT`` (:class:`~autopilot.errors.ConfigError`),
``KEY`` being the key's path in the file (``timing.rate_hz``).
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Any, TypeVar

from autopilot.errors import ConfigError

_Enum = TypeVar("_Enum", bound=StrEnum)


def fail(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"config {key}: got {value!r}, allowed: {allowed}")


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


