"""The simulated vehicle as ground stations see it: it sends first (``out``), looks
like a healthy fixed-wing in the air, and answers every system.

MAVSDK (the PyPI ``mavsdk`` package, 4.x native API) is the real ground station
here, in listening mode (``udpin://``) as its users run it; it speaks as its
default system id 245, which is not the controller's (255).
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.sim import SimConfig, SimError, Simulator
from hil.sim.telemetry import BATTERY_VOLTAGE_V, GPS_SATELLITES

QUIET = {"turbulence": "off", "sensor_noise": False}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def running() -> Iterator:
    """Start a simulator in a thread: ``running(config) -> Simulator``; stopped and closed at the end."""
    started: list[tuple[Simulator, threading.Event, threading.Thread]] = []

    def start(config: SimConfig) -> Simulator:
        sim = Simulator(config)
        sim.open()
        stop = threading.Event()
        thread = threading.Thread(target=sim.run, args=(stop.is_set,), daemon=True)
        thread.start()
        started.append((sim, stop, thread))
        return sim

    yield start
    for sim, stop, thread in started:
        stop.set()
        thread.join(5.0)
        sim.close()


def _listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    return sock


def _messages(sock: socket.socket, seconds: float, *, sysid: int = 200) -> list[mavlink.MAVLink_message]:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    out: list[mavlink.MAVLink_message] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        out += mav.parse_buffer(data) or []
    return out


def test_the_simulator_sends_first_to_its_out_addresses(running) -> None:
    with _listener() as ground:
        port = ground.getsockname()[1]
        sim = running(SimConfig(out=(f"udp:127.0.0.1:{port}",), **QUIET))
        got = _messages(ground, 1.5)  # nobody has sent the simulator anything
        assert {m.get_type() for m in got} >= {"HEARTBEAT", "ATTITUDE", "VFR_HUD"}
        assert sim.stats()["peers"] == 1
        assert sim.stats()["datagrams_in"] == 0


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("udp:127.0.0.1", "allowed: udp:HOST:PORT"),
        ("tcp:127.0.0.1:5760", "allowed: udp:HOST:PORT"),
        ("udp:localhost:14550", "allowed: udp:HOST:PORT"),
        ("udp:127.0.0.1:0", "allowed: udp:HOST:PORT"),
        ("udp:192.0.2.7:14550", "beyond loopback"),
    ],
)
def test_bad_out_addresses_are_refused_before_anything_is_sent(url: str, message: str) -> None:
    with pytest.raises(SimError, match=message):
        SimConfig(out=(url,))


def test_a_healthy_airborne_fixed_wing_in_its_telemetry(running) -> None:
    with _listener() as ground:
        sim = running(SimConfig(out=(f"udp:127.0.0.1:{ground.getsockname()[1]}",), **QUIET))
        asker = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)  # HOME_POSITION streams at 0.2 Hz: ask for it
        request = asker.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        ground.sendto(bytes(request.pack(asker)), ("127.0.0.1", sim.port))
        got = _messages(ground, 2.0)
    last = {m.get_type(): m for m in got}
    heartbeat = last["HEARTBEAT"]
    assert heartbeat.type == mavlink.MAV_TYPE_FIXED_WING
    assert heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    status = last["SYS_STATUS"]
    wanted = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert status.onboard_control_sensors_present & wanted == wanted
    assert status.onboard_control_sensors_health & wanted == wanted
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE  # not breached
    assert status.voltage_battery == round(BATTERY_VOLTAGE_V * 1000) and status.battery_remaining == 100
    assert last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    gps = last["GPS_RAW_INT"]
    assert gps.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible == GPS_SATELLITES
    position = last["GLOBAL_POSITION_INT"]
    assert abs(gps.lat - position.lat) < 1000 and abs(gps.alt - position.alt) < 1000  # same place (degE7, mm)
    home = last["HOME_POSITION"]
    settings = sim.settings
    assert home.latitude == round(settings.latitude_deg * 1e7) and home.altitude == round(settings.altitude_m * 1000)


def test_a_stranger_gets_answers_not_silence(running) -> None:
    """Read-only requests from any system are answered; a command that changes the vehicle is denied, said once."""
    sim = running(SimConfig(**QUIET))
    stranger = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    with _listener() as sock:
        address = ("127.0.0.1", sim.port)
        requests = [
            stranger.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0),
            stranger.command_long_encode(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0),
            stranger.param_request_read_encode(1, 1, b"SIM_LOCKSTEP", -1),
            stranger.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
            stranger.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0),
        ]
        for request in requests:
            sock.sendto(bytes(request.pack(stranger)), address)
        got = _messages(sock, 2.5)
    acks = {m.command: m.result for m in got if m.get_type() == "COMMAND_ACK"}
    assert acks[mavlink.MAV_CMD_REQUEST_MESSAGE] == mavlink.MAV_RESULT_ACCEPTED
    assert acks[mavlink.MAV_CMD_GET_MESSAGE_INTERVAL] == mavlink.MAV_RESULT_ACCEPTED
    assert acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_DENIED
    assert acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] == mavlink.MAV_RESULT_DENIED
    kinds = [m.get_type() for m in got]
    assert "AUTOPILOT_VERSION" in kinds and "MESSAGE_INTERVAL" in kinds and "PARAM_VALUE" in kinds
    refusals = [m for m in got if m.get_type() == "STATUSTEXT" and "sys 245 refused" in m.text]
    assert len(refusals) == 1  # said once, though refused twice
    stats = sim.stats()
    assert stats["rejected"]["wrong_sysid"] == 2
    assert stats["telemetry_rates_hz"]["ATTITUDE"] > 0  # the refused SET_MESSAGE_INTERVAL changed nothing


def test_mavsdk_listening_discovers_the_simulator_and_reads_its_state(running) -> None:
    mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK (pip install mavsdk, in the test extra) not installed")
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    port = _free_udp_port()

    async def probe() -> dict:
        config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        async with mavsdk.Mavsdk(config) as ground:
            await ground.add_any_connection(f"udpin://127.0.0.1:{port}")
            sim = running(SimConfig(out=(f"udp:127.0.0.1:{port}",), **QUIET))
            system = await ground.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK discovered no autopilot"
            telemetry = TelemetryAsync(system)
            deadline = time.monotonic() + 15.0  # MAVSDK's view fills in as telemetry comes (heartbeats at 1 Hz)
            while time.monotonic() < deadline:
                health, armed = await telemetry.health(), await telemetry.armed()
                if health.is_home_position_ok and health.is_global_position_ok and armed:
                    break
                await asyncio.sleep(0.2)
            seen = {
                "health": health,
                "in_air": await telemetry.in_air(),
                "armed": armed,
                "flight_mode": await telemetry.flight_mode(),
                "gps": await telemetry.gps_info(),
                "attitude": await telemetry.attitude_euler(),
                "fixedwing": await telemetry.fixedwing_metrics(),
                "version": await asyncio.wait_for(InfoAsync(system).get_version(), 10.0),
                "sim": sim,
            }
            try:
                await asyncio.wait_for(ActionAsync(system).arm(), 15.0)
                seen["arm"] = "accepted"
            except ActionError as exc:
                seen["arm"] = exc.result.name
            return seen

    seen = asyncio.run(probe())
    health = seen["health"]
    assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
    assert health.is_magnetometer_calibration_ok and health.is_global_position_ok and health.is_home_position_ok
    assert seen["in_air"] is True and seen["armed"] is True
    assert seen["flight_mode"] == FlightMode.MANUAL
    assert seen["gps"].fix_type.value == 3 and seen["gps"].num_satellites == GPS_SATELLITES
    stats = seen["sim"].stats()
    assert seen["attitude"].pitch_deg == pytest.approx(stats["pitch_rad"] * 57.29578, abs=0.5)
    assert seen["fixedwing"].airspeed_m_s == pytest.approx(stats["airspeed_m_s"], rel=0.02)
    assert seen["version"].flight_sw_minor == 1
    # its command under its own system id (245) is answered, not left to time out
    assert seen["arm"] == "COMMAND_DENIED"  # MAVSDK names MAV_RESULT_DENIED so (a timeout would be "TIMEOUT")
