"""MAVLink 2 framing on a datagram socket, with every rejected input counted by kind.

The messages are pymavlink's (``pymavlink.dialects.v20.common``), packed and
decoded by :mod:`hil.mavlink.codec` (pymavlink's layouts, compiled; MAVLink 1 frames
by pymavlink itself); this module does the framing so that each way a
datagram can be wrong is told apart and counted instead of raised:

=============== ====================================================================
kind            meaning
=============== ====================================================================
``garbage``     bytes outside any frame (no MAVLink start marker)
``truncated``   a frame that ends before its declared length (UDP: the datagram ends)
``bad_crc``     checksum mismatch (the parser then resynchronises one byte later)
``unknown_id``  a message id the dialect does not define
``bad_frame``   a well-formed frame pymavlink cannot decode (bad incompat flags, ...)
=============== ====================================================================

With a signing key (:mod:`hil.mavlink.signing`) each frame whose checksum is right is
also checked for its signature and counted as ``unsigned``,
``bad_signature`` or ``replayed`` when refused; the encoder signs what it packs.

Counting of semantic rejections (``wrong_sysid``, ``non_finite``,
``pwm_out_of_range``, ``flood``) belongs to the receiver of the messages; the
names of every kind are in :data:`REJECT_KINDS`.
"""

from __future__ import annotations

import struct
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink import codec
from hil.mavlink.constants import CRC_LEN, HEADER_LEN_V1, HEADER_LEN_V2, IFLAG_SIGNED, MAGIC_V1, MAGIC_V2, SIGNATURE_LEN
from hil.mavlink.signing import SIGNING_REJECT_KINDS, FrameSigner, SignatureChecker

#: Every kind of rejected input the simulator counts, in report order.
REJECT_KINDS = (
    "garbage",
    "truncated",
    "bad_crc",
    "unknown_id",
    "bad_frame",
    "wrong_sysid",
    "non_finite",
    "pwm_out_of_range",
    "flood",
    *SIGNING_REJECT_KINDS,
)



class FrameParser:
    """Splits one datagram into decoded messages, counting what it rejects."""

    __slots__ = ("_checker", "_mav", "rejected")

    def __init__(self, rejected: Counter[str], checker: SignatureChecker | None = None) -> None:
        self._mav = mavlink.MAVLink(None)
        self.rejected = rejected
        self._checker = checker

    def parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Every valid message in ``data`` (one UDP datagram), in order."""
        out = []
        i, n = 0, len(data)
        mavlink_map = mavlink.mavlink_map
        while i < n:
            magic = data[i]
            if magic == MAGIC_V2:
                header_len = HEADER_LEN_V2
            elif magic == MAGIC_V1:
                header_len = HEADER_LEN_V1
            else:
                self.rejected["garbage"] += 1
                i = _next_magic(data, i + 1)
                continue
            if n - i < 3:
                self.rejected["truncated"] += 1
                break
            payload_len = data[i + 1]
            signed = magic == MAGIC_V2 and data[i + 2] & IFLAG_SIGNED
            total = header_len + payload_len + CRC_LEN + (SIGNATURE_LEN if signed else 0)
            if n - i < total:
                self.rejected["truncated"] += 1
                break
            if magic == MAGIC_V2:
                msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            else:
                msg_id = data[i + 5]
            msg_type = mavlink_map.get(msg_id)
            if msg_type is None:
                self.rejected["unknown_id"] += 1
                i += total
                continue
            body_end = i + header_len + payload_len
            if not codec.checksum_ok(data, i, body_end, msg_type.crc_extra):
                self.rejected["bad_crc"] += 1
                i = _next_magic(data, i + 1)
                continue
            if self._checker is not None:
                reason = self._checker.check(data[i:i + total])
                if reason is not None:
                    self.rejected[reason] += 1
                    i += total
                    continue
            try:
                if magic == MAGIC_V2:
                    out.append(codec.decode_frame(data[i:i + total]))
                else:
                    out.append(self._mav.decode(bytearray(data[i:i + total])))
            except (mavlink.MAVError, struct.error, TypeError, ValueError):
                self.rejected["bad_frame"] += 1
            i += total
        return out


def _next_magic(data: bytes, start: int) -> int:
    """Index of the next start marker at or after ``start`` (``len(data)`` if none)."""
    v2 = data.find(MAGIC_V2, start)
    v1 = data.find(MAGIC_V1, start)
    candidates = [p for p in (v1, v2) if p >= 0]
    return min(candidates) if candidates else len(data)


class Encoder:
    """Packs messages as one MAVLink 2 system/component, sequence numbers in order."""

    __slots__ = ("_mav", "_signer")

    def __init__(self, *, system_id: int, component_id: int, signer: FrameSigner | None = None) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._signer = signer

    @property
    def mav(self) -> mavlink.MAVLink:
        """The pymavlink codec object (for its ``*_encode`` constructors)."""
        return self._mav

    def pack(self, message: mavlink.MAVLink_message) -> bytes:
        """Wire bytes of ``message`` (what ``message.pack(self.mav)`` gives); advances the sequence number."""
        mav = self._mav
        data = codec.pack(message, seq=mav.seq, system_id=mav.srcSystem, component_id=mav.srcComponent)
        mav.seq = (mav.seq + 1) % 256
        return data if self._signer is None else self._signer.sign(data)
