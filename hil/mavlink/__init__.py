"""The MAVLink 2 wire, shared by both ends: the only part of :mod:`hil` that
:mod:`autopilot` may import (docs/architecture.md).

Modules::

    codec     packing and unpacking compiled from pymavlink's message definitions
    frames    framing on a datagram socket, every rejected input counted by kind
    signing   message signing: keys, signing outgoing frames, checking incoming ones
    errors    MavlinkError and SigningKeyError
"""
