"""The MAVLink frame layout's numbers, written once for the codec, the framing and signing.

A MAVLink 2 frame: ``MAGIC_V2``, a ``HEADER_LEN_V2``-byte header (length,
incompatibility and compatibility flags, sequence, system, component, 24-bit
message id), the payload, a ``CRC_LEN``-byte checksum and, when the header's
incompatibility flags carry ``IFLAG_SIGNED``, a ``SIGNATURE_LEN``-byte
signature. A MAVLink 1 frame starts with ``MAGIC_V1`` and has a
``HEADER_LEN_V1``-byte header.
"""

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
