"""Who may reach the bridge's link: loopback unless allowed, client sockets pinned.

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
