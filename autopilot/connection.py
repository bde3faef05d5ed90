"""How the bridge opens its link: who may reach it, reopening after a cable pull, signing.

:func:`open_flight_link` is what ``autopilot fly`` and ``autopilot check``
call. It stacks, from the wire up:

1. :class:`autopilot.link.MavlinkLink` (pymavlink transport),
2. :class:`ReconnectingLink`: when a read fails (a USB serial adapter
   unplugged, a pseudo-terminal closed, a socket error) it closes the
   transport and reopens it with exponential backoff
   (``reconnect_initial_s`` doubling up to ``reconnect_max_s``); meanwhile
   reads return nothing and sends are dropped and counted, so the bridge's
   telemetry goes stale and it fails safe, then re-engages bumplessly when
   telemetry flows again (the bridge's own rule),
3. :class:`autopilot.signing.SignedLink` when a signing key is set.

Exposure (:func:`link_exposure`): a socket that accepts datagrams or
connections from anyone (``udpin:``, ``udp:``, ``tcpin:``) must bind a
loopback address unless ``allow_remote`` is set, and then a warning is
returned for the CLI to print. A client socket (``udpout:``) is bound to
127.0.0.1 when its vehicle is on loopback and is connected to the vehicle's
address, so the kernel drops datagrams from any other sender
(:func:`pin_udp_client`); towards a non-loopback vehicle it is reachable from
that network, which is said too.
"""

from __future__ import annotations

import ipaddress
import socket
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from autopilot.errors import ConfigError, LinkError

#: Schemes whose socket accepts input from any sender.
LISTENING_SCHEMES = ("udpin", "udp", "tcpin")
#: Schemes whose socket talks to one given peer.
CLIENT_SCHEMES = ("udpout", "tcp")


def _host_port(url: str) -> tuple[str, str, int] | None:
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in LISTENING_SCHEMES + CLIENT_SCHEMES:
        return None
    host, _, port = rest.rpartition(":")
    return scheme, host, int(port) if port.isdigit() else 0


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost`` counts; other names do not)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def link_exposure(url: str, *, allow_remote: bool) -> str | None:
    """A warning when the link can be reached from beyond loopback, ``None`` when it cannot.

    Raises :class:`~autopilot.errors.ConfigError` for a listening socket on a
    non-loopback address without ``allow_remote``.
    """
    parsed = _host_port(url)
    if parsed is None:
        return None
    scheme, host, port = parsed
    if is_loopback(host):
        return None
    if scheme in LISTENING_SCHEMES:
        if not allow_remote:
            raise ConfigError(
                f"connect {url!r}: listens on {host or 'every address'}, beyond loopback; allowed: a loopback "
                "address (127.0.0.1), or set allow_remote = true (--allow-remote) to listen on the network"
            )
        return (
            f"WARNING: listening on {host}:{port}, beyond loopback (allow_remote): anyone who can reach this "
            "address can send to the bridge; use MAVLink signing (--signing-key)"
        )
    return (
        f"WARNING: talking to {host}:{port}, beyond loopback: the socket accepts datagrams only from that "
        "address, which can be forged on the network; use MAVLink signing (--signing-key)"
    )


def pin_udp_client(sock: socket.socket, url: str) -> None:
    """Bind a ``udpout:`` socket to 127.0.0.1 (vehicle on loopback) and connect it to the vehicle.

    A connected UDP socket receives only datagrams from that address; an
    unbound one would be bound by the kernel to every interface on first send.
    """
    parsed = _host_port(url)
    if parsed is None or parsed[0] != "udpout":
        return
    _, host, port = parsed
    try:
        address = socket.gethostbyname(host)
        sock.bind(("127.0.0.1" if is_loopback(host) else "0.0.0.0", 0))
        sock.connect((address, port))
    except OSError as exc:
        raise LinkError(f"cannot set up {url!r}: {exc.strerror or exc}") from exc


