"""MAVLink 2 message signing: keys, signing outgoing frames, checking incoming ones.

One implementation for both ends: the simulator uses it directly and the
bridge (:mod:`autopilot.signing`) imports it, so the two cannot disagree on
the wire format.

The signed frame (MAVLink 2 signing specification)::

    header(10) payload(len) crc(2) link_id(1) timestamp(6) signature(6)

* ``incompat_flags`` bit 0 (``0x01``) is set; the CRC covers the header with
  that flag, so signing an unsigned frame recomputes the CRC (which needs the
  message's ``crc_extra`` from the pymavlink dialect).
* ``timestamp``: 48-bit little-endian count of 10 µs units since
  2015-01-01 00:00:00 UTC; it must grow on every frame of a stream.
* ``signature``: the first 6 bytes of
  ``SHA-256(secret_key || header || payload || crc || link_id || timestamp)``
  (the header includes the start marker ``0xFD``).

Checking (:class:`SignatureChecker`), in order, each failure a *reason*:

=================== ==========================================================
reason              meaning
=================== ==========================================================
``unsigned``        no signature (a MAVLink 1 frame, or the flag clear)
``bad_signature``   the 6 bytes do not match the key (wrong key, altered frame)
``replayed``        the timestamp does not grow on its stream
                    ``(system, component, link_id)``, or a stream never seen
                    starts more than :data:`NEW_STREAM_WINDOW_S` behind the
                    local timestamp (a recording from earlier)
=================== ==========================================================

A stream's timestamp is updated only after the signature matched, so a forged
frame cannot move it (pymavlink's own check records it before comparing the
signature). The local timestamp is the larger of the wall clock and the
highest timestamp accepted, as the specification asks.

Keys (:func:`read_key_file`, :func:`key_from_passphrase`): 32 raw bytes, or
64 hexadecimal digits, or a passphrase turned into the key by SHA-256 of its
UTF-8 bytes, as MAVProxy (``signing setup PASSPHRASE``) and Mission Planner do.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import stat
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink.constants import CRC_LEN, HEADER_LEN_V2, IFLAG_SIGNED, MAGIC_V1, MAGIC_V2, SIGNATURE_LEN
from hil.mavlink.errors import SigningKeyError

KEY_BYTES = 32
SIGNATURE_HASH_LEN = 6
#: 2015-01-01 00:00:00 UTC, the origin of signing timestamps, in Unix seconds.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
#: Signing timestamp units per second (one unit is 10 µs).
TIMESTAMP_UNITS_PER_S = 100_000
#: A stream never seen before is accepted only if it starts at most this far behind the local timestamp.
NEW_STREAM_WINDOW_S = 60.0
#: Every reason :class:`SignatureChecker` rejects a frame for, in report order.
SIGNING_REJECT_KINDS = ("unsigned", "bad_signature", "replayed")

_TIMESTAMP = struct.Struct("<Q")
_CRC = struct.Struct("<H")
_COMMAND_LONG_COMMAND_OFFSET = 28


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256 of its UTF-8 bytes (MAVProxy, Mission Planner)."""
    if not isinstance(passphrase, str) or not passphrase:
        raise SigningKeyError("signing passphrase: got an empty passphrase, allowed: at least one character")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def passphrase_in(data: bytes) -> str | None:
    """The passphrase a key file's bytes hold, or None when they hold the key itself.

    32 bytes are a raw key and 64 hexadecimal digits (surrounding white space
    removed) a written one; any other UTF-8 text is a passphrase. None too for
    bytes that are not UTF-8 text.
    """
    if len(data) == KEY_BYTES:
        return None
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        return None
    if len(text) == 2 * KEY_BYTES and all(c in "0123456789abcdefABCDEF" for c in text):
        return None
    return text


def parse_key_bytes(data: bytes, *, source: str = "signing key") -> bytes:
    """The key held by the bytes of a key file.

    Exactly 32 bytes are the raw key. Otherwise the text (UTF-8, surrounding
    whitespace removed) is 64 hexadecimal digits, or else a passphrase
    (:func:`key_from_passphrase`). A 32-character passphrase saved without a
    newline is therefore read as a raw key: write keys as hex to be sure.
    The all-zero key (MAVLink's "signing off") is refused.
    """
    if len(data) == KEY_BYTES:
        key = bytes(data)
    else:
        try:
            text = data.decode("utf-8").strip()
        except UnicodeDecodeError as exc:
            raise SigningKeyError(
                f"{source}: {len(data)} bytes that are not UTF-8 text; allowed: 32 raw bytes, "
                "64 hex digits or a passphrase"
            ) from exc
        if not text:
            raise SigningKeyError(f"{source}: empty; allowed: 32 raw bytes, 64 hex digits or a passphrase")
        passphrase = passphrase_in(data)
        key = bytes.fromhex(text) if passphrase is None else key_from_passphrase(passphrase)
    if not any(key):
        raise SigningKeyError(f"{source}: the all-zero key means 'signing off' in MAVLink; allowed: any other key")
    return key


