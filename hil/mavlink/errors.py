"""Errors raised by the MAVLink wire (:mod:`hil.mavlink`).

Hierarchy::

    RuntimeError
    └── MavlinkError        the wire cannot be set up as configured
        └── SigningKeyError a MAVLink signing key file or passphrase is unusable
"""


class MavlinkError(RuntimeError):
    """The MAVLink wire cannot be set up as configured."""


class SigningKeyError(MavlinkError):
    """A MAVLink signing key file or passphrase is unusable (:mod:`hil.mavlink.signing`)."""
