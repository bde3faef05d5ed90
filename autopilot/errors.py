"""Errors raised by the autopilot loop and its configuration.

Hierarchy::

    RuntimeError
    └── AutopilotError       the bridge cannot start or continue
        ├── ConfigError      a config, scenario or option is invalid (refused before flight)
        │   └── ConfigFileError   ... in a file the user wrote: also a design.errors.FileError
        │                         (ValueError) naming file, key path, value and what is allowed
        └── LinkError        the MAVLink link cannot be opened or the vehicle does not answer
"""

from design.errors import FileError


class AutopilotError(RuntimeError):
    """The bridge cannot start or continue."""


class ConfigError(AutopilotError):
    """A configuration, scenario or command-line option is invalid."""


class ConfigFileError(FileError, ConfigError):
    """A scenario or config file is refused (:mod:`design.files`: file, key, value, allowed)."""


class LinkError(AutopilotError):
    """The MAVLink link cannot be opened, or the vehicle does not answer."""
