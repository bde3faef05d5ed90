"""MAVLink 2 signing on the bridge's link: sign what is sent, pass on only what is signed.

:class:`SignedLink` wraps a link (:class:`autopilot.link.MavlinkLink`, or the
reconnecting one) and has the same ``read`` / ``send`` / ``wait_readable`` /
``close`` surface, so the runner does not know signing exists. Signing is
transport, like the socket: the pure :class:`~autopilot.bridge.Bridge`
never sees a rejected frame, the run log's ``/mavlink/in`` holds exactly the
frames the bridge parsed (so replay re-executes the flight without the key),
and the key is never written to the log (the config attachment holds the key
file's *path* only).

The wire format and the checks are :mod:`hil.mavlink.signing` (one implementation for
the bridge and the simulator). Frames are found in each read by their start
marker and length; one whose checksum is wrong is skipped a byte at a time
(``bad_crc``), bytes outside a frame are ``garbage``, an incomplete frame at
the end of a datagram is ``truncated`` (on a serial or TCP stream it is kept
for the next read). Every accepted frame is passed on unchanged, signature
included (pymavlink decodes signed frames without the key).
"""

from __future__ import annotations

import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.errors import ConfigError
from hil.mavlink.errors import SigningKeyError
from hil.mavlink.signing import (
    HEADER_LEN_V2,
    MAGIC_V1,
    MAGIC_V2,
    FrameSigner,
    SignatureChecker,
    SigningConfig,
    frame_length,
    key_file_warning,
    key_from_passphrase,
    passphrase_in,
    read_key_file,
)

#: Framing problems counted by :class:`SignedLink` besides the signing reasons.
FRAMING_KINDS = ("garbage", "truncated", "bad_crc")
_CRC = struct.Struct("<H")
#: Inner reads per :meth:`SignedLink.read` call while everything read is rejected.
_MAX_REJECTED_READS = 64
#: Longest incomplete tail kept from a stream (one maximal signed frame).
_MAX_TAIL_BYTES = 280


def signing_config(
    *, key_file: str | None, passphrase: str | None, link_id: int = 0
) -> tuple[SigningConfig | None, str | None]:
    """The signing setup from a key file or a passphrase (at most one), and a warning if the file is not private.

    ``(None, None)`` when neither is given (signing off).
    """
    if key_file is not None and passphrase is not None:
        raise ConfigError("signing: got both a key file and a passphrase, allowed: one of them")
    try:
        if key_file is not None:
            key = read_key_file(key_file)
            return SigningConfig(key, link_id), _joined(key_file_warning(key_file), _key_file_passphrase_note(key_file))
        if passphrase is not None:
            return SigningConfig(key_from_passphrase(passphrase), link_id), passphrase_note(passphrase)
    except SigningKeyError as exc:
        raise ConfigError(str(exc)) from exc
    return None, None


def passphrase_note(passphrase: str) -> str | None:
    """A warning for a passphrase with white space in it, which MAVProxy would key differently.

    MAVProxy's ``signing setup PASSPHRASE`` keys only the command's first word,
    so ``"two words"`` signs as ``"two"`` there while this bridge hashes all of it.
    """
    if not any(c.isspace() for c in passphrase.strip()):
        return None
    return (
        "the signing passphrase has spaces: MAVProxy's 'signing setup' keys only its first word, so MAVProxy "
        "would sign with another key; use one word, or give both ends the same key file"
    )


def _key_file_passphrase_note(key_file: str) -> str | None:
    """:func:`passphrase_note` for a key file that holds a passphrase (not 32 raw bytes or 64 hex digits)."""
    try:
        passphrase = passphrase_in(Path(key_file).read_bytes())
    except OSError:
        return None
    return None if passphrase is None else passphrase_note(passphrase)


def _joined(*warnings: str | None) -> str | None:
    present = [w for w in warnings if w]
    return "; ".join(present) if present else None


def _crc_ok(frame: bytes) -> bool | None:
    """Whether the frame's checksum is right (``None`` for an id the dialect lacks)."""
    if frame[0] == MAGIC_V2:
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        body_end = HEADER_LEN_V2 + frame[1]
    else:
        msg_id = frame[5]
        body_end = 6 + frame[1]
    msg_type = mavlink.mavlink_map.get(msg_id)
    if msg_type is None:
        return None
    crc = mavlink.x25crc(frame[1:body_end])
    crc.accumulate(bytes((msg_type.crc_extra,)))
    return crc.crc == _CRC.unpack_from(frame, body_end)[0]


