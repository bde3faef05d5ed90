"""The simulator's UDP socket: binding, the peers it answers, flood control.

A *peer* is whoever sent the simulator valid MAVLink; peers silent for
:data:`PEER_EXPIRY_S` are forgotten and at most :data:`MAX_PEERS` are kept.
Fixed peers (the configuration's ``out`` addresses) are peers from the start
and are never forgotten, so the simulator can send first.
Every datagram is charged to a token bucket (``flood_packets_per_s``, burst
``flood_burst_packets``) by its size in :data:`FRAME_BUDGET_BYTES`; what the
bucket refuses is counted as ``flood`` and dropped unread.
"""

from __future__ import annotations

import socket
from collections import Counter
from collections.abc import Callable, Iterator

from hil.sim.errors import SimError

#: Peers not heard from for this many wall-clock seconds are dropped.
PEER_EXPIRY_S = 10.0
#: At most this many peers get telemetry.
MAX_PEERS = 16
#: Datagrams read per pass before the physics gets its turn again.
MAX_DATAGRAMS_PER_PASS = 512
#: Flood accounting unit: the longest MAVLink 2 frame (signed, 255-byte payload).
FRAME_BUDGET_BYTES = 280
RECEIVE_BUFFER_BYTES = 1 << 20
MAX_DATAGRAM_BYTES = 65535

Address = tuple[str, int]


class UdpPort:
    """One non-blocking UDP socket and the peers it serves.

    ``counters`` gets ``datagrams_in``, ``datagrams_out`` and ``send_errors``;
    ``rejected`` gets ``flood``. ``clock`` is the monotonic clock in seconds.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        flood_packets_per_s: float,
        flood_burst_packets: int,
        counters: Counter[str],
        rejected: Counter[str],
        clock: Callable[[], float],
        fixed_peers: tuple[Address, ...] = (),
    ) -> None:
        self.host = host
        self.requested_port = port
        self.sock: socket.socket | None = None
        self.fixed_peers = tuple(fixed_peers)
        self.peers: dict[Address, float] = dict.fromkeys(self.fixed_peers, float("inf"))
        self._counters = counters
        self._rejected = rejected
        self._clock = clock
        self._rate = flood_packets_per_s
        self._burst = float(flood_burst_packets)
        self._tokens = self._burst
        self._tokens_at = clock()
        self._last_expiry = clock()

    def open(self) -> None:
        """Bind ``host:port`` (port 0 = any free one); idempotent."""
        if self.sock is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            sock.bind((self.host, self.requested_port))
        except OSError as exc:
            sock.close()
            raise SimError(f"cannot bind udp:{self.host}:{self.requested_port}: {exc.strerror}") from exc
        sock.setblocking(False)
        self.sock = sock

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def bound(self) -> socket.socket:
        """The open socket; :class:`SimError` when it is not open."""
        if self.sock is None:
            raise SimError("the simulator is not open (use it as a context manager or call open())")
        return self.sock

    @property
    def port(self) -> int:
        """The bound UDP port."""
        return int(self.bound().getsockname()[1])

    def send_to_peers(self, packets: list[bytes]) -> None:
        """Send each packet to every peer, counting datagrams and failures."""
        sock = self.sock
        for address in list(self.peers):
            for packet in packets:
                try:
                    sock.sendto(packet, address)
                    self._counters["datagrams_out"] += 1
                except OSError:
                    self._counters["send_errors"] += 1

    def datagrams(self, now: float) -> Iterator[tuple[bytes, Address]]:
        """The datagrams waiting now (at most :data:`MAX_DATAGRAMS_PER_PASS`), flood-checked.

        Peers silent too long are forgotten first, once a second.
        """
        if now - self._last_expiry >= 1.0:
            self._expire_peers(now)
            self._last_expiry = now
        sock = self.sock
        for _ in range(MAX_DATAGRAMS_PER_PASS):
            try:
                data, address = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._counters["send_errors"] += 1
                return
            self._counters["datagrams_in"] += 1
            if self._flood_allows(now, len(data)):
                yield data, address

    def touch_peer(self, address: Address, now: float) -> None:
        """Remember ``address`` as a peer heard from at ``now`` (while there is room)."""
        if address in self.fixed_peers:
            return
        if address in self.peers or len(self.peers) < MAX_PEERS:
            self.peers[address] = now

    def _expire_peers(self, now: float) -> None:
        for address, seen in list(self.peers.items()):
            if now - seen > PEER_EXPIRY_S:
                del self.peers[address]

    def _flood_allows(self, now: float, size: int) -> bool:
        """Token bucket; a datagram costs one token per started :data:`FRAME_BUDGET_BYTES`."""
        self._tokens = min(self._burst, self._tokens + (now - self._tokens_at) * self._rate)
        self._tokens_at = now
        cost = max(1, -(-size // FRAME_BUDGET_BYTES))
        if self._tokens < cost:
            self._rejected["flood"] += 1
            return False
        self._tokens -= cost
        return True
