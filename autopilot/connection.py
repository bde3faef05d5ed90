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

Who may reach the link is :mod:`autopilot.exposure`'s rule.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from autopilot.errors import LinkError
from autopilot.link import MavlinkLink, delivers_datagrams
from autopilot.signing import SignedLink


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
        #: Whether each read is one whole datagram (:func:`autopilot.link.delivers_datagrams` of ``url``).
        self.delivers_datagrams = delivers_datagrams(self.url)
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

    ``signing`` is a :class:`hil.mavlink.signing.SigningConfig` or ``None``. The
    exposure check (:func:`link_exposure`) is the caller's, before this.
    """
    def transport() -> MavlinkLink:
        return MavlinkLink(url, source_system=source_system, source_component=source_component)

    link: Any = ReconnectingLink(
        transport, reconnect_initial_s=reconnect_initial_s, reconnect_max_s=reconnect_max_s
    )
    if signing is not None:
        link = SignedLink(link, signing, datagrams=link.delivers_datagrams)
    return link


def open_config_link(config: Any, *, signing: Any = None) -> Any:
    """:func:`open_flight_link` to ``config.link.connect`` with the identity and reconnect bound of a
    :class:`autopilot.config.FlyConfig`: the one way ``autopilot fly`` and ``autopilot check`` open it."""
    return open_flight_link(
        config.link.connect,
        source_system=config.link.source_system,
        source_component=config.link.source_component,
        signing=signing,
        reconnect_max_s=config.link.reconnect_max_s,
    )


def link_report(link: Any) -> dict[str, Any]:
    """Counters of the layers of a link from :func:`open_flight_link`: ``signing`` and ``reconnect``."""
    report: dict[str, Any] = {}
    if isinstance(link, SignedLink):
        report["signing"] = link.report()
        link = link.inner
    if isinstance(link, ReconnectingLink):
        report["reconnect"] = link.report()
    return report