class ReconnectingLink:
    """A link that reopens its transport after a failed read, with exponential backoff.

    ``open_transport()`` returns a new transport (``read``, ``send``,
    ``wait_readable``, ``close``, ``url`` and a ``read_errors`` counter) or
    raises :class:`~autopilot.errors.LinkError`. The first open happens in
    the constructor and its error is raised (a wrong device is refused at
    start); later failures are retried. ``clock`` and ``sleep`` are in
    seconds (injected for tests).
    """

    def __init__(
        self,
        open_transport: Callable[[], Any],
        *,
        reconnect_initial_s: float = 0.1,
        reconnect_max_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._open = open_transport
        self._initial_s = reconnect_initial_s
        self._max_s = reconnect_max_s
        self._clock = clock
        self._sleep = sleep
        self._link: Any = open_transport()
        self.url: str = self._link.url
        self._backoff_s = reconnect_initial_s
        self._next_try = 0.0
        self.losses = 0
        self.reopens = 0
        self.failed_opens = 0
        self.dropped_sends = 0
        self.last_error: str | None = None

    @property
    def connected(self) -> bool:
        return self._link is not None

    def _lose(self) -> None:
        link, self._link = self._link, None
        self.losses += 1
        try:
            link.close()
        except (OSError, LinkError):
            pass
        self._backoff_s = self._initial_s
        self._next_try = self._clock() + self._backoff_s

    def _ensure(self) -> Any:
        if self._link is not None:
            return self._link
        now = self._clock()
        if now < self._next_try:
            return None
        try:
            self._link = self._open()
        except LinkError as exc:
            self.failed_opens += 1
            self.last_error = str(exc)
            self._backoff_s = min(2.0 * self._backoff_s, self._max_s)
            self._next_try = now + self._backoff_s
            return None
        self.reopens += 1
        return self._link

    @property
    def last_read_age_ns(self) -> int:
        """The transport's age of the last datagram read (0 when unknown or closed)."""
        return getattr(self._link, "last_read_age_ns", 0) if self._link is not None else 0

    def read(self) -> bytes:
        link = self._ensure()
        if link is None:
            return b""
        errors = link.read_errors
        data = link.read()
        if link.read_errors != errors:
            self._lose()
            return b""
        return data

    def wait_readable(self, timeout_s: float) -> bool:
        link = self._ensure()
        if link is None:
            self._sleep(max(0.0, min(timeout_s, self._next_try - self._clock())))
            return self._ensure() is not None
        return link.wait_readable(timeout_s)

    def send(self, data: bytes) -> None:
        link = self._ensure()
        if link is None:
            self.dropped_sends += 1
            return
        link.send(data)

    def report(self) -> dict[str, Any]:
        return {
            "losses": self.losses,
            "reopens": self.reopens,
            "failed_opens": self.failed_opens,
            "dropped_sends": self.dropped_sends,
            "connected": self.connected,
        }

    def close(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self) -> ReconnectingLink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_flight_link(
    url: str,
    *,
    source_system: int,
    source_component: int,
    signing: Any = None,
    reconnect_initial_s: float = 0.1,
    reconnect_max_s: float = 2.0,
) -> Any:
    """The bridge's link to ``url``: transport, reopened on failure, signed when ``signing`` is set.

    ``signing`` is a :class:`hil.signing.SigningConfig` or ``None``. The
    exposure check (:func:`link_exposure`) is the caller's, before this.
    """
    from autopilot.link import MavlinkLink, split_serial

    def transport() -> MavlinkLink:
        return MavlinkLink(url, source_system=source_system, source_component=source_component)

    link: Any = ReconnectingLink(
        transport, reconnect_initial_s=reconnect_initial_s, reconnect_max_s=reconnect_max_s
    )
    if signing is not None:
        from autopilot.signing import SignedLink

        datagrams = split_serial(url) is None and url.startswith(("udpin:", "udpout:", "udp:"))
        link = SignedLink(link, signing, datagrams=datagrams)
    return link


def open_config_link(config: Any, *, signing: Any = None) -> Any:
    """:func:`open_flight_link` to ``config.connect`` with the identity and reconnect bound of a
    :class:`autopilot.config.FlyConfig`: the one way ``autopilot fly`` and ``autopilot check`` open it."""
    return open_flight_link(
        config.connect,
        source_system=config.source_system,
        source_component=config.source_component,
        signing=signing,
        reconnect_max_s=config.reconnect_max_s,
    )


def link_report(link: Any) -> dict[str, Any]:
    """Counters of the layers of a link from :func:`open_flight_link`: ``signing`` and ``reconnect``."""
    from autopilot.signing import SignedLink

    report: dict[str, Any] = {}
    if isinstance(link, SignedLink):
        report["signing"] = link.report()
        link = link.inner
    if isinstance(link, ReconnectingLink):
        report["reconnect"] = link.report()
    return report
