"""The control law the bridge runs: :class:`design.law.ControlLaw`, with the loop's error type.

The law is pure math and lives in ``design/`` so that the prediction runs the
same code (:mod:`design.prediction`); here its refusals become
:class:`autopilot.errors.ConfigError`, refused before flight like any other
bad option.
"""

from __future__ import annotations

from typing import Any

from autopilot.errors import ConfigError
from design.errors import DesignError
from design.law import ControlLaw as _Law
from design.law import LawStep

__all__ = ["ControlLaw", "LawStep"]


class ControlLaw(_Law):
    """:class:`design.law.ControlLaw`; a setting it refuses raises :class:`ConfigError`."""

    __slots__ = ()

    def __init__(self, **settings: Any) -> None:
        try:
            super().__init__(**settings)
        except DesignError as exc:
            raise ConfigError(str(exc)) from exc
