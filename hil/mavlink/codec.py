"""MAVLink 2 packing and unpacking compiled from pymavlink's message definitions.

pymavlink's generated classes carry each message's wire layout: the struct
format in wire order (fields sorted by size), the map from declaration order
to wire order, array lengths and the CRC extra byte. Its own ``pack`` and
``decode`` interpret that layout on every call (5 µs to pack and 6–8 µs to
decode a small message here). This module reads the layout once per class
and then packs or unpacks a message with one ``struct`` call and a
table-driven CRC, for about a third of that, giving pymavlink's bytes and
pymavlink's message objects exactly (``tests/hil/test_hil_codec.py`` checks
every message of the dialect both ways against pymavlink).

Only MAVLink 2 frames are handled here; callers keep pymavlink for MAVLink 1
and for anything :func:`decode_datagram` declines.

Conventions, as pymavlink: trailing zero bytes of a MAVLink 2 payload are
not sent (at least one byte is); a short payload is read as if padded with
zeros; ``char`` fields are ``bytes`` with trailing NULs removed.

Because all of this rests on pymavlink's internals, importing the module
checks it against the installed pymavlink (:func:`check_against_pymavlink`):
the messages the project sends and reads must have the id, CRC extra and
wire format written in :data:`PINNED_MESSAGES` (pymavlink
:data:`CHECKED_PYMAVLINK`), and the codec must pack and decode one of each
exactly as pymavlink does; otherwise the import fails with
:class:`~hil.mavlink.errors.PymavlinkMismatch` naming the version.
"""

from __future__ import annotations

