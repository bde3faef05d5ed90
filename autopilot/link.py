"""The MAVLink link: raw bytes in and out over a pymavlink connection.

Only transport lives here: the bytes are parsed by the bridge's own
pymavlink codec (:mod:`autopilot.bridge`), the same one replay uses.
Connection strings are pymavlink's:

* ``udpin:HOST:PORT`` listen for the vehicle (answers go to whoever sent),
* ``udpout:HOST:PORT`` send to a vehicle listening there (bound to loopback for a
  loopback vehicle and connected to it: :func:`autopilot.exposure.pin_udp_client`);
  pymavlink's ``udp:`` is the same as ``udpin:``,
* ``tcp:HOST:PORT`` connect, ``tcpin:HOST:PORT`` accept,
* a serial device with a baud rate: ``/dev/ttyUSB0:57600`` (``,57600`` also
  accepted; needs the ``pyserial`` package).

Reads never block (:meth:`MavlinkLink.read` returns ``b""`` when nothing is
waiting); :meth:`MavlinkLink.wait_readable` blocks up to a timeout on the
socket with ``select`` (microsecond timeouts, unlike epoll's milliseconds).
On UDP the kernel stamps each datagram as it arrives
(:mod:`autopilot.receive_stamps`): after a read, ``last_read_age_ns`` is how
long before it the datagram came (0 when unknown: serial, TCP, or a kernel
without the stamps), so the loop's arrival times are the arrivals, not its
reads.
"""

from __future__ import annotations

import select
import socket
import time
from types import TracebackType
from typing import Any

from autopilot import receive_stamps
from autopilot.errors import LinkError
from autopilot.exposure import pin_udp_client

_SOCKET_SCHEMES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")
_DATAGRAM_SCHEMES = ("udpin:", "udpout:", "udp:")
_READ_BYTES = 65535


def split_serial(url: str) -> tuple[str, int] | None:
    """``(device, baud)`` for a serial connection string, ``None`` for a socket one."""
    if url.startswith(_SOCKET_SCHEMES):
        return None
    for sep in (",", ":"):
        device, found, baud = url.rpartition(sep)
        if found and baud.isdigit() and device:
            return device, int(baud)
    raise LinkError(
        f"connection string {url!r}: allowed: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT, or a serial device with a baud rate such as /dev/ttyUSB0:57600"
    )


def delivers_datagrams(url: str | None) -> bool:
    """Whether a link to ``url`` delivers whole datagrams, one per read (UDP; ``None``, the built-in simulator,
    is UDP too), rather than a byte stream in which a frame may span reads (serial, TCP)."""
    return url is None or url.startswith(_DATAGRAM_SCHEMES)


def check_url(url: str) -> None:
    """Refuse a malformed connection string before anything is opened."""
    serial = split_serial(url)
    if serial is not None:
        return
    scheme, _, rest = url.partition(":")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LinkError(f"connection string {url!r}: expected {scheme}:HOST:PORT with a port from 1 to 65535")


class MavlinkLink:
    """An open MAVLink connection carrying raw frames (a context manager)."""

    def __init__(self, url: str, *, source_system: int = 255, source_component: int = 191) -> None:
        check_url(url)
        from pymavlink import mavutil

        self.url = url
        serial = split_serial(url)
        try:
            if serial is None:
                self._conn: Any = mavutil.mavlink_connection(
                    url, source_system=source_system, source_component=source_component
                )
            else:
                self._conn = mavutil.mavlink_connection(
                    serial[0], baud=serial[1], source_system=source_system, source_component=source_component
                )
        except ModuleNotFoundError as exc:
            raise LinkError(f"cannot open {url!r}: serial links need the pyserial package ({exc})") from exc
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url!r}: {exc}") from exc
        if serial is None:
            pin_udp_client(self._conn.port, url)
        self._fd = self._conn.fd if getattr(self._conn, "fd", None) is not None else None
        port = getattr(self._conn, "port", None)
        udp = serial is None and isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM
        self._udp: socket.socket | None = port if udp and receive_stamps.enable(port) else None
        #: Whether each read is one whole datagram (:func:`delivers_datagrams`); the bridge parses by it.
        self.delivers_datagrams = delivers_datagrams(url)
        #: Nanoseconds from the kernel's receipt of the last datagram read to the read (0: unknown).
        self.last_read_age_ns = 0
        self.read_errors = 0
        self.bytes_in = 0
        self.bytes_out = 0

    def read(self) -> bytes:
        """One non-blocking read: a UDP datagram, or whatever a stream has waiting (``b""`` if nothing)."""
        if self._udp is not None:
            return self._read_stamped(self._udp)
        try:
            data = self._conn.recv(_READ_BYTES)
        except OSError:
            self.read_errors += 1
            return b""
        if not data:
            return b""
        self.bytes_in += len(data)
        return bytes(data)

    def _read_stamped(self, sock: socket.socket) -> bytes:
        """A UDP read through ``recvmsg`` with the kernel's stamp, keeping pymavlink's peer bookkeeping."""
        try:
            data, address, self.last_read_age_ns = receive_stamps.receive(sock, _READ_BYTES)
        except (BlockingIOError, ConnectionRefusedError):
            return b""  # nothing waiting; or an ICMP "port unreachable" from a vehicle not up yet (as pymavlink)
        except OSError:
            self.read_errors += 1
            return b""
        conn = self._conn
        if conn.udp_server:  # udpin: answers go to whoever sent (pymavlink's mavudp.recv does the same)
            conn.clients.add(address)
            conn.clients_last_alive[address] = time.time()
        elif conn.broadcast:
            conn.last_address = address
        if not data:
            return b""
        self.bytes_in += len(data)
        return data

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until the link has data or ``timeout_s`` passed; ``True`` when readable."""
        if self._fd is None:
            return True
        try:
            readable, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(readable)

    def send(self, data: bytes) -> None:
        """Send one frame; a transport error drops it and never raises (the loop must go on)."""
        try:
            self._conn.write(data)
        except OSError:
            return
        self.bytes_out += len(data)

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
