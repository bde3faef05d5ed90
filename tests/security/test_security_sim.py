"""The simulator with a signing key, and its system-id rule, over real UDP on 127.0.0.1.

Attackers send what would move the surfaces or change the vehicle
(HIL_ACTUATOR_CONTROLS, RC_CHANNELS_OVERRIDE, the impulse COMMAND_LONG,
SET_MESSAGE_INTERVAL, PARAM_SET): unsigned, signed with the wrong key, and a
replay of the controller's own signed frames. The legitimate controller signs
with pymavlink's signing code, an implementation independent of ours.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink.signing import SigningConfig, timestamp_now
from hil.sim import SimConfig, run_simulator_process

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(201, 233))
QUIET = dict(turbulence="off", sensor_noise=False, actuator_lags=False)


def _codec(*, key: bytes | None, system: int = 255, component: int = 191) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp_now(time.time())
    return mav


def _hostile(mav: mavlink.MAVLink) -> list[bytes]:
    """One of each message that would change the vehicle if accepted."""
    controls = [0.0] * 16
    controls[1], controls[3] = 0.9, 1.0
    messages = [
        mav.hil_actuator_controls_encode(0, controls, 0, 0),
        mav.rc_channels_override_encode(1, 1, 0, 1900, 1900, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, mavlink.MAV_CMD_USER_1, 0, 0.01, 0.05, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0),
        mav.param_set_encode(1, 1, b"SIM_SEED", 7.0, mavlink.MAV_PARAM_TYPE_REAL32),
    ]
    return [bytes(m.pack(mav)) for m in messages]


@pytest.fixture
def udp_sender() -> Iterator[Callable[[int, list[bytes]], None]]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))

    def send(port: int, packets: list[bytes]) -> None:
        for packet in packets:
            sock.sendto(packet, ("127.0.0.1", port))
            time.sleep(0.002)

    yield send
    sock.close()


def _settle(sim, predicate: Callable[[dict], bool], timeout_s: float = 5.0) -> dict:
    deadline = time.monotonic() + timeout_s
    stats = sim.stats()
    while not predicate(stats) and time.monotonic() < deadline:
        time.sleep(0.05)
        stats = sim.stats()
    return stats


def test_signed_simulator_ignores_unsigned_wrong_key_and_replayed_commands(udp_sender) -> None:
    with run_simulator_process(SimConfig(signing=SigningConfig(KEY), **QUIET)) as sim:
        start = sim.stats()
        unsigned = _hostile(_codec(key=None))
        wrong_key = _hostile(_codec(key=WRONG_KEY))
        udp_sender(sim.port, unsigned + wrong_key)
        attacked = _settle(sim, lambda s: s["rejected"]["bad_signature"] >= len(wrong_key))

        controller = _codec(key=KEY)
        first = [0.0] * 16
        first[1], first[3] = 0.3, 0.7
        second = [0.0] * 16
        second[1], second[3] = -0.3, 0.5
        frame_a = bytes(controller.hil_actuator_controls_encode(0, first, 0, 0).pack(controller))
        frame_b = bytes(controller.hil_actuator_controls_encode(0, second, 0, 0).pack(controller))
        udp_sender(sim.port, [frame_a, frame_b])
        commanded = _settle(sim, lambda s: s["accepted_commands"] >= 2)
        udp_sender(sim.port, [frame_a] * 5)  # the replay attacker resends the first command
        replayed = _settle(sim, lambda s: s["rejected"]["replayed"] >= 5)

    elevator = lambda s: s["elevator_command_rad"]  # noqa: E731
    assert attacked["accepted_commands"] == 0 and attacked["impulses"] == 0
    assert elevator(attacked) == elevator(start) and attacked["throttle_command_norm"] == start["throttle_command_norm"]
    assert attacked["telemetry_rates_hz"] == start["telemetry_rates_hz"]  # SET_MESSAGE_INTERVAL refused
    assert attacked["rejected"]["unsigned"] == len(unsigned)
    assert attacked["rejected"]["bad_signature"] == len(wrong_key)
    by_message = attacked["signing"]["rejected_by_message"]
    for reason in ("unsigned", "bad_signature"):
        assert by_message[f"{reason} HIL_ACTUATOR_CONTROLS"] == 1
        assert by_message[f"{reason} RC_CHANNELS_OVERRIDE"] == 1
        assert by_message[f"{reason} COMMAND_LONG/MAV_CMD_SET_MESSAGE_INTERVAL"] == 1
        assert by_message[f"{reason} COMMAND_LONG/MAV_CMD_USER_1"] == 1
        assert by_message[f"{reason} PARAM_SET"] == 1

    assert commanded["accepted_commands"] == 2  # the key holder does command it
    assert elevator(commanded) != elevator(start)
    assert replayed["rejected"]["replayed"] == 5 and replayed["accepted_commands"] == 2
    assert elevator(replayed) == elevator(commanded) and replayed["throttle_command_norm"] == pytest.approx(0.5)


def test_only_the_controller_system_changes_the_unsigned_simulator(udp_sender) -> None:
    with run_simulator_process(SimConfig(controller_sysid=255, **QUIET)) as sim:
        start = sim.stats()
        stranger = _hostile(_codec(key=None, system=42, component=1))
        udp_sender(sim.port, stranger)
        after = _settle(sim, lambda s: s["rejected"]["wrong_sysid"] >= len(stranger))
        ours = _codec(key=None)
        udp_sender(sim.port, [bytes(ours.command_long_encode(1, 1, mavlink.MAV_CMD_USER_1, 0, 0.01, 0.0, 0, 0, 0, 0, 0).pack(ours))])
        controller = _settle(sim, lambda s: s["impulses"] >= 1)
    assert after["rejected"]["wrong_sysid"] == len(stranger)
    assert after["accepted_commands"] == 0 and after["impulses"] == 0
    assert after["elevator_command_rad"] == start["elevator_command_rad"]
    assert after["telemetry_rates_hz"] == start["telemetry_rates_hz"]
    assert controller["impulses"] == 1  # the same command from the controller's system id is taken
