"""Lockstep frames on the wire: one datagram per frame by default, per message on request; the answer spin."""

from __future__ import annotations

import socket
from collections import Counter

import pytest

from hil.mavlink.frames import Encoder, FrameParser
from hil.sim import SimConfig, run_simulator_thread
from hil.sim.errors import SimError

FRAME_END = "HIL_STATE_QUATERNION"


def _datagrams_of_frames(config: SimConfig, frames: int) -> list[list[str]]:
    """Message types of each datagram received while flying ``frames`` lockstep frames with trim answers."""
    encoder = Encoder(system_id=255, component_id=191)
    parser = FrameParser(Counter())
    out: list[list[str]] = []
    with run_simulator_thread(config) as sim, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        sock.sendto(encoder.pack(encoder.mav.heartbeat_encode(18, 8, 0, 0, 0)), ("127.0.0.1", sim.port))
        seen = 0
        while seen < frames:
            messages = parser.parse(sock.recv(65535))
            out.append([m.get_type() for m in messages])
            for msg in messages:
                if msg.get_type() == FRAME_END:
                    seen += 1
                    answer = encoder.mav.hil_actuator_controls_encode(msg.time_usec, [0.0] * 16, 0, 1)
                    sock.sendto(encoder.pack(answer), ("127.0.0.1", sim.port))
    assert not parser.rejected
    return out


def test_a_lockstep_frame_is_one_datagram_by_default():
    datagrams = _datagrams_of_frames(SimConfig(lockstep=True, lockstep_timeout_s=5.0), 20)
    assert len(datagrams) == 20
    for types in datagrams:
        assert types[-1] == FRAME_END and types.count(FRAME_END) == 1
    assert max(len(types) for types in datagrams) >= 3  # ATTITUDE, VFR_HUD, ... then the frame end


def test_no_packing_sends_one_message_per_datagram_also_in_lockstep():
    config = SimConfig(lockstep=True, lockstep_timeout_s=5.0, pack_frames=False, lockstep_spin_s=0.0)
    datagrams = _datagrams_of_frames(config, 20)
    assert all(len(types) == 1 for types in datagrams)
    assert sum(types == [FRAME_END] for types in datagrams) == 20
    assert len(datagrams) > 40


def test_packing_default_follows_the_clock():
    assert SimConfig(lockstep=True).packs_frames
    assert not SimConfig(lockstep=False).packs_frames
    assert SimConfig(lockstep=False, pack_frames=True).packs_frames
    assert not SimConfig(lockstep=True, pack_frames=False).packs_frames


@pytest.mark.parametrize(
    ("field", "value"),
    [("lockstep_spin_s", -0.001), ("lockstep_spin_s", 0.5), ("lockstep_spin_s", "fast"), ("pack_frames", "yes")],
)
def test_bad_packing_or_spin_settings_are_refused(field, value):
    with pytest.raises(SimError, match=field):
        SimConfig(lockstep=True, **{field: value})