import binascii
import operator
import struct
from collections.abc import Callable, Mapping
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink.constants import CRC_LEN, HEADER_LEN_V2, IFLAG_SIGNED, MAGIC_V2, SIGNATURE_LEN
from hil.mavlink.errors import PymavlinkMismatch

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
#: Each byte value with its bits in reverse order.
_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data: bytes) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX: polynomial 0x1021 reflected, start 0xFFFF, no final xor) of ``data``.

    ``binascii.crc_hqx`` computes the same polynomial unreflected; feeding it
    the bit-reversed bytes and bit-reversing its result gives the reflected
    CRC, in C instead of a Python loop.
    """
    crc = binascii.crc_hqx(data.translate(_REVERSED), 0xFFFF)
    return (_REVERSED[crc & 0xFF] << 8) | _REVERSED[crc >> 8]


class Layout:
    """What packing and unpacking one pymavlink message class needs, computed once."""

    __slots__ = (
        "_chars",
        "_fields",
        "_get_wire",
        "_names",
        "_pick",
        "_template",
        "_wire",
        "_wire_args",
        "cls",
        "crc_extra",
        "crc_extra_byte",
        "msg_id",
        "size",
        "struct",
    )

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.msg_id = int(cls.id)
        self.crc_extra = int(cls.crc_extra)
        self.crc_extra_byte = bytes((self.crc_extra,))
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        lengths, orders = list(cls.lengths), list(cls.orders)
        starts = [sum(lengths[:w]) for w in range(len(lengths))]
        # packing: wire-order attribute names, each with whether it is a numeric array to spread;
        # some classes turn a char field into text and keep the bytes as ``_<name>_raw``, which is what goes out
        kinds = dict(zip(cls.fieldnames, cls.fieldtypes))
        self._wire = tuple(
            (f"_{name}_raw" if kinds[name] == "char" and f"_{name}_raw" in _init_names(cls) else name, lengths[w] > 1)
            for w, name in enumerate(cls.ordered_fieldnames)
        )
        # packing a message without arrays: one attrgetter call for the wire-order values
        self._get_wire = (
            operator.attrgetter(*(name for name, _ in self._wire))
            if len(self._wire) > 1 and not any(spread for _, spread in self._wire) else None
        )
        # packing from declaration-order arguments (the ``<name>_encode`` order): which argument each wire field is
        self._wire_args = tuple((orders.index(w), lengths[w] > 1) for w in range(len(lengths)))
        # unpacking: declaration-order slices of the unpacked tuple
        self._fields = tuple((starts[orders[i]], lengths[orders[i]]) for i in range(len(cls.fieldnames)))
        self._pick: Callable[[tuple[Any, ...]], Any] | None = None
        if all(length == 1 for length in lengths):
            picks = [start for start, _ in self._fields]
            self._pick = operator.itemgetter(*picks) if len(picks) > 1 else (lambda t, k=picks[0]: (t[k],))
        self._chars = tuple(i for i, kind in enumerate(cls.fieldtypes) if kind == "char")
        self._names = tuple(cls.fieldnames)
        # Without char fields, ``__init__`` only stores its arguments: an instance is a copy of the
        # attributes of one built the slow way, with the fields replaced (same object, a third of the time).
        self._template: dict[str, Any] | None = None
        if not self._chars:
            self._template = dict(vars(cls(*self.fields(bytes(self.size)))))

    # ------------------------------------------------------------------ pack
    def payload(self, message: mavlink.MAVLink_message) -> bytes:
        """The full (untruncated) payload of ``message``."""
        if self._get_wire is not None:
            return self.struct.pack(*self._get_wire(message))
        values: list[Any] = []
        for name, spread in self._wire:
            if spread:
                values.extend(getattr(message, name))
            else:
                values.append(getattr(message, name))
        return self.struct.pack(*values)

    def payload_of(self, *fields: Any) -> bytes:
        """The full payload of the message whose fields, in declaration order, are ``fields``.

        What :meth:`payload` gives for ``cls(*fields)``, without building the
        object; for classes without ``char`` fields (their ``__init__`` only
        stores its arguments), which is every message a flight sends.
        """
        if self._chars:
            return self.payload(self.cls(*fields))
        values: list[Any] = []
        for i, spread in self._wire_args:
            if spread:
                values.extend(fields[i])
            else:
                values.append(fields[i])
        return self.struct.pack(*values)

    def wire_index(self, name: str) -> int:
        """Where field ``name`` starts in the values :func:`unpack_datagram` gives (arrays take consecutive places)."""
        try:
            return self._fields[self._names.index(name)][0]
        except ValueError:
            raise KeyError(f"{self.cls.msgname} has no field {name!r}; it has {list(self._names)}") from None

    def frame(self, payload: bytes, *, seq: int, system_id: int, component_id: int) -> bytes:
        """An unsigned MAVLink 2 frame around ``payload`` (trailing zeros dropped, as pymavlink does)."""
        end = max(len(payload.rstrip(b"\x00")), 1)
        msg_id = self.msg_id
        body = _HEADER_V2.pack(MAGIC_V2, end, 0, 0, seq, system_id, component_id, msg_id & 0xFFFF, msg_id >> 16)
        body += payload[:end]
        return body + _CRC.pack(x25_crc(body[1:] + self.crc_extra_byte))

    # ---------------------------------------------------------------- unpack
    def message(self, payload: bytes, wire: tuple[Any, ...] | None = None) -> mavlink.MAVLink_message:
        """The message object for a (possibly truncated) payload, as ``cls(*fields)`` builds it.

        ``wire``: the payload already unpacked (:meth:`unpack`), not unpacked again.
        """
        values = self.fields(payload, wire)
        template = self._template
        if template is None:
            return self.cls(*values)
        msg = self.cls.__new__(self.cls)
        attrs = template.copy()
        attrs.update(zip(self._names, values))
        msg.__dict__ = attrs
        return msg

    def unpack(self, payload: bytes) -> tuple[Any, ...]:
        """A (possibly truncated) payload's values in wire order, arrays spread: zero-padded to its size first."""
        size = self.size
        if len(payload) < size:
            payload = payload + bytes(size - len(payload))
        elif len(payload) > size:
            payload = payload[:size]
        return self.struct.unpack(payload)

    def fields(self, payload: bytes, wire: tuple[Any, ...] | None = None) -> list[Any]:
        """Field values in declaration order from a (possibly truncated) payload (or ``wire``, its :meth:`unpack`)."""
        t = self.unpack(payload) if wire is None else wire
        if self._pick is not None:
            values = list(self._pick(t))
        else:
            values = [t[start] if length == 1 else list(t[start:start + length]) for start, length in self._fields]
        for i in self._chars:
            if isinstance(values[i], bytes):
                values[i] = values[i].rstrip(b"\x00")
        return values


