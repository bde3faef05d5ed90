"""``autopilot check`` against the real simulator: it validates, listens and never commands.

Every datagram the check sends passes through a tap on 127.0.0.1, so the
test sees exactly what reached the simulator: HEARTBEAT only (no RC
override, no HIL_ACTUATOR_CONTROLS, no COMMAND_LONG, no SET_MESSAGE_INTERVAL).
"""

from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.cli import main
from hil.mavlink.signing import SigningConfig
from hil.sim import SimConfig, run_simulator_process

KEY = bytes(range(1, 33))


def _config(tmp_path, controller_file, sha256: str, *, connect: str, key: bytes | None) -> str:
    lines = [f'controller = "{controller_file}"', f'controller_sha256 = "{sha256}"', "[link]", f'connect = "{connect}"']
    if key is not None:
        key_path = tmp_path / "signing.key"
        key_path.write_text(key.hex() + "\n", encoding="ascii")
        os.chmod(key_path, 0o600)
        lines.append(f'signing_key = "{key_path}"')
    path = tmp_path / "deploy.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return str(path)


def _types(datagrams: list[bytes]) -> list[str]:
    parser = mavlink.MAVLink(None)
    out = []
    for data in datagrams:
        out += [m.get_type() for m in parser.parse_buffer(data) or []]
    return out


@pytest.mark.slow
def test_check_passes_against_the_signed_simulator_and_sends_only_heartbeats(
    tmp_path, controller_file, controller_sha256, udp_tap, capsys
) -> None:
    sim_config = SimConfig(turbulence="off", sensor_noise=False, signing=SigningConfig(KEY))
    with run_simulator_process(sim_config) as sim:
        start = sim.stats()
        tap = udp_tap(sim.port)
        config = _config(tmp_path, controller_file, controller_sha256, connect=f"udpout:127.0.0.1:{tap.port}", key=KEY)
        status = main(["check", "--config", config, "--listen", "2"])
        after = sim.stats()
    out = capsys.readouterr().out
    assert status == 0, out
    assert "ready to fly" in out
    lines = {line.split()[1]: line for line in out.splitlines() if line.startswith("  ")}
    assert lines["heartbeat"].split()[0] == "ok"
    assert "telemetry" in out and "VFR_HUD" in out and "ATTITUDE" in out
    sent = _types(tap.from_client)
    assert sent and set(sent) == {"HEARTBEAT"}
    assert after["accepted_commands"] == 0 and after["impulses"] == 0
    assert after["telemetry_rates_hz"] == start["telemetry_rates_hz"]
    assert after["rejected_total"] == 0  # signed with the right key


@pytest.mark.slow
def test_check_fails_when_the_key_differs_or_nothing_answers(
    tmp_path, controller_file, controller_sha256, free_udp_port, capsys
) -> None:
    with run_simulator_process(SimConfig(turbulence="off", sensor_noise=False, signing=SigningConfig(KEY))) as sim:
        config = _config(tmp_path, controller_file, controller_sha256, connect=sim.connect_url, key=bytes(range(50, 82)))
        wrong_key = main(["check", "--config", config, "--listen", "1"])
        rejected = sim.stats()["rejected"]["bad_signature"]
    out = capsys.readouterr().out
    assert wrong_key == 1 and "FAIL  heartbeat" in out and "another key" in out
    assert rejected >= 1
    silent = _config(tmp_path, controller_file, controller_sha256, connect=f"udpout:127.0.0.1:{free_udp_port}", key=None)
    assert main(["check", "--config", silent, "--listen", "1"]) == 1
    assert "FAIL  heartbeat" in capsys.readouterr().out


def test_check_of_the_shipped_example_names_what_is_missing(repo_root, capsys) -> None:
    status = main(["check", "--config", str(repo_root / "autopilot/deploy/companion.toml"), "--no-link"])
    out = capsys.readouterr().out
    assert status == 1
    assert "FAIL  controller" in out and "/etc/hil-autopilot/controller.json" in out
    assert "FAIL  signing" in out and "/etc/hil-autopilot/signing.key" in out
    assert "Listening" not in out  # --no-link: no link opened


def test_check_of_files_only_passes_a_good_config(tmp_path, controller_file, controller_sha256, capsys) -> None:
    config = _config(tmp_path, controller_file, controller_sha256, connect="/dev/ttyAMA0:921600", key=KEY)
    assert main(["check", "--config", config, "--no-link"]) == 0
    out = capsys.readouterr().out
    assert "pinned" in out and "ready to fly" in out


def test_heartbeat_gaps_and_rates_are_judged_against_the_loops_needs() -> None:
    from collections import Counter

    from autopilot.config import FlyConfig, LinkConfig, TimingConfig
    from autopilot.deployment import LinkMeasurement, link_checks

    config = FlyConfig(
        timing=TimingConfig(rate_hz=50.0),
        link=LinkConfig(heartbeat_timeout_s=3.0, telemetry_timeout_ticks=4),
    )

    def judged(heartbeats: list[float], vfr_hud: int, attitude: int) -> dict[str, str]:
        counts = Counter(VFR_HUD=vfr_hud, ATTITUDE=attitude, HEARTBEAT=len(heartbeats))
        measurement = LinkMeasurement(0.0, 10.0, 0.0, heartbeats, counts, set(), Counter(), [])
        return {check.name: check.status for check in link_checks(measurement, config)}

    assert judged([0.5, 1.5, 4.0, 6.0, 8.0, 9.5], 500, 480) == {
        "heartbeat": "ok", "telemetry VFR_HUD": "ok", "telemetry ATTITUDE": "ok"
    }
    assert judged([0.5, 4.0, 9.5], 500, 500)["heartbeat"] == "FAIL"  # 3.5 s without one
    assert judged([0.5, 3.0, 5.5], 500, 500)["heartbeat"] == "FAIL"  # silent for the last 4.5 s
    rates = judged([1.0 * k for k in range(10)], 300, 100)
    assert rates["telemetry VFR_HUD"] == "warn"  # 30 Hz: below the loop rate, above 12.5 Hz
    assert rates["telemetry ATTITUDE"] == "FAIL"  # 10 Hz: the bridge would fail safe
    assert judged([], 500, 500) == {"heartbeat": "FAIL"}
