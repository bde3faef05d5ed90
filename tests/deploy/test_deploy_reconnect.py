"""``ReconnectingLink``: backoff between reopen attempts, what happens while the link is down.

A fake transport stands in for the device here (the real thing, a serial
link through a pseudo-terminal, is ``test_deploy_serial.py``); the clock and
the sleep are injected so the backoff is checked exactly.
"""

from __future__ import annotations

import itertools

import pytest

from autopilot.connection import ReconnectingLink
from autopilot.errors import LinkError


class _Transport:
    url = "fake"

    def __init__(self) -> None:
        self.read_errors = 0
        self.fail_next_read = False
        self.sent: list[bytes] = []
        self.closed = False

    def read(self) -> bytes:
        if self.fail_next_read:
            self.read_errors += 1
            return b""
        return b"frame"

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def wait_readable(self, timeout_s: float) -> bool:
        return True

    def close(self) -> None:
        self.closed = True


class _World:
    """Fake clock and device: ``present`` says whether opening succeeds."""

    def __init__(self) -> None:
        self.now = 0.0
        self.present = True
        self.opened: list[_Transport] = []
        self.attempts: list[float] = []
        self.slept: list[float] = []

    def open(self) -> _Transport:
        self.attempts.append(self.now)
        if not self.present:
            raise LinkError("cannot open 'fake': No such file or directory")
        transport = _Transport()
        self.opened.append(transport)
        return transport

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def test_backoff_doubles_up_to_its_limit_and_the_link_comes_back() -> None:
    world = _World()
    link = ReconnectingLink(world.open, reconnect_initial_s=0.1, reconnect_max_s=0.5, clock=lambda: world.now, sleep=world.sleep)
    assert link.read() == b"frame"
    world.opened[0].fail_next_read = True
    world.present = False
    assert link.read() == b""  # the failed read: transport closed, link down
    assert world.opened[0].closed and not link.connected
    link.send(b"command")
    assert link.dropped_sends == 1
    for _ in range(40):
        link.wait_readable(0.05)
    world.present = True
    for _ in range(20):
        link.wait_readable(0.05)
    retries = world.attempts[1:]
    gaps = [round(b - a, 6) for a, b in itertools.pairwise(retries)]
    assert retries[0] == pytest.approx(0.1)
    assert gaps[:3] == [0.2, 0.4, 0.5] and set(gaps[3:]) == {0.5}
    assert link.connected and link.reopens == 1 and link.losses == 1 and link.failed_opens == len(retries) - 1
    link.send(b"command")
    assert world.opened[-1].sent == [b"command"]
    assert max(world.slept) <= 0.05 + 1e-12  # never sleeps longer than asked


def test_the_first_open_is_not_retried() -> None:
    world = _World()
    world.present = False
    with pytest.raises(LinkError, match="cannot open"):
        ReconnectingLink(world.open, clock=lambda: world.now, sleep=world.sleep)
