"""The codec's import-time check against pymavlink (hil.mavlink.codec.check_against_pymavlink).

Each mismatch is simulated with a subclass of one pymavlink message class
handed to the check (pymavlink's own classes are never changed in this
process); the import itself is tested in a child process, the only place a
pymavlink class is altered.
"""

from __future__ import annotations

import importlib.metadata
import os
import struct
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink import codec
from hil.mavlink.errors import MavlinkError, PymavlinkMismatch

INSTALLED = importlib.metadata.version("pymavlink")


def _pinned_classes() -> dict[str, type]:
    return {cls.msgname: cls for cls in mavlink.mavlink_map.values() if cls.msgname in codec.PINNED_MESSAGES}


def _with(name: str, **attrs) -> dict[str, type]:
    """The pinned classes, ``name``'s replaced by a subclass with ``attrs``."""
    classes = _pinned_classes()
    classes[name] = type(f"Drifted{name}", (classes[name],), attrs)
    return classes


def test_the_installed_pymavlink_passes_and_every_pinned_message_is_in_it() -> None:
    assert codec.check_against_pymavlink() is None
    assert set(_pinned_classes()) == set(codec.PINNED_MESSAGES)
    for name, (msg_id, crc_extra, wire_format) in codec.PINNED_MESSAGES.items():
        layout = codec.layout_for_id(msg_id)
        assert (layout.cls.msgname, layout.crc_extra, layout.struct.format) == (name, crc_extra, wire_format)


def _attitude_init_with_a_new_attribute(self, *args, **kwargs) -> None:
    mavlink.MAVLink_attitude_message.__init__(self, *args, **kwargs)
    self._added_by_a_new_release = True


def _swapped(names: list, i: int, j: int) -> list:
    out = list(names)
    out[i], out[j] = out[j], out[i]
    return out


# (case, the drifted class's attributes, what the error names)
DRIFTS = [
    ("CRC extra", {"crc_extra": 40}, r"ATTITUDE is \(id, CRC extra, wire format\) \(30, 40, '<Iffffff'\)"),
    ("message id", {"id": 31}, r"ATTITUDE is \(id, CRC extra, wire format\) \(31, 39"),
    ("an extension field", {"unpacker": struct.Struct("<Iffffffh")}, r"wire format\) \(30, 39, '<Iffffffh'\)"),
    # roll and pitch (both float) trade places on the wire: in the names the codec packs by, or in the map it unpacks by
    ("wire order of the names",
     {"ordered_fieldnames": _swapped(mavlink.MAVLink_attitude_message.ordered_fieldnames, 1, 2)},
     r"ATTITUDE: packs to [0-9a-f]+, pymavlink to [0-9a-f]+"),
    ("declaration to wire map", {"orders": _swapped(mavlink.MAVLink_attitude_message.orders, 1, 2)},
     r"ATTITUDE: field roll decodes to 0\.75, pymavlink's to 0\.5"),
    ("message objects", {"__init__": _attitude_init_with_a_new_attribute}, r"ATTITUDE: decodes to attributes"),
]


@pytest.mark.parametrize(("case", "attrs", "named"), DRIFTS, ids=[d[0] for d in DRIFTS])
def test_a_drifted_message_is_refused_naming_it_and_both_versions(case, attrs, named) -> None:
    with pytest.raises(PymavlinkMismatch, match=named) as caught:
        codec.check_against_pymavlink(_with("ATTITUDE", **attrs))
    message = str(caught.value)
    assert f"installed pymavlink {INSTALLED}" in message
    assert f"checked against (pymavlink {codec.CHECKED_PYMAVLINK})" in message
    assert isinstance(caught.value, MavlinkError)


def test_a_missing_message_is_refused() -> None:
    classes = _pinned_classes()
    del classes["HEARTBEAT"]
    with pytest.raises(PymavlinkMismatch, match="it has no message HEARTBEAT"):
        codec.check_against_pymavlink(classes)


def test_pymavlink_refusing_its_own_frame_is_a_mismatch_not_a_crash() -> None:
    """Past the pinned table (here called directly), pymavlink's own errors become the check's message."""
    drifted = _with("ATTITUDE", crc_extra=40)["ATTITUDE"]  # packs with 40, pymavlink's parser checks with 39
    packer, parser = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    problem = codec._round_trip_problem(drifted, packer, parser)
    assert problem.startswith("pymavlink cannot decode the frame it packed: invalid MAVLink CRC in msgID 30")


def test_importing_the_codec_fails_loudly_when_pymavlink_changed(repo_root) -> None:
    """In a child process (pymavlink's class is altered there only): the import raises, naming the version."""
    code = (
        "from pymavlink.dialects.v20 import common as mavlink\n"
        "mavlink.MAVLink_vfr_hud_message.crc_extra = 21\n"
        "import hil.mavlink.codec\n"
    )
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=repo_root, timeout=120
    )
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("hil.mavlink.errors.PymavlinkMismatch: the installed pymavlink " + INSTALLED), done.stderr
    assert "VFR_HUD is (id, CRC extra, wire format) (74, 21, '<ffffhH'), expected (74, 20, '<ffffhH')" in last
