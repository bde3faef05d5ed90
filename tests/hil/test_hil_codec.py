"""The compiled codec against pymavlink, for every message of the dialect: same bytes, same objects."""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink import codec

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
}
ALL_CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)


def _scalar(kind: str, rng: random.Random, zero: bool) -> object:
    if kind in _INT_RANGES:
        lo, hi = _INT_RANGES[kind]
        return 0 if zero else rng.randint(lo, hi)
    if kind == "float":
        return 0.0 if zero else struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]
    if kind == "double":
        return 0.0 if zero else rng.uniform(-1e12, 1e12)
    raise AssertionError(kind)


def _array_lengths_by_name(cls) -> list[int]:
    """Array lengths of ``cls``'s fields in declaration order (pymavlink keeps them in wire order)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [lengths[name] for name in cls.fieldnames]


def _values(cls, rng: random.Random, *, zero_tail: bool) -> list:
    """Random field values in declaration order; with ``zero_tail`` the last fields are zero (payload truncation)."""
    values = []
    n = len(cls.fieldnames)
    for i, (kind, length) in enumerate(zip(cls.fieldtypes, _array_lengths_by_name(cls))):
        zero = zero_tail and i >= n // 2
        if kind == "char":
            size = max(length, 1)
            text = bytes(rng.randint(32, 126) for _ in range(0 if zero else rng.randint(0, size)))
            values.append(text)
        elif length:
            values.append([_scalar(kind, rng, zero) for _ in range(length)])
        else:
            values.append(_scalar(kind, rng, zero))
    return values


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _assert_same_message(ours, theirs) -> None:
    assert type(ours) is type(theirs)
    assert set(vars(ours)) == set(vars(theirs))
    for name in theirs.fieldnames:
        assert _same(getattr(ours, name), getattr(theirs, name)), name
    for attr in ("mlen", "seq", "srcSystem", "srcComponent", "msgId", "incompat_flags", "compat_flags"):
        assert getattr(ours._header, attr) == getattr(theirs._header, attr), attr
    assert ours.get_msgbuf() == theirs.get_msgbuf()
    assert ours.get_payload() == theirs.get_payload()
    assert ours.get_crc() == theirs.get_crc()
    assert ours.get_signed() == theirs.get_signed()


@pytest.mark.parametrize("cls", ALL_CLASSES, ids=lambda c: c.msgname)
def test_every_message_packs_and_decodes_as_pymavlink(cls):
    rng = random.Random(cls.id)
    for trial in range(4):
        mav = mavlink.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(0, 255))
        mav.seq = rng.randint(0, 255)
        message = cls(*_values(cls, rng, zero_tail=trial % 2 == 1))
        expected = message.pack(mav)
        ours = codec.pack(message, seq=mav.seq, system_id=mav.srcSystem, component_id=mav.srcComponent)
        assert ours == expected
        assert codec.decode_datagram(ours) is not None
        [decoded] = codec.decode_datagram(ours)
        theirs = mavlink.MAVLink(None).decode(bytearray(expected))
        _assert_same_message(decoded, theirs)
        # the object-free paths: the payload from the encode arguments, the fields from one frame by name
        layout = codec.layout_of(cls)
        values = _values(cls, rng, zero_tail=trial % 2 == 1)
        assert layout.payload_of(*values) == layout.payload(cls(*values))
        unpacked = codec.unpack_datagram(ours)
        assert unpacked is not None and len(unpacked) == 1
        got_layout, system_id, component_id, wire, start, end = unpacked[0]
        assert (got_layout, system_id, component_id, start, end) == (layout, mav.srcSystem, mav.srcComponent, 0, len(ours))
        for name, length in zip(cls.fieldnames, _array_lengths_by_name(cls)):
            start = layout.wire_index(name)
            if cls.fieldtypes[cls.fieldnames.index(name)] == "char":  # one bytes value, whatever its length
                value = wire[start].rstrip(b"\x00")
                if value != getattr(theirs, name):  # pymavlink turns some char fields into text
                    assert value.decode("ascii", "ignore") == getattr(theirs, name), name
                continue
            value = list(wire[start:start + length]) if length else wire[start]
            assert _same(value, getattr(theirs, name)), name


def test_a_field_the_message_does_not_have_is_named_in_the_error():
    with pytest.raises(KeyError, match="ATTITUDE has no field 'airspeed'"):
        codec.layout_of(mavlink.MAVLink_attitude_message).wire_index("airspeed")


def test_a_signed_frame_unpacks_as_the_unsigned_one_and_frames_come_in_order():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mav.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)
    body = bytes([frame[0], frame[1], codec.IFLAG_SIGNED]) + frame[3:-codec.CRC_LEN]  # the flag is under the CRC
    crc = codec.x25_crc(body[1:] + codec.layout_of(mavlink.MAVLink_attitude_message).crc_extra_byte)
    signed = body + struct.pack("<H", crc) + bytes(codec.SIGNATURE_LEN)
    assert codec.unpack_datagram(signed)[0][3] == codec.unpack_datagram(frame)[0][3]
    other = mav.vfr_hud_encode(201.0, 200.0, 90, 60, 1000.0, 0.5).pack(mav)
    both = codec.unpack_datagram(signed + other)
    assert [f[0].msg_id for f in both] == [mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_VFR_HUD]
    assert [(f[4], f[5]) for f in both] == [(0, len(signed)), (len(signed), len(signed) + len(other))]


def test_the_crc_is_mavlinks_x25():
    rng = random.Random(7)
    for size in (0, 1, 2, 17, 255, 280):
        data = bytes(rng.randrange(256) for _ in range(size))
        assert codec.x25_crc(data) == mavlink.x25crc(data).crc


def test_several_frames_in_one_datagram_decode_in_order():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [mav.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav), mav.vfr_hud_encode(201.0, 200.0, 90, 60, 1000.0, 0.5).pack(mav)]
    decoded = codec.decode_datagram(b"".join(frames))
    assert [m.get_type() for m in decoded] == ["ATTITUDE", "VFR_HUD"]
    assert decoded[1].airspeed == pytest.approx(201.0)


@pytest.mark.parametrize(
    "damage",
    [
        lambda f: f[:-1],  # truncated
        lambda f: f[:5],  # shorter than a header
        lambda f: f[:12] + bytes([f[12] ^ 0xFF]) + f[13:],  # bad checksum
        lambda f: f + b"\x00",  # stray byte after the frame
        lambda f: bytes([f[0], f[1], 0x02]) + f[3:],  # unknown incompatibility flag
        lambda f: f[:7] + b"\xff\xff\x00" + f[10:],  # message id the dialect does not define
        lambda f: b"",
    ],
)
def test_anything_unusual_is_declined_for_the_careful_parser(damage):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mav.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)
    assert codec.decode_datagram(damage(frame)) is None
    assert codec.unpack_datagram(damage(frame)) is None


def test_a_mavlink1_frame_is_declined():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mav.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav, force_mavlink1=True)
    assert codec.decode_datagram(frame) is None
    assert codec.unpack_datagram(frame) is None
