"""The kernel's receive stamps on the bridge's UDP link, and the loop's arrival times built from them.

Over real UDP on 127.0.0.1: a datagram left waiting ~50 ms before the read
reports an age of at least 40 ms (``MavlinkLink.last_read_age_ns``) on a
``udpin:`` and a ``udpout:`` link, and the link still answers its peer
(pymavlink's client bookkeeping survives the ``recvmsg`` read). The
reconnecting and signing wrappers pass the age on, and ``LoopLink.drain`` stamps
each read ``clock() - age``. The waits are the only timing here; the bounds
checked follow from them (a datagram cannot be younger than the sleep since
it was sent), not from how fast anything runs.
"""

from __future__ import annotations

import socket
import time

import pytest

from autopilot import receive_stamps
from autopilot.bridge import Bridge
from autopilot.config import FlyConfig
from autopilot.connection import ReconnectingLink
from autopilot.link import MavlinkLink
from autopilot.loop_link import TOPIC_IN, LoopLink
from autopilot.scenario import parse_scenario_toml
from autopilot.signing import SignedLink
from hil.mavlink.signing import FrameSigner, SigningConfig

WAIT_S = 0.05
#: A datagram that waited WAIT_S is at least this old (the sleep is not shorter than asked).
MIN_AGE_NS = 40_000_000
#: And younger than this (nothing here waits that long).
MAX_AGE_NS = 5_000_000_000
KEY = bytes(range(1, 33))
NOW_NS = 7_000_000_000_000


@pytest.fixture(scope="module")
def stamps():
    """Skip without kernel receive stamps; else hold a stamping socket open while the module runs.

    Linux switches receive stamping on for the whole system through deferred
    work when the first socket asks for it (about 0.3 ms on this VM) and off
    again when the last one closes; a datagram that arrives before that is
    stamped when it is read (an age of a few µs). Holding one stamping socket
    open, and waiting until its own datagram comes back with its true age,
    keeps each test's link stamping from its first datagram.
    """
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if not receive_stamps.enable(probe):
            pytest.skip("receive_stamps.enable returned False: no SO_TIMESTAMPNS kernel receive stamps on this platform")
        probe.bind(("127.0.0.1", 0))
        probe.setblocking(False)
        for _ in range(100):
            probe.sendto(b"probe", probe.getsockname())
            time.sleep(0.005)
            if receive_stamps.receive(probe, 16)[2] >= 4_000_000:
                break
        yield
    finally:
        probe.close()


@pytest.fixture
def peer():
    """A vehicle-side UDP socket on 127.0.0.1 (any free port)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def _read(link, timeout_s: float = 2.0) -> bytes:
    """The next non-empty read (loopback delivers at once; bounded anyway)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        data = link.read()
        if data:
            return data
        time.sleep(0.001)
    return b""


def test_udpin_read_reports_each_datagrams_age_and_answers_the_sender(stamps, free_udp_port, peer, vehicle_encoder):
    encoder = vehicle_encoder()
    first, second = encoder.heartbeat(), encoder.vfr_hud(201.0)
    with MavlinkLink(f"udpin:127.0.0.1:{free_udp_port}") as link:
        peer.sendto(first, ("127.0.0.1", free_udp_port))
        time.sleep(WAIT_S)
        peer.sendto(second, ("127.0.0.1", free_udp_port))
        time.sleep(WAIT_S)
        assert _read(link) == first
        first_age = link.last_read_age_ns
        assert _read(link) == second
        second_age = link.last_read_age_ns
        assert link.bytes_in == len(first) + len(second)
        link.send(b"answer")  # udpin answers whoever sent: pymavlink's clients, kept by the stamped read
        answer, address = peer.recvfrom(64)
    assert 2 * MIN_AGE_NS <= first_age < MAX_AGE_NS
    assert MIN_AGE_NS <= second_age < first_age  # each datagram its own stamp
    assert answer == b"answer" and address == ("127.0.0.1", free_udp_port)