def _init_names(cls: type[mavlink.MAVLink_message]) -> frozenset[str]:
    """The attribute names ``cls.__init__`` uses (to see which char fields it keeps raw)."""
    return frozenset(cls.__init__.__code__.co_names)


_LAYOUTS: dict[type, Layout] = {}
_LAYOUTS_BY_ID: dict[int, Layout] = {}


def layout_of(cls: type[mavlink.MAVLink_message]) -> Layout:
    """The :class:`Layout` of a pymavlink message class (cached)."""
    layout = _LAYOUTS.get(cls)
    if layout is None:
        layout = _LAYOUTS[cls] = Layout(cls)
    return layout


def layout_for_id(msg_id: int) -> Layout | None:
    """The :class:`Layout` of a message id of the dialect, ``None`` for an id it does not define."""
    layout = _LAYOUTS_BY_ID.get(msg_id)
    if layout is None:
        cls = mavlink.mavlink_map.get(msg_id)
        if cls is None:
            return None
        layout = _LAYOUTS_BY_ID[msg_id] = layout_of(cls)
    return layout


def pack(message: mavlink.MAVLink_message, *, seq: int, system_id: int, component_id: int) -> bytes:
    """``message`` as an unsigned MAVLink 2 frame: the bytes ``message.pack(mav)`` gives with those ids."""
    layout = layout_of(type(message))
    return layout.frame(layout.payload(message), seq=seq, system_id=system_id, component_id=component_id)


def decode_frame(frame: bytes | bytearray) -> mavlink.MAVLink_message:
    """The message in one whole MAVLink 2 frame whose length, id and checksum the caller has checked.

    The object is what pymavlink's ``MAVLink.decode`` returns for it (without a
    signing key: ``_signed`` is False).
    """
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    layout = layout_for_id(msg_id)
    if layout is None:
        raise ValueError(f"message id {msg_id} is not in the dialect")
    return _decode_frame(frame, layout)


def checksum_ok(data: bytes, start: int, body_end: int, crc_extra: int) -> bool:
    """Whether the frame at ``data[start:]`` (header and payload up to ``body_end``) carries its CRC.

    The CRC covers everything after the start marker up to ``body_end``, then
    the message's CRC extra byte; it is stored little-endian at ``body_end``.
    MAVLink 1 and 2 alike.
    """
    return x25_crc(data[start + 1:body_end] + bytes((crc_extra,))) == _CRC.unpack_from(data, body_end)[0]


def _decode_frame(
    frame: bytes | bytearray, layout: Layout, wire: tuple[Any, ...] | None = None
) -> mavlink.MAVLink_message:
    mlen = frame[1]
    msg_id = layout.msg_id
    body_end = HEADER_LEN_V2 + mlen
    msg = layout.message(bytes(frame[HEADER_LEN_V2:body_end]), wire)
    buf = bytearray(frame)
    msg._msgbuf = buf
    msg._payload = buf[6:body_end]
    msg._crc = _CRC.unpack_from(frame, body_end)[0]
    msg._header = mavlink.MAVLink_header(msg_id, frame[2], frame[3], mlen, frame[4], frame[5], frame[6])
    return msg


def unpack_datagram(data: bytes) -> list[tuple[Layout, int, int, tuple[Any, ...], int, int]] | None:
    """Every frame of a datagram made only of whole, valid MAVLink 2 frames of the dialect, unpacked, no objects.

    Per frame ``(layout, system_id, component_id, values, start, end)``:
    ``values`` is the payload (zero-padded) unpacked in wire order, arrays
    spread (:meth:`Layout.wire_index` says where a field is), and the frame is
    ``data[start:end]``. No message object is built: this is the read a tick
    waits for. ``None`` when anything else is in the datagram (a MAVLink 1
    frame, an unknown id, a bad checksum, unknown incompatibility flags, a
    truncated frame, stray bytes, an empty datagram).
    """
    out = []
    i, n = 0, len(data)
    if n == 0:
        return None
    while i < n:
        if n - i < HEADER_LEN_V2 + CRC_LEN or data[i] != MAGIC_V2:
            return None
        flags = data[i + 2]
        if flags & ~IFLAG_SIGNED:
            return None
        body_end = i + HEADER_LEN_V2 + data[i + 1]
        total = body_end + CRC_LEN + (SIGNATURE_LEN if flags else 0)
        if total > n:
            return None
        msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        layout = _LAYOUTS_BY_ID.get(msg_id) or layout_for_id(msg_id)
        if layout is None:
            return None
        if not checksum_ok(data, i, body_end, layout.crc_extra):
            return None
        out.append((layout, data[i + 5], data[i + 6], layout.unpack(data[i + HEADER_LEN_V2:body_end]), i, total))
        i = total
    return out