def read_key_file(path: str | Path) -> bytes:
    """Read a key file (:func:`parse_key_bytes`); :class:`SigningKeyError` if it cannot be read."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key file {str(path)!r}: {exc.strerror}") from exc
    return parse_key_bytes(data, source=f"signing key file {str(path)!r}")


def key_file_warning(path: str | Path) -> str | None:
    """A warning when the key file can be read by its group or others (``None`` when private)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        return (
            f"signing key file {str(path)!r} is readable by group/others (mode {stat.S_IMODE(mode):o}); "
            f"chmod 600 it"
        )
    return None


def timestamp_now(wall_clock_s: float) -> int:
    """Signing timestamp (10 µs units since 2015-01-01 UTC) of a Unix time in seconds."""
    return max(0, int((wall_clock_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def frame_length(data: bytes | bytearray | memoryview, start: int = 0) -> int | None:
    """Total length of the frame starting at ``data[start]`` (``None`` if not a start marker or too short to tell)."""
    if len(data) - start < 3:
        return None
    magic = data[start]
    if magic == MAGIC_V2:
        signed = data[start + 2] & IFLAG_SIGNED
        return HEADER_LEN_V2 + data[start + 1] + CRC_LEN + (SIGNATURE_LEN if signed else 0)
    if magic == MAGIC_V1:
        return 6 + data[start + 1] + CRC_LEN
    return None


def message_kind(frame: bytes | bytearray) -> str:
    """Name of the frame's message for counting (``COMMAND_LONG`` carries its command, e.g.
    ``COMMAND_LONG/MAV_CMD_SET_MESSAGE_INTERVAL``).

    An id the dialect lacks is ``unknown id``, a command it lacks ``COMMAND_LONG/unknown``: the
    set of names stays bounded whatever a sender invents.
    """
    if frame[0] == MAGIC_V2:
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        payload = frame[HEADER_LEN_V2:HEADER_LEN_V2 + frame[1]]
    else:
        msg_id = frame[5]
        payload = frame[6:6 + frame[1]]
    msg_type = mavlink.mavlink_map.get(msg_id)
    if msg_type is None:
        return "unknown id"
    name = msg_type.msgname
    if msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
        raw = bytes(payload[_COMMAND_LONG_COMMAND_OFFSET:_COMMAND_LONG_COMMAND_OFFSET + 2]).ljust(2, b"\0")
        command = _CRC.unpack(raw)[0]
        entry = mavlink.enums["MAV_CMD"].get(command)
        name += f"/{entry.name if entry is not None else 'unknown'}"
    return name


@dataclass(frozen=True)
class SigningConfig:
    """A signing key and this end's ``link_id`` (0..255). The key is never shown in ``repr``."""

    key: bytes
    link_id: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != KEY_BYTES or not any(self.key):
            raise SigningKeyError("signing key: allowed: 32 bytes, not all zero")
        if isinstance(self.link_id, bool) or not isinstance(self.link_id, int) or not 0 <= self.link_id <= 255:
            raise SigningKeyError(f"signing link_id: got {self.link_id!r}, allowed: an integer from 0 to 255")

    def __repr__(self) -> str:
        return f"SigningConfig(key=<{KEY_BYTES} bytes hidden>, link_id={self.link_id})"


def _signature(key: bytes, signed_part: bytes | bytearray) -> bytes:
    return hashlib.sha256(key + bytes(signed_part)).digest()[:SIGNATURE_HASH_LEN]


class FrameSigner:
    """Signs outgoing MAVLink 2 frames with timestamps that never go back.

    ``wall_clock`` gives Unix seconds (injected for tests); each frame's
    timestamp is ``max(previous + 1, now, floor())``. ``floor`` (optional)
    is the highest timestamp accepted from the other end
    (:attr:`SignatureChecker.highest_timestamp`), as the specification asks:
    a companion computer whose clock is behind (no real-time clock, no
    network time yet) then still signs with timestamps the vehicle accepts.
    """

    __slots__ = ("_clock", "_floor", "_key", "_last", "_link_id", "signed")

    def __init__(
        self,
        config: SigningConfig,
        *,
        wall_clock: Callable[[], float] = time.time,
        floor: Callable[[], int] | None = None,
    ) -> None:
        self._key = config.key
        self._link_id = config.link_id
        self._clock = wall_clock
        self._floor = floor
        self._last = 0
        self.signed = 0

    def sign(self, frame: bytes | bytearray) -> bytes:
        """The signed copy of one complete MAVLink 2 frame (an existing signature is replaced).

        Raises :class:`ValueError` for a MAVLink 1 frame or a message id the dialect lacks.
        """
        if len(frame) < HEADER_LEN_V2 + CRC_LEN or frame[0] != MAGIC_V2:
            raise ValueError("only MAVLink 2 frames can be signed")
        body_end = HEADER_LEN_V2 + frame[1]
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        msg_type = mavlink.mavlink_map.get(msg_id)
        if msg_type is None:
            raise ValueError(f"cannot sign message id {msg_id}: not in the dialect (its CRC extra is unknown)")
        out = bytearray(frame[:body_end])
        out[2] |= IFLAG_SIGNED
        crc = mavlink.x25crc(out[1:])
        crc.accumulate(bytes((msg_type.crc_extra,)))
        out += _CRC.pack(crc.crc)
        floor = 0 if self._floor is None else self._floor()
        self._last = max(self._last + 1, timestamp_now(self._clock()), floor)
        out.append(self._link_id)
        out += _TIMESTAMP.pack(self._last)[:6]
        out += _signature(self._key, out)
        self.signed += 1
        return bytes(out)


class SignatureChecker:
    """Accepts only frames signed with the key, with a timestamp growing per stream.

    ``rejected`` counts by reason (:data:`SIGNING_REJECT_KINDS`);
    ``rejected_by_message`` counts ``"REASON MESSAGE"`` (e.g.
    ``"unsigned HIL_ACTUATOR_CONTROLS"``).
    """

    __slots__ = ("_clock", "_key", "_local", "_streams", "accepted", "rejected", "rejected_by_message")

    def __init__(self, config: SigningConfig, *, wall_clock: Callable[[], float] = time.time) -> None:
        self._key = config.key
        self._clock = wall_clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._local = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter(dict.fromkeys(SIGNING_REJECT_KINDS, 0))
        self.rejected_by_message: Counter[str] = Counter()

    def check(self, frame: bytes | bytearray) -> str | None:
        """``None`` when the complete frame is accepted, else the reason it is rejected (and counted)."""
        reason = self._reason(frame)
        if reason is None:
            self.accepted += 1
        else:
            self.rejected[reason] += 1
            self.rejected_by_message[f"{reason} {message_kind(frame)}"] += 1
        return reason

    def _reason(self, frame: bytes | bytearray) -> str | None:
        if frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED or len(frame) < HEADER_LEN_V2 + CRC_LEN + SIGNATURE_LEN:
            return "unsigned"
        end = len(frame) - SIGNATURE_HASH_LEN
        if not hmac.compare_digest(_signature(self._key, frame[:end]), bytes(frame[end:])):
            return "bad_signature"
        link_id = frame[end - 7]
        timestamp = _TIMESTAMP.unpack(bytes(frame[end - 6:end]) + b"\0\0")[0]
        stream = (frame[5], frame[6], link_id)
        local = max(self._local, timestamp_now(self._clock()))
        last = self._streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return "replayed"
        elif timestamp + math.ceil(NEW_STREAM_WINDOW_S * TIMESTAMP_UNITS_PER_S) < local:
            return "replayed"
        self._streams[stream] = timestamp
        self._local = max(local, timestamp)
        return None

    @property
    def highest_timestamp(self) -> int:
        """The local timestamp at the last accepted frame: the larger of the wall clock then and the
        highest timestamp accepted (0 before any)."""
        return self._local

    def report(self) -> dict[str, object]:
        """Counters as plain data: ``accepted``, ``rejected`` by reason, ``rejected_by_message``."""
        return {
            "accepted": self.accepted,
            "rejected": {k: int(self.rejected[k]) for k in SIGNING_REJECT_KINDS},
            "rejected_by_message": dict(sorted(self.rejected_by_message.items())),
        }