def test_udpout_read_is_stamped_and_the_link_still_sends(stamps, peer, vehicle_encoder):
    port = peer.getsockname()[1]
    frame = vehicle_encoder().heartbeat()
    with MavlinkLink(f"udpout:127.0.0.1:{port}") as link:
        link.send(b"hello")
        hello, link_address = peer.recvfrom(64)
        peer.sendto(frame, link_address)
        time.sleep(WAIT_S)
        assert _read(link) == frame
        age = link.last_read_age_ns
        link.send(b"after")
        after, _ = peer.recvfrom(64)
    assert hello == b"hello" and after == b"after"
    assert MIN_AGE_NS <= age < MAX_AGE_NS


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_tcp_reads_have_no_age(vehicle_encoder):
    port = _free_tcp_port()
    frame = vehicle_encoder().heartbeat()
    with MavlinkLink(f"tcpin:127.0.0.1:{port}") as link, socket.create_connection(("127.0.0.1", port), timeout=2.0) as client:
        link.read()  # accepts the connection
        client.sendall(frame)
        time.sleep(WAIT_S)
        assert _read(link) == frame
    assert link.last_read_age_ns == 0  # a stream has no per-datagram stamp: the loop stamps at the read


class _FailingTransport:
    url = "fake:"

    def __init__(self) -> None:
        self.read_errors = 0
        self.last_read_age_ns = 123_456

    def read(self) -> bytes:
        self.read_errors += 1
        return b""

    def close(self) -> None:
        pass


def test_reconnecting_link_passes_the_age_on_and_reports_none_when_lost(stamps, free_udp_port, peer, vehicle_encoder):
    frame = vehicle_encoder().heartbeat()
    with MavlinkLink(f"udpin:127.0.0.1:{free_udp_port}") as inner:
        link = ReconnectingLink(lambda: inner)
        peer.sendto(frame, ("127.0.0.1", free_udp_port))
        time.sleep(WAIT_S)
        assert _read(link) == frame
        assert link.last_read_age_ns == inner.last_read_age_ns
        assert MIN_AGE_NS <= link.last_read_age_ns < MAX_AGE_NS
    lost = ReconnectingLink(_FailingTransport, clock=lambda: 0.0, sleep=lambda _s: None)
    assert lost.last_read_age_ns == 123_456
    assert lost.read() == b"" and not lost.connected
    assert lost.last_read_age_ns == 0


class _AgelessLink:
    url = "fake:"

    def read(self) -> bytes:
        return b""


def test_signed_link_passes_the_age_on(stamps, free_udp_port, peer, vehicle_encoder):
    signed_frame = FrameSigner(SigningConfig(KEY)).sign(vehicle_encoder().heartbeat())
    with MavlinkLink(f"udpin:127.0.0.1:{free_udp_port}") as inner:
        link = SignedLink(inner, SigningConfig(KEY), datagrams=True)
        peer.sendto(signed_frame, ("127.0.0.1", free_udp_port))
        time.sleep(WAIT_S)
        assert _read(link) == signed_frame
        assert link.last_read_age_ns == inner.last_read_age_ns
        assert MIN_AGE_NS <= link.last_read_age_ns < MAX_AGE_NS
    assert SignedLink(_AgelessLink(), SigningConfig(KEY), datagrams=True).last_read_age_ns == 0


# -- the loop's arrival stamps (LoopLink.drain) ------------------------------------------------------


class _Recorder:
    """Keeps every raw record (a test double of the recorder port)."""

    def __init__(self) -> None:
        self.raw: list[tuple[str, int, bytes]] = []

    def record(self, topic, mono_ns, payload) -> None:
        del topic, mono_ns, payload

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        self.raw.append((topic, mono_ns, data))