def decode_datagram(
    data: bytes, frames: list[tuple[Layout, int, int, tuple[Any, ...], int, int]] | None = None
) -> list[mavlink.MAVLink_message] | None:
    """Every message of a datagram made only of whole, valid MAVLink 2 frames of the dialect.

    ``frames``: what :func:`unpack_datagram` gave for ``data``, if the
    caller has it (it is not worked out again). ``None`` when
    :func:`unpack_datagram` declines the datagram, or a frame does not make
    a message: the caller then parses it the careful way, counting what is
    wrong.
    """
    if frames is None:
        frames = unpack_datagram(data)
    if frames is None:
        return None
    try:
        return [_decode_frame(data[start:end], layout, wire) for layout, _, _, wire, start, end in frames]
    except (struct.error, TypeError, ValueError):
        return None


# ------------------------------------------------------------------ the check against pymavlink
#: The pymavlink release the codec was checked against (every message, both ways: tests/hil/test_hil_codec.py).
CHECKED_PYMAVLINK = "2.4.50"
#: The messages the project sends or reads, as that release's common dialect defines them:
#: name -> (message id, CRC extra, wire format of the payload as a ``struct`` format).
PINNED_MESSAGES: dict[str, tuple[int, int, str]] = {
    "HEARTBEAT": (0, 50, "<IBBBBB"),
    "SYS_STATUS": (1, 124, "<IIIHHhHHHHHHbIII"),
    "PARAM_REQUEST_READ": (20, 214, "<hBB16s"),
    "PARAM_REQUEST_LIST": (21, 159, "<BB"),
    "PARAM_VALUE": (22, 220, "<fHH16sB"),
    "PARAM_SET": (23, 168, "<fBB16sB"),
    "ATTITUDE": (30, 39, "<Iffffff"),
    "GLOBAL_POSITION_INT": (33, 104, "<IiiiihhhH"),
    "SERVO_OUTPUT_RAW": (36, 222, "<IHHHHHHHHBHHHHHHHH"),
    "REQUEST_DATA_STREAM": (66, 148, "<HBBBB"),
    "RC_CHANNELS_OVERRIDE": (70, 124, "<HHHHHHHHBBHHHHHHHHHH"),
    "VFR_HUD": (74, 20, "<ffffhH"),
    "COMMAND_INT": (75, 158, "<ffffiifHBBBBB"),
    "COMMAND_LONG": (76, 152, "<fffffffHBBB"),
    "COMMAND_ACK": (77, 143, "<HBBiBB"),
    "HIL_ACTUATOR_CONTROLS": (93, 47, "<QQ16fB"),
    "HIL_STATE_QUATERNION": (115, 4, "<Q4ffffiiihhhHHhhh"),
    "AUTOPILOT_VERSION": (148, 178, "<QQIIIIHH8B8B8B18B"),
    "MESSAGE_INTERVAL": (244, 95, "<iH"),
    "STATUSTEXT": (253, 83, "<B50sHB"),
}
_HEADER_FIELDS = ("mlen", "seq", "srcSystem", "srcComponent", "msgId", "incompat_flags", "compat_flags")


