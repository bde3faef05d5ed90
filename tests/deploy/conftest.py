"""Fixtures of the deployment tests: a controller file, a real simulator, relays that watch or carry the bytes.

* ``UdpTap``: a UDP relay on 127.0.0.1 between a client and the simulator that
  keeps every datagram the client sent (to see what ``autopilot check`` sends).
* ``PtyVehicle``: the simulator behind a pseudo-terminal, as a flight
  controller behind a serial port. The bridge opens a stable path (a symlink
  to the pty's slave); ``pull()`` closes the pty like a cable pull (the
  bridge's reads fail with EIO and the path disappears), ``plug()`` makes a
  new pty and points the path at it.

The folder is put on ``sys.path`` so the tests can import ``unit_file``.
"""

from __future__ import annotations

import json
import os
import select
import socket
import sys
import threading
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from autopilot.cli import main


@pytest.fixture(scope="session")
def controller_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("deploy-controller") / "controller.json"
    assert main(["design", "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="session")
def controller_sha256(controller_file) -> str:
    return json.loads(controller_file.read_text(encoding="utf-8"))["sha256"]


class UdpTap:
    """Relays datagrams client <-> simulator on 127.0.0.1 and keeps those from the client."""

    def __init__(self, sim_port: int) -> None:
        self.sim = ("127.0.0.1", sim_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.from_client: list[bytes] = []
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in readable:
                data, address = sock.recvfrom(65535)
                if sock is self.front:
                    self._client = address
                    self.from_client.append(data)
                    self.back.sendto(data, self.sim)
                elif self._client is not None:
                    self.front.sendto(data, self._client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.front.close()
        self.back.close()


@pytest.fixture
def udp_tap() -> Iterator[type[UdpTap]]:
    taps: list[UdpTap] = []

    def make(sim_port: int) -> UdpTap:
        tap = UdpTap(sim_port)
        taps.append(tap)
        return tap

    yield make  # type: ignore[misc]
    for tap in taps:
        tap.close()


class PtyVehicle:
    """The simulator's UDP socket carried over a pseudo-terminal at a stable path."""

    def __init__(self, sim_port: int, path: Path) -> None:
        self.sim = ("127.0.0.1", sim_port)
        self.path = path
        self.plugs = 0
        self._thread: threading.Thread | None = None
        self.plug()

    def plug(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: bytes pass unchanged
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("127.0.0.1", 0))
        tmp = self.path.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(self._slave))
        tmp.replace(self.path)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(self._master, self._udp, self._stop), daemon=True)
        self._thread.start()
        self.plugs += 1

    def _run(self, master: int, udp: socket.socket, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                readable, _, _ = select.select([master, udp], [], [], 0.05)
                if master in readable:
                    udp.sendto(os.read(master, 65535), self.sim)
                if udp in readable:
                    os.write(master, udp.recv(65535))
            except OSError:
                if stop.wait(0.05):
                    return

    def pull(self) -> None:
        """Unplug: stop carrying, close both ends (the bridge's open slave sees a hang-up), remove the path."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        for fd in (self._master, self._slave):
            os.close(fd)
        self._udp.close()
        self.path.unlink(missing_ok=True)

    def close(self) -> None:
        if not self._stop.is_set():
            self.pull()


@pytest.fixture
def pty_vehicle(tmp_path) -> Iterator[type[PtyVehicle]]:
    made: list[PtyVehicle] = []

    def make(sim_port: int) -> PtyVehicle:
        vehicle = PtyVehicle(sim_port, tmp_path / "ttyFC")
        made.append(vehicle)
        return vehicle

    yield make  # type: ignore[misc]
    for vehicle in made:
        vehicle.close()