class SignedLink:
    """A link that signs every frame it sends and passes on only correctly signed frames.

    Parameters
    ----------
    link:
        The transport (``read``, ``send``, ``wait_readable``, ``close``, ``url``).
    config:
        Key and this end's ``link_id``.
    datagrams:
        ``True`` for UDP (each read is whole datagrams: an incomplete tail is
        dropped), ``False`` for a serial or TCP byte stream (kept for the next read).
    wall_clock:
        Unix seconds, for the signing timestamps (injected for tests).
    """

    def __init__(
        self, link: Any, config: SigningConfig, *, datagrams: bool, wall_clock: Callable[[], float] = time.time
    ) -> None:
        self._link = link
        self._datagrams = datagrams
        #: What the link delivers (``datagrams``), for the bridge's parser.
        self.delivers_datagrams = datagrams
        self.checker = SignatureChecker(config, wall_clock=wall_clock)
        checker = self.checker
        self._signer = FrameSigner(config, wall_clock=wall_clock, floor=lambda: checker.highest_timestamp)
        self.framing: Counter[str] = Counter(dict.fromkeys(FRAMING_KINDS, 0))
        self.unsignable = 0
        self._tail = b""

    @property
    def url(self) -> str:
        return self._link.url

    @property
    def inner(self) -> Any:
        """The wrapped transport."""
        return self._link

    @property
    def last_read_age_ns(self) -> int:
        """The transport's age of the last datagram read (0 when unknown)."""
        return getattr(self._link, "last_read_age_ns", 0)

    def read(self) -> bytes:
        """The accepted frames of the next read(s) (``b""`` when nothing is waiting or nothing was accepted).

        While whole reads are rejected it keeps reading (up to a bound), so an
        attacker's datagrams cannot hide the vehicle's behind them.
        """
        for _ in range(_MAX_REJECTED_READS):
            data = self._link.read()
            if not data:
                return b""
            accepted = self._filter(data)
            if accepted:
                return accepted
        return b""

    def _filter(self, data: bytes) -> bytes:
        if self._tail:
            data = self._tail + data
            self._tail = b""
        out = bytearray()
        i, n = 0, len(data)
        while i < n:
            if data[i] not in (MAGIC_V2, MAGIC_V1):
                self.framing["garbage"] += 1
                i = _next_marker(data, i + 1)
                continue
            total = frame_length(data, i)
            if total is None or n - i < total:
                if self._datagrams:
                    self.framing["truncated"] += 1
                else:
                    self._tail = data[i:][-_MAX_TAIL_BYTES:]
                break
            frame = data[i:i + total]
            crc = _crc_ok(frame)
            if crc is False:
                self.framing["bad_crc"] += 1
                i = _next_marker(data, i + 1)
                continue
            if self.checker.check(frame) is None:
                out += frame
            i += total
        return bytes(out)

    def send(self, data: bytes) -> None:
        """Sign each frame of ``data`` and send them; a frame that cannot be signed is counted, not sent."""
        signed = bytearray()
        i, n = 0, len(data)
        while i < n:
            total = frame_length(data, i)
            if total is None or n - i < total:
                self.unsignable += 1
                break
            try:
                signed += self._signer.sign(data[i:i + total])
            except ValueError:
                self.unsignable += 1
            i += total
        if signed:
            self._link.send(bytes(signed))

    def wait_readable(self, timeout_s: float) -> bool:
        return self._link.wait_readable(timeout_s)

    def report(self) -> dict[str, Any]:
        """Counters as plain data: the checker's, the framing problems, frames signed and unsignable."""
        return {
            **self.checker.report(),
            "framing": {k: int(self.framing[k]) for k in FRAMING_KINDS},
            "signed": self._signer.signed,
            "unsignable": self.unsignable,
        }

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> SignedLink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _next_marker(data: bytes, start: int) -> int:
    found = [p for p in (data.find(MAGIC_V2, start), data.find(MAGIC_V1, start)) if p >= 0]
    return min(found) if found else len(data)

