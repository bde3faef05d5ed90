"""Fixtures of the autopilot tests: the paper's controller and a vehicle's packets.

``paper_controller`` is the real design of the paper's aircraft at 50 Hz,
written as a controller file and read back (``design.controller_file``).
``VehicleEncoder`` writes the MAVLink 2 frames a vehicle (system 1,
component 1) sends, with pymavlink, so the bridge's parser sees real bytes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink

from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
from design.controller_file import ControllerFile, controller_document, parse_controller_document
from design.pipeline import design_controller


@dataclass(frozen=True)
class PaperController:
    controller: ControllerFile
    text: str


def _design(rate_hz: float) -> PaperController:
    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    document = controller_document(design_controller(aircraft, rate_hz=rate_hz))
    text = json.dumps(document, sort_keys=True, indent=2)
    return PaperController(parse_controller_document(text, source="paper-50hz"), text)


@pytest.fixture(scope="session")
def paper() -> PaperController:
    return _design(50.0)


class VehicleEncoder:
    """Frames from a vehicle: HEARTBEAT, VFR_HUD, ATTITUDE, HIL_STATE_QUATERNION, COMMAND_LONG."""

    def __init__(self, system: int = 1, component: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)

    def _pack(self, msg: object) -> bytes:
        return bytes(msg.pack(self.mav))  # type: ignore[attr-defined]

    def heartbeat(self) -> bytes:
        return self._pack(
            self.mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, mavlink.MAV_STATE_ACTIVE)
        )

    def vfr_hud(self, airspeed_m_s: float, throttle_pct: int = 60) -> bytes:
        return self._pack(self.mav.vfr_hud_encode(airspeed_m_s, airspeed_m_s, 90, throttle_pct, 1000.0, 0.0))

    def attitude(self, pitch_rad: float, time_boot_ms: int = 0, roll_rad: float = 0.0, rollspeed: float = 0.0) -> bytes:
        return self._pack(self.mav.attitude_encode(time_boot_ms, roll_rad, pitch_rad, 0.0, rollspeed, 0.0, 0.0))

    def hil_state(self, time_usec: int, airspeed_m_s: float, pitch_rad: float) -> bytes:
        q = [math.cos(pitch_rad / 2), 0.0, math.sin(pitch_rad / 2), 0.0]
        cm_s = int(round(airspeed_m_s * 100))
        return self._pack(
            self.mav.hil_state_quaternion_encode(time_usec, q, 0.0, 0.0, 0.0, 0, 0, 1_000_000, 0, 0, 0, cm_s, cm_s, 0, 0, 0)
        )

    def change_speed(self, speed_m_s: float, target_system: int = 255, target_component: int = 191) -> bytes:
        return self._pack(
            self.mav.command_long_encode(
                target_system, target_component, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.0, speed_m_s, -1.0, 0, 0, 0, 0
            )
        )


@pytest.fixture
def vehicle_encoder() -> type[VehicleEncoder]:
    """The ``VehicleEncoder`` class (tests build one per system id)."""
    return VehicleEncoder


def _decode(frames: tuple[bytes, ...] | list[bytes]) -> list[object]:
    """Parse frames the bridge sent with an independent pymavlink parser."""
    parser = mavlink.MAVLink(None)
    out: list[object] = []
    for frame in frames:
        out += parser.parse_buffer(frame) or []
    return out


@pytest.fixture
def decode():
    """Parse frames the bridge sent with an independent pymavlink parser."""
    return _decode


class FakeVehicle:
    """A vehicle on a real UDP socket (system 1): heartbeat and 50 Hz VFR_HUD/ATTITUDE, with gaps.

    It answers whoever sent to it first (like a vehicle on ``udpin``), sends
    telemetry except during ``gaps`` (``(start_s, end_s)`` since its first
    packet received), and keeps every frame it receives with its
    ``time.monotonic_ns()`` arrival. On exit it first reads what is already
    in its socket, so everything sent to it before the ``with`` block ends is
    in :attr:`received` (on loopback a datagram is queued when ``sendto`` returns).
    """

    def __init__(self, port: int, *, gaps: tuple[tuple[float, float], ...] = (), rate_hz: float = 50.0) -> None:
        import socket
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.002)
        self.gaps = gaps
        self.period_s = 1.0 / rate_hz
        self.received: list[tuple[int, object]] = []
        self.sent_telemetry_ns: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-vehicle", daemon=True)
        self._encoder = VehicleEncoder()
        self._parser = mavlink.MAVLink(None)

    def __enter__(self) -> FakeVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    def _run(self) -> None:
        import time

        peer = None
        start = None
        next_send = 0.0
        next_heartbeat = 0.0
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                data = None
            now = time.monotonic()
            if data:
                peer = address
                if start is None:
                    start = now
                    next_send = next_heartbeat = now
                self._keep(data)
            if peer is None:
                continue
            elapsed = now - start
            if now >= next_heartbeat:
                self.sock.sendto(self._encoder.heartbeat(), peer)
                next_heartbeat += 0.2
            if now >= next_send:
                next_send += self.period_s
                if not any(a <= elapsed < b for a, b in self.gaps):
                    self.sock.sendto(self._encoder.vfr_hud(201.2), peer)
                    self.sock.sendto(self._encoder.attitude(0.041, int(elapsed * 1000)), peer)
                    self.sent_telemetry_ns.append(time.monotonic_ns())
        self._drain()

    def _keep(self, data: bytes) -> None:
        import time

        arrival = time.monotonic_ns()
        for msg in self._parser.parse_buffer(data) or []:
            self.received.append((arrival, msg))

    def _drain(self) -> None:
        """Keep the datagrams already queued on the socket (each read waits at most its 2 ms timeout)."""
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                return
            self._keep(data)

    def of_type(self, name: str) -> list[tuple[int, object]]:
        return [(t, m) for t, m in self.received if m.get_type() == name]  # type: ignore[attr-defined]


@pytest.fixture
def fake_vehicle() -> type[FakeVehicle]:
    return FakeVehicle


class ListRecorder:
    """A recorder that keeps everything (tests only; the real ones are logs.recorder and logs.rerun_live)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, int, object]] = []

    def record(self, topic: str, mono_ns: int, payload: object) -> None:
        self.records.append((topic, mono_ns, payload))

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        self.records.append((topic, mono_ns, data))

    def topic(self, name: str) -> list[tuple[int, object]]:
        return [(t, p) for topic, t, p in self.records if topic == name]


@pytest.fixture
def list_recorder() -> ListRecorder:
    return ListRecorder()