def check_against_pymavlink(classes: Mapping[str, type[mavlink.MAVLink_message]] | None = None) -> None:
    """Raise :class:`PymavlinkMismatch` unless pymavlink's messages are the ones the codec was checked against.

    ``classes``: message name -> pymavlink class (default: the installed
    dialect's). For each message of :data:`PINNED_MESSAGES`: its id, CRC
    extra and payload ``struct`` format as pinned; then one message with a
    distinct value in every field, packed by the codec and by pymavlink to
    the same bytes, and decoded by both to the same object (attributes,
    fields, buffer, CRC, header). Run once when the module is imported.
    """
    if classes is None:
        classes = {cls.msgname: cls for cls in mavlink.mavlink_map.values() if cls.msgname in PINNED_MESSAGES}
    packer, parser = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    for name, (msg_id, crc_extra, wire_format) in PINNED_MESSAGES.items():
        cls = classes.get(name)
        if cls is None:
            _mismatch(f"it has no message {name}")
        seen = (int(cls.id), int(cls.crc_extra), cls.unpacker.format)
        if seen != (msg_id, crc_extra, wire_format):
            _mismatch(f"{name} is (id, CRC extra, wire format) {seen}, expected {(msg_id, crc_extra, wire_format)}")
        problem = _round_trip_problem(cls, packer, parser)
        if problem is not None:
            _mismatch(f"{name}: {problem}")


def _mismatch(what: str) -> None:
    import importlib.metadata  # only here: it takes longer to import than the whole check takes to run

    try:
        installed = importlib.metadata.version("pymavlink")
    except importlib.metadata.PackageNotFoundError:
        installed = "(version unknown)"
    raise PymavlinkMismatch(
        f"the installed pymavlink {installed} does not match the one hil.mavlink.codec was checked against "
        f"(pymavlink {CHECKED_PYMAVLINK}): {what}. The codec is built on pymavlink's internals; check it against "
        f"this release (tests/hil/test_hil_codec.py) and update PINNED_MESSAGES before allowing it in pyproject.toml"
    )


def _sample_fields(cls: type[mavlink.MAVLink_message]) -> list[Any]:
    """A value for every field of ``cls`` in declaration order, each distinct, within every field type's range."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values: list[Any] = []
    for i, (name, kind) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        length = lengths[name]
        if kind == "char":
            values.append(b"pin"[:max(length, 1)])
            continue
        first = (i + 1) * 0.25 if kind in ("float", "double") else i + 1
        values.append([first + k for k in range(length)] if length else first)
    return values


def _round_trip_problem(
    cls: type[mavlink.MAVLink_message], packer: mavlink.MAVLink, parser: mavlink.MAVLink
) -> str | None:
    """How the codec and pymavlink (``packer`` packs, ``parser`` decodes) differ on a message of ``cls``, or None."""
    # the dialect's own classes: the layout the codec will use (cached); any other (a test's): one of its own
    layout = layout_of(cls) if mavlink.mavlink_map.get(cls.id) is cls else Layout(cls)
    message = cls(*_sample_fields(cls))
    seq = packer.seq
    theirs_frame = bytes(message.pack(packer))
    ours_frame = layout.frame(layout.payload(message), seq=seq, system_id=1, component_id=1)
    if ours_frame != theirs_frame:
        return f"packs to {ours_frame.hex()}, pymavlink to {theirs_frame.hex()}"
    ours = _decode_frame(ours_frame, layout)
    try:
        theirs = parser.decode(bytearray(theirs_frame))
    except (mavlink.MAVError, struct.error, TypeError, ValueError) as exc:
        return f"pymavlink cannot decode the frame it packed: {exc}"
    if ours.get_type() != theirs.get_type() or set(vars(ours)) != set(vars(theirs)):
        return f"decodes to attributes {sorted(vars(ours))}, pymavlink to {sorted(vars(theirs))}"
    for name in theirs.fieldnames:
        if getattr(ours, name) != getattr(theirs, name):
            return f"field {name} decodes to {getattr(ours, name)!r}, pymavlink's to {getattr(theirs, name)!r}"
    if (ours.get_msgbuf(), ours.get_payload(), ours.get_crc()) != (
        theirs.get_msgbuf(), theirs.get_payload(), theirs.get_crc()
    ):
        return "the decoded message's buffer, payload or CRC differ from pymavlink's"
    for attr in _HEADER_FIELDS:
        if getattr(ours._header, attr) != getattr(theirs._header, attr):
            return f"the decoded header's {attr} differs from pymavlink's"
    return None


check_against_pymavlink()