class _QueuedLink:
    """Hands out ``(data, age_ns)`` pairs; ``last_read_age_ns`` is the last one's age."""

    def __init__(self, reads: list[tuple[bytes, int]]) -> None:
        self._reads = list(reads)
        self.last_read_age_ns = 0

    def read(self) -> bytes:
        if not self._reads:
            return b""
        data, self.last_read_age_ns = self._reads.pop(0)
        return data


class _PlainLink:
    """A link that knows no ages (a serial-like double)."""

    def __init__(self, reads: list[bytes]) -> None:
        self._reads = list(reads)

    def read(self) -> bytes:
        return self._reads.pop(0) if self._reads else b""


def _bridge(paper) -> Bridge:
    return Bridge(paper.controller, parse_scenario_toml('name = "still"\nduration_s = 10.0\n', source="test"), FlyConfig())


def test_drain_stamps_each_read_now_minus_its_age(paper, vehicle_encoder):
    encoder = vehicle_encoder()
    reads = [(encoder.heartbeat(), 3_000_000), (encoder.hil_state(20_000, 201.0, 0.04), 250_000), (encoder.vfr_hud(201.0), 0)]
    bridge, recorder = _bridge(paper), _Recorder()
    io = LoopLink(bridge, _QueuedLink(reads), recorder, lambda: NOW_NS)
    assert io.drain() == 3
    assert recorder.raw == [(TOPIC_IN, NOW_NS - age, data) for data, age in reads]
    assert bridge.frame_arrival_mono_ns == NOW_NS - 250_000  # what the bridge itself took as the arrival
    assert bridge.vehicle_seen


def test_a_read_after_a_tick_never_counts_as_arrived_before_it(paper, vehicle_encoder):
    # Replay feeds a packet to the first tick whose snapshot is at or after its arrival: a packet the flight
    # read after a tick's snapshot must not be stamped before that snapshot, whatever its kernel age says.
    encoder = vehicle_encoder()
    reads = [(encoder.vfr_hud(201.0), 2_000_000), (encoder.vfr_hud(201.5), 10)]
    recorder = _Recorder()
    io = LoopLink(_bridge(paper), _QueuedLink(reads), recorder, lambda: NOW_NS)
    io.floor_ns = NOW_NS - 1_000_000 + 1  # a tick's snapshot was taken 1 ms ago
    assert io.drain() == 2
    assert [t for _, t, _ in recorder.raw] == [NOW_NS - 1_000_000 + 1, NOW_NS - 10]


def test_drain_of_a_link_without_ages_stamps_at_the_read(paper, vehicle_encoder):
    frames = [vehicle_encoder().hil_state(20_000, 201.0, 0.04)]
    bridge, recorder = _bridge(paper), _Recorder()
    assert LoopLink(bridge, _PlainLink(frames), recorder, lambda: NOW_NS).drain() == 1
    assert recorder.raw == [(TOPIC_IN, NOW_NS, frames[0])]
    assert bridge.frame_arrival_mono_ns == NOW_NS


def test_drain_over_udp_stamps_the_arrival_not_the_read(stamps, paper, free_udp_port, peer, vehicle_encoder):
    frame = vehicle_encoder().hil_state(20_000, 201.0, 0.04)
    bridge, recorder = _bridge(paper), _Recorder()
    with MavlinkLink(f"udpin:127.0.0.1:{free_udp_port}") as link:
        io = LoopLink(bridge, link, recorder, time.monotonic_ns)
        before_send = time.monotonic_ns()
        peer.sendto(frame, ("127.0.0.1", free_udp_port))
        time.sleep(WAIT_S)
        read_from = time.monotonic_ns()
        deadline = time.monotonic() + 2.0
        while not recorder.raw and time.monotonic() < deadline:
            io.drain()
    assert [data for _, _, data in recorder.raw] == [frame]
    arrival = recorder.raw[0][1]
    # the kernel stamped it after it was sent (1 ms for the two clocks' readings) and before the read began
    assert before_send - 1_000_000 <= arrival < read_from
    assert bridge.frame_arrival_mono_ns == arrival
