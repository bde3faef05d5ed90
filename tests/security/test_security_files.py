"""Files: nothing from the network becomes a path; an altered controller file is refused.

Review of the paths from the network (docs/security.md, "Files"): the bridge reads
STATUSTEXT (into an event message), COMMAND_LONG/INT (numbers), telemetry
(numbers); the simulator reads PARAM_* names (compared with its own names),
COMMAND_LONG (numbers). No received field reaches ``open``. The test below
feeds path-looking strings through both and watches every file opened in
the process with an audit hook (``sys.addaudithook``, event ``open``).
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.cli import main
from autopilot.config import FlyConfig
from autopilot.scenario import parse_scenario_toml
from hil.sim import SimConfig, run_simulator_thread

_OPENED: list[str] = []
_WATCHING = [False]


def _audit(event: str, args: tuple[Any, ...]) -> None:
    if event == "open" and _WATCHING[0] and args and isinstance(args[0], (str, bytes, Path)):
        _OPENED.append(str(args[0]))


sys.addaudithook(_audit)


@pytest.fixture(scope="module")
def controller_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("controller") / "controller.json"
    assert main(["design", "--out", str(path)]) == 0
    return path


def _hostile_strings(marker: Path) -> dict[str, bytes]:
    short = b"../../etc/passwd"  # 16 characters, a full param_id
    return {"statustext": str(marker).encode()[:50], "param_id": short}


def test_path_looking_strings_from_the_network_open_nothing(controller_file, tmp_path) -> None:
    from design.controller_file import read_controller_file

    marker = tmp_path / "opened-from-the-network"
    strings = _hostile_strings(marker)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    to_bridge = [
        vehicle.statustext_encode(mavlink.MAV_SEVERITY_INFO, strings["statustext"]),
        vehicle.param_value_encode(strings["param_id"], 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0),
        vehicle.heartbeat_encode(1, 3, 0, 0, 4),
    ]
    to_sim = [
        gcs.param_set_encode(1, 1, strings["param_id"], 1.0, mavlink.MAV_PARAM_TYPE_REAL32),
        gcs.param_request_read_encode(1, 1, strings["param_id"], -1),
        gcs.statustext_encode(mavlink.MAV_SEVERITY_INFO, strings["statustext"]),
    ]
    bridge = Bridge(read_controller_file(controller_file), parse_scenario_toml('name = "x"\nduration_s = 1.0\n'), FlyConfig())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _OPENED.clear()
    _WATCHING[0] = True
    try:
        for k, message in enumerate(to_bridge):
            bridge.on_packet(bytes(message.pack(vehicle)), k)
        out = bridge.tick(10, 0.0)
        with run_simulator_thread(SimConfig(turbulence="off", sensor_noise=False)) as sim:
            for message in to_sim:
                sock.sendto(bytes(message.pack(gcs)), ("127.0.0.1", sim.port))
            deadline = time.monotonic() + 5.0
            while sim.stats()["messages_in"] < len(to_sim) and time.monotonic() < deadline:
                time.sleep(0.02)
            received = sim.stats()["messages_in"]
    finally:
        _WATCHING[0] = False
        sock.close()
    assert received == len(to_sim)
    assert any(str(marker)[:40] in m for m in out.messages)  # the STATUSTEXT did arrive, as text
    assert any(p.endswith("paper.toml") for p in _OPENED)  # the hook does see the simulator read its aircraft file
    hostile = [p for p in _OPENED if "passwd" in p or "opened-from-the-network" in p]
    assert hostile == []
    assert not marker.exists()


def _altered(controller_file: Path, tmp_path: Path, *, rehash: bool) -> Path:
    from design.controller_file import content_hash

    document = json.loads(controller_file.read_text(encoding="utf-8"))
    document["discrete"]["D"][0][0] *= 1.5  # a 50 % higher gain
    if rehash:
        document["sha256"] = content_hash(document)
    path = tmp_path / ("rehashed.json" if rehash else "tampered.json")
    path.write_text(json.dumps(document, indent=2), encoding="utf-8")
    return path


def test_fly_refuses_an_altered_controller_file(controller_file, tmp_path, capsys) -> None:
    tampered = _altered(controller_file, tmp_path, rehash=False)
    assert main(["fly", "--controller", str(tampered), "--log", "none", "--rerun", "off", "--duration", "1"]) == 2
    assert "sha256" in capsys.readouterr().err


def test_a_pinned_hash_refuses_a_consistently_rehashed_controller(controller_file, tmp_path, capsys) -> None:
    rehashed = _altered(controller_file, tmp_path, rehash=True)
    pin = json.loads(controller_file.read_text(encoding="utf-8"))["sha256"]
    config = tmp_path / "pinned.toml"
    config.write_text(f'controller_sha256 = "{pin}"\n[logging]\nrun_log = "none"\n', encoding="utf-8")
    args = ["fly", "--config", str(config), "--rerun", "off", "--duration", "1", "--controller", str(rehashed)]
    assert main(args) == 2
    assert "pins controller_sha256" in capsys.readouterr().err


@pytest.mark.parametrize("rehash", [False, True], ids=["tampered", "rehashed-but-pinned"])
def test_check_fails_an_altered_controller_file(controller_file, tmp_path, capsys, rehash) -> None:
    altered = _altered(controller_file, tmp_path, rehash=rehash)
    pin = json.loads(controller_file.read_text(encoding="utf-8"))["sha256"]
    config = tmp_path / "deploy.toml"
    config.write_text(f'controller = "{altered}"\ncontroller_sha256 = "{pin}"\n', encoding="utf-8")
    assert main(["check", "--config", str(config), "--no-link"]) == 1
    out = capsys.readouterr().out
    controller_line = next(line for line in out.splitlines() if "controller" in line and "FAIL" in line)
    assert ("sha256" in controller_line) and "check(s) failed" in out
