"""Errors raised by the design package, and the one error shape of every file a user writes.

Hierarchy::

    ValueError
    ├── FileError                 a file (aircraft, controller, scenario, config, ...) is
    │                             refused: names the file, the key path, the value seen
    │                             and what is allowed (:mod:`design.files`)
    └── DesignError               anything the design refuses
        ├── AircraftFileError     the aircraft/design TOML is malformed or invalid (also a FileError)
        └── ControllerFileError   a controller file is malformed, of another
                                  format version, or fails its content hash (also a FileError)

Other packages subclass :class:`FileError` for their own files
(``autopilot.errors.ConfigFileError``, ``hil.errors.SimFileError``), so a
caller catching the package's base error still catches them, and a caller
wanting the structured fields catches :class:`FileError`. ``FileError`` comes
first among such a subclass's bases: its ``__init__`` must be found before
that of a built-in such as ``RuntimeError``.

Messages say what was wrong, the value seen, and what is allowed.
"""

from __future__ import annotations

from typing import Any

#: The longest repr of a value a message shows (the value itself is kept whole on the error).
VALUE_REPR_MAX = 120


class _Missing:
    """The value of a key that is not in the file."""

    def __repr__(self) -> str:
        return "MISSING"


#: ``FileError.value`` of a required key that is absent.
MISSING: Any = _Missing()


class FileError(ValueError):
    """A file the user wrote is refused.

    Attributes
    ----------
    file:
        The file (its path, or a name such as ``"<config>"`` for text not read from disk).
    key:
        The key path inside the file, TOML style: ``simulator.actuators.elevator_time_constant_s``,
        ``inputs[0].rate_limit_per_s`` (``""``: the file as a whole, e.g. it cannot be read).
    value:
        The value found there, as parsed (:data:`MISSING` when the key is absent).
    allowed:
        What is allowed there, in words (``"a finite number > 0"``, ``"'step' or 'ramp'"``, the known keys).
    problem:
        What is wrong, when more than "got <value>" says it (``"unknown key"``, ``"missing"``, ...).
    suggestion:
        For an unknown key, the nearest known key, else ``None``.

    The message is ``file: key: problem; allowed: ...; did you mean '...'?``.
    """

    def __init__(
        self,
        file: str,
        key: str,
        value: Any = MISSING,
        allowed: str = "",
        *,
        problem: str | None = None,
        suggestion: str | None = None,
    ) -> None:
        self.file = str(file)
        self.key = key
        self.value = value
        self.allowed = allowed
        self.problem = problem if problem is not None else _default_problem(value)
        self.suggestion = suggestion
        super().__init__(self._message())

    def _message(self) -> str:
        where = f"{self.file}: {self.key}" if self.key else self.file
        text = f"{where}: {self.problem}"
        if self.allowed:
            text += f"; allowed: {self.allowed}"
        if self.suggestion is not None:
            text += f"; did you mean {self.suggestion!r}?"
        return text

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (type(self), self.file, self.key, self.value, self.allowed, self.problem, self.suggestion))


def _rebuild(cls: type[FileError], file: str, key: str, value: Any, allowed: str, problem: str,
             suggestion: str | None) -> FileError:
    return cls(file, key, value, allowed, problem=problem, suggestion=suggestion)


def short_repr(value: Any) -> str:
    """``repr(value)``, cut to :data:`VALUE_REPR_MAX` characters."""
    text = repr(value)
    return text if len(text) <= VALUE_REPR_MAX else text[: VALUE_REPR_MAX - 3] + "..."


def _default_problem(value: Any) -> str:
    return "missing" if value is MISSING else f"got {short_repr(value)}"


class DesignError(ValueError):
    """A design input or step that cannot be carried out."""


class AircraftFileError(DesignError, FileError):
    """The aircraft/design file is malformed or violates a rule."""


class ControllerFileError(DesignError, FileError):
    """A controller file cannot be used."""
