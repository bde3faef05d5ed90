"""Errors raised by the MAVLink wire (:mod:`hil.mavlink`).

Hierarchy::

    RuntimeError
    └── MavlinkError            the wire cannot be set up as configured
        ├── SigningKeyError     a MAVLink signing key file or passphrase is unusable
        └── PymavlinkMismatch   the installed pymavlink is not the one the codec was checked against
"""


class MavlinkError(RuntimeError):
    """The MAVLink wire cannot be set up as configured."""


class SigningKeyError(MavlinkError):
    """A MAVLink signing key file or passphrase is unusable (:mod:`hil.mavlink.signing`)."""


class PymavlinkMismatch(MavlinkError):
    """The installed pymavlink defines or builds a message otherwise than the codec was checked against.

    Raised when :mod:`hil.mavlink.codec` is imported (:func:`hil.mavlink.codec.check_against_pymavlink`).
    """
