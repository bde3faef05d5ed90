"""Signing keys and the MAVLink 2 signature rules of ``hil.mavlink.signing``.

The signing side is checked against pymavlink's own signing code (an
independent implementation of the same specification) in both directions.
"""

from __future__ import annotations

import hashlib
import os

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.errors import ConfigError
from autopilot.signing import SignedLink, signing_config
from hil.mavlink.errors import SigningKeyError
from hil.mavlink.signing import (
    NEW_STREAM_WINDOW_S,
    TIMESTAMP_UNITS_PER_S,
    FrameSigner,
    SignatureChecker,
    SigningConfig,
    key_file_warning,
    key_from_passphrase,
    parse_key_bytes,
    read_key_file,
    timestamp_now,
)

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
NOW_S = 1_700_000_000.0


def _pymavlink_signer(key: bytes, *, system: int = 1, component: int = 1, link_id: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp_now(NOW_S)
    return mav


def _unsigned(system: int = 255, component: int = 191) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return bytes(mav.hil_actuator_controls_encode(0, [0.5] * 16, 0, 1).pack(mav))


@pytest.mark.parametrize(
    ("content", "expected", "source"),
    [
        (KEY, KEY, "32 raw bytes are the key"),
        (KEY.hex().encode() + b"\n", KEY, "64 hex digits and a newline"),
        (b"correct horse battery staple\n", hashlib.sha256(b"correct horse battery staple").digest(),
         "passphrase: SHA-256 of its UTF-8 bytes (MAVProxy `signing setup`)"),
    ],
)
def test_key_file_forms(tmp_path, content, expected, source) -> None:
    path = tmp_path / "key"
    path.write_bytes(content)
    assert read_key_file(path) == expected, source


def test_passphrase_is_sha256_and_bad_keys_are_refused(tmp_path) -> None:
    assert key_from_passphrase("pass") == hashlib.sha256(b"pass").digest()
    with pytest.raises(SigningKeyError, match="empty"):
        key_from_passphrase("")
    with pytest.raises(SigningKeyError, match="all-zero"):
        parse_key_bytes(bytes(32))
    with pytest.raises(SigningKeyError, match="empty"):
        parse_key_bytes(b"  \n")
    with pytest.raises(SigningKeyError, match="cannot read"):
        read_key_file(tmp_path / "missing")
    with pytest.raises(ConfigError, match="both"):
        signing_config(key_file=str(tmp_path / "k"), passphrase="x")
    assert signing_config(key_file=None, passphrase=None) == (None, None)
    assert "hidden" in repr(SigningConfig(KEY)) and KEY.hex() not in repr(SigningConfig(KEY))


def test_a_key_file_readable_by_others_is_warned_about(tmp_path) -> None:
    path = tmp_path / "key"
    path.write_bytes(KEY)
    os.chmod(path, 0o600)
    assert key_file_warning(path) is None
    os.chmod(path, 0o644)
    assert "chmod 600" in key_file_warning(path)
    _, warning = signing_config(key_file=str(path), passphrase=None)
    assert warning is not None


def test_frames_signed_by_pymavlink_are_accepted_once() -> None:
    sender = _pymavlink_signer(KEY, link_id=3)
    frame = bytes(sender.heartbeat_encode(1, 2, 3, 4, 5).pack(sender))
    checker = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    assert checker.check(frame) is None
    assert checker.check(frame) == "replayed"
    assert checker.report()["rejected_by_message"] == {"replayed HEARTBEAT": 1}


def test_frames_we_sign_are_accepted_by_pymavlink() -> None:
    signer = FrameSigner(SigningConfig(KEY, link_id=7), wall_clock=lambda: NOW_S)
    receiver = mavlink.MAVLink(None)
    receiver.signing.secret_key = KEY
    messages = receiver.parse_buffer(signer.sign(_unsigned()))
    assert [m.get_type() for m in messages] == ["HIL_ACTUATOR_CONTROLS"]
    assert receiver.signing.goodsig_count == 1 and receiver.signing.badsig_count == 0
    wrong = mavlink.MAVLink(None)
    wrong.signing.secret_key = OTHER_KEY
    with pytest.raises(mavlink.MAVError, match="signature"):
        wrong.parse_buffer(signer.sign(_unsigned()))
    assert wrong.signing.badsig_count == 1


def test_timestamps_grow_even_when_the_clock_stands_still() -> None:
    signer = FrameSigner(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    checker = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    assert [checker.check(signer.sign(_unsigned())) for _ in range(5)] == [None] * 5


def test_each_way_of_being_wrong_has_its_reason() -> None:
    config = SigningConfig(KEY)
    checker = SignatureChecker(config, wall_clock=lambda: NOW_S)
    good = FrameSigner(config, wall_clock=lambda: NOW_S).sign(_unsigned())
    altered = bytearray(good)
    altered[12] ^= 0x01  # one payload bit
    stale = FrameSigner(config, wall_clock=lambda: NOW_S - 2 * NEW_STREAM_WINDOW_S).sign(_unsigned(system=9))
    assert checker.check(_unsigned()) == "unsigned"
    assert checker.check(FrameSigner(SigningConfig(OTHER_KEY), wall_clock=lambda: NOW_S).sign(_unsigned())) == "bad_signature"
    assert checker.check(bytes(altered)) == "bad_signature"
    assert checker.check(stale) == "replayed"  # a new stream from a minute and more ago: an old recording
    assert checker.check(good) is None
    assert checker.check(good) == "replayed"
    assert checker.report()["rejected"] == {"unsigned": 1, "bad_signature": 2, "replayed": 2}
    assert checker.report()["rejected_by_message"]["unsigned HIL_ACTUATOR_CONTROLS"] == 1


def test_a_forged_frame_cannot_move_a_stream_timestamp() -> None:
    """pymavlink records a new stream's timestamp before comparing the signature; we do not."""
    config = SigningConfig(KEY)
    checker = SignatureChecker(config, wall_clock=lambda: NOW_S)
    far_future = FrameSigner(SigningConfig(OTHER_KEY), wall_clock=lambda: NOW_S + 10**6).sign(_unsigned())
    assert checker.check(far_future) == "bad_signature"
    assert checker.check(FrameSigner(config, wall_clock=lambda: NOW_S).sign(_unsigned())) is None


def test_command_long_is_counted_by_its_command() -> None:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    frame = bytes(mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0).pack(mav))
    checker = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    checker.check(frame)
    assert checker.report()["rejected_by_message"] == {"unsigned COMMAND_LONG/MAV_CMD_SET_MESSAGE_INTERVAL": 1}


class _Pipe:
    """A transport that hands out queued reads and keeps what was sent."""

    url = "test"

    def __init__(self, reads: list[bytes]) -> None:
        self.reads = list(reads)
        self.sent: list[bytes] = []

    def read(self) -> bytes:
        return self.reads.pop(0) if self.reads else b""

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def wait_readable(self, timeout_s: float) -> bool:
        return bool(self.reads)

    def close(self) -> None:
        pass


def test_signed_link_on_a_stream_reassembles_split_frames_and_skips_noise() -> None:
    vehicle = _pymavlink_signer(KEY)
    frames = [bytes(vehicle.attitude_encode(k, 0, 0.01 * k, 0, 0, 0, 0).pack(vehicle)) for k in range(3)]
    stream = b"\x00noise" + frames[0] + _unsigned() + frames[1] + frames[2]
    cut = len(stream) - 7
    link = SignedLink(_Pipe([stream[:cut], stream[cut:]]), SigningConfig(KEY), datagrams=False, wall_clock=lambda: NOW_S)
    parser = mavlink.MAVLink(None)
    received = []
    while data := link.read():
        received += parser.parse_buffer(data) or []
    assert [round(m.pitch, 3) for m in received] == [0.0, 0.01, 0.02]
    assert link.report()["rejected"]["unsigned"] == 1 and link.report()["framing"]["garbage"] == 1
    link.send(_unsigned())
    checker = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    assert checker.check(link.inner.sent[0]) is None


def test_signed_link_keeps_reading_past_rejected_datagrams() -> None:
    vehicle = _pymavlink_signer(KEY)
    good = bytes(vehicle.attitude_encode(1, 0, 0.05, 0, 0, 0, 0).pack(vehicle))
    link = SignedLink(_Pipe([_unsigned()] * 10 + [good]), SigningConfig(KEY), datagrams=True, wall_clock=lambda: NOW_S)
    assert link.read() == good
    assert link.report()["rejected"]["unsigned"] == 10


def test_timestamp_units() -> None:
    assert timestamp_now(1_420_070_401.5) == int(1.5 * TIMESTAMP_UNITS_PER_S)


def test_a_clock_behind_the_vehicle_still_signs_acceptable_timestamps() -> None:
    """A companion that booted without network time: its replies follow the vehicle's timestamps."""
    behind_s = NOW_S - 3600.0
    vehicle = _pymavlink_signer(KEY)
    companion = SignedLink(
        _Pipe([bytes(vehicle.heartbeat_encode(1, 3, 0, 0, 4).pack(vehicle))]),
        SigningConfig(KEY),
        datagrams=True,
        wall_clock=lambda: behind_s,
    )
    assert companion.read()
    companion.send(_unsigned())
    at_vehicle = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    assert at_vehicle.check(companion.inner.sent[0]) is None
    alone = FrameSigner(SigningConfig(KEY), wall_clock=lambda: behind_s).sign(_unsigned(system=254))
    assert at_vehicle.check(alone) == "replayed"  # without the floor it would be an hour-old stream


def test_counted_names_stay_bounded_whatever_ids_a_sender_invents() -> None:
    checker = SignatureChecker(SigningConfig(KEY), wall_clock=lambda: NOW_S)
    mav = mavlink.MAVLink(None, srcSystem=9, srcComponent=9)
    for k in range(50):
        frame = bytearray(_unsigned())
        frame[7:10] = (40000 + k).to_bytes(3, "little")  # ids no dialect defines
        checker.check(bytes(frame))
        checker.check(bytes(mav.command_long_encode(1, 1, 60000 + k, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)))
    assert checker.report()["rejected_by_message"] == {"unsigned unknown id": 50, "unsigned COMMAND_LONG/unknown": 50}


def test_a_passphrase_with_spaces_is_warned_of_since_mavproxy_keys_its_first_word(tmp_path) -> None:
    from autopilot.signing import signing_config

    _, warning = signing_config(key_file=None, passphrase="correct horse battery")
    assert warning is not None and "first word" in warning
    _, warning = signing_config(key_file=None, passphrase="correcthorse")
    assert warning is None
    spaced = tmp_path / "spaced.key"
    spaced.write_text("correct horse battery\n")
    spaced.chmod(0o600)
    _, warning = signing_config(key_file=str(spaced), passphrase=None)
    assert warning is not None and "first word" in warning
    hex_key = tmp_path / "hex.key"
    hex_key.write_text("ab" * 32 + "\n")
    hex_key.chmod(0o600)
    assert signing_config(key_file=str(hex_key), passphrase=None)[1] is None
