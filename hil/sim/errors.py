"""Errors raised by the simulated vehicle.

Hierarchy::

    RuntimeError
    └── SimError            the simulator cannot start or run as configured

A signing key the simulator is given that cannot be used raises
:class:`hil.mavlink.errors.SigningKeyError`, the wire's own error.
"""


class SimError(RuntimeError):
    """The simulator cannot start or run as configured."""
