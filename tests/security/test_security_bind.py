"""Who can reach the bridge and the simulator: loopback by default, a warning beyond it."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import pytest

from autopilot.cli import build_parser, main
from autopilot.errors import ConfigError
from autopilot.exposure import link_exposure
from autopilot.link import MavlinkLink
from hil.sim import SimConfig, SimError, Simulator


@pytest.mark.parametrize(
    ("url", "allow_remote", "expected"),
    [
        ("udpin:127.0.0.1:14550", False, None),
        ("udpin:localhost:14550", False, None),
        ("tcpin:127.0.0.1:5760", False, None),
        ("udpout:127.0.0.1:14560", False, None),
        ("/dev/ttyAMA0:921600", False, None),
        ("udpin:0.0.0.0:14550", False, ConfigError),
        ("udp:0.0.0.0:14550", False, ConfigError),  # pymavlink's udp: listens
        ("tcpin:192.168.1.5:5760", False, ConfigError),
        ("udpin:0.0.0.0:14550", True, "listening on 0.0.0.0:14550, beyond loopback"),
        ("udpout:10.0.0.2:14550", False, "talking to 10.0.0.2:14550, beyond loopback"),
    ],
)
def test_link_exposure(url, allow_remote, expected) -> None:
    if expected is ConfigError:
        with pytest.raises(ConfigError, match="beyond loopback"):
            link_exposure(url, allow_remote=allow_remote)
    elif expected is None:
        assert link_exposure(url, allow_remote=allow_remote) is None
    else:
        assert expected in link_exposure(url, allow_remote=allow_remote)


def test_udpout_link_binds_loopback_and_hears_only_its_vehicle() -> None:
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    stranger.bind(("127.0.0.1", 0))
    vehicle.settimeout(5.0)
    port = vehicle.getsockname()[1]
    try:
        with MavlinkLink(f"udpout:127.0.0.1:{port}") as link:
            link.send(b"hello")
            _, bridge_address = vehicle.recvfrom(100)
            assert bridge_address[0] == "127.0.0.1"
            stranger.sendto(b"from a stranger", bridge_address)
            vehicle.sendto(b"from the vehicle", bridge_address)
            got = []
            deadline = time.monotonic() + 5.0
            while b"from the vehicle" not in got and time.monotonic() < deadline:
                link.wait_readable(0.1)
                while data := link.read():
                    got.append(data)
    finally:
        vehicle.close()
        stranger.close()
    assert got == [b"from the vehicle"]


def test_simulator_binds_loopback_unless_allowed() -> None:
    with Simulator(SimConfig()) as sim:
        assert sim._port.bound().getsockname()[0] == "127.0.0.1"
    with pytest.raises(SimError, match="allow_remote"):
        SimConfig(listen_host="0.0.0.0")
    assert build_parser().parse_args(["sim"]).listen[0] == "127.0.0.1"


def test_fly_refuses_a_listening_link_beyond_loopback_and_warns_when_allowed(tmp_path, free_udp_port, capsys) -> None:
    config = tmp_path / "wait.toml"
    config.write_text("[link]\nheartbeat_wait_s = 0.3\n[logging]\nrun_log = \"none\"\n", encoding="utf-8")
    url = f"udpin:0.0.0.0:{free_udp_port}"
    assert main(["fly", "--config", str(config), "--connect", url, "--rerun", "off"]) == 2
    refused = capsys.readouterr().err
    assert "beyond loopback" in refused and "allow_remote" in refused
    assert main(["fly", "--config", str(config), "--connect", url, "--rerun", "off", "--allow-remote"]) == 2
    warned = capsys.readouterr().err
    assert f"WARNING: listening on 0.0.0.0:{free_udp_port}, beyond loopback" in warned
    assert "no HEARTBEAT" in warned  # it did listen, and nobody answered within 0.3 s


def test_sim_command_warns_when_it_listens_beyond_loopback(repo_root) -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "sim", "--listen", "udp:0.0.0.0:0", "--allow-remote"],
        cwd=repo_root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 30.0
        line = ""
        while "Simulated" not in line and time.monotonic() < deadline and process.poll() is None:
            line = process.stdout.readline()
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert "non-loopback bind allowed by --allow-remote" in line
    assert "WARNING: listening on 0.0.0.0, beyond loopback" in err
