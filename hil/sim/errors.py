"""Errors raised by the simulated vehicle.

Hierarchy::

    RuntimeError
    └── SimError            the simulator cannot start or run as configured
        └── SimFileError    the aircraft file's [simulator] table is refused: also a
                            design.errors.FileError (file, key path, value, allowed)

A signing key the simulator is given that cannot be used raises
:class:`hil.mavlink.errors.SigningKeyError`, the wire's own error.
"""


from design.errors import FileError


class SimError(RuntimeError):
    """The simulator cannot start or run as configured."""


class SimFileError(FileError, SimError):
    """The aircraft file's ``[simulator]`` table is refused (:mod:`design.files`)."""
