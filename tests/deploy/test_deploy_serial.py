"""Serial links: connection strings, and flying through a cable pull without a restart.

What is tested: the real bridge (runner, :func:`autopilot.connection.open_flight_link`,
pymavlink's serial transport over pyserial) flies the real simulator (real
time) through a pseudo-terminal at a stable path, as a flight controller
behind ``/dev/ttyAMA0``. Mid-flight the pty is closed and its path removed
(reads fail with EIO, reopening fails while it is gone); a moment later a
new pty appears at the path. The bridge must fail safe, reopen the device
by itself and re-engage.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LinkConfig, LoggingConfig, TimingConfig
from autopilot.connection import link_report, open_flight_link
from autopilot.errors import LinkError
from autopilot.link import check_url, split_serial
from autopilot.recording import NullRecorder
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml
from hil.sim import SimConfig, run_simulator_process

pytest.importorskip("serial", reason="serial links need pyserial (the 'serial' extra)")


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("/dev/ttyAMA0:921600", ("/dev/ttyAMA0", 921600)),
        ("/dev/ttyUSB0,57600", ("/dev/ttyUSB0", 57600)),
        ("/dev/serial/by-id/usb-ArduPilot_fmuv3-if00:115200", ("/dev/serial/by-id/usb-ArduPilot_fmuv3-if00", 115200)),
        ("udpout:127.0.0.1:14550", None),
    ],
)
def test_serial_connection_strings(url, expected) -> None:
    assert split_serial(url) == expected


@pytest.mark.parametrize("url", ["/dev/ttyAMA0", "/dev/ttyAMA0:fast", "udpin:127.0.0.1"])
def test_malformed_connection_strings_are_refused(url) -> None:
    with pytest.raises(LinkError):
        check_url(url)


def test_a_missing_serial_device_is_refused_at_start(tmp_path) -> None:
    with pytest.raises(LinkError, match="cannot open"):
        open_flight_link(f"{tmp_path / 'ttyNONE'}:921600", source_system=255, source_component=191)


@pytest.mark.slow
def test_flies_through_a_cable_pull_without_restart(controller_file, pty_vehicle) -> None:
    from design.controller_file import read_controller_file

    controller = read_controller_file(controller_file)
    scenario = parse_scenario_toml('name = "hold"\nduration_s = 5.5\n')
    sim_config = SimConfig(turbulence="off", sensor_noise=False, rates_hz={"ATTITUDE": 50.0, "VFR_HUD": 50.0})
    with run_simulator_process(sim_config) as sim:
        vehicle = pty_vehicle(sim.port)
        url = f"{vehicle.path}:921600"
        config = FlyConfig(
            link=LinkConfig(connect=url, heartbeat_wait_s=15.0),
            timing=TimingConfig(rate_hz=50.0),
            logging=LoggingConfig(run_log="none"),
        )
        bridge = Bridge(controller, scenario, config, datagrams=False)  # a serial link is a byte stream
        events: dict[str, float] = {}

        def cable() -> None:
            while not bridge.engaged and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            events["pulled"] = time.monotonic()
            vehicle.pull()
            time.sleep(1.5)
            vehicle.plug()
            events["plugged"] = time.monotonic()

        deadline = time.monotonic() + 30.0
        with open_flight_link(url, source_system=255, source_component=191, reconnect_max_s=0.5) as link:
            thread = threading.Thread(target=cable, daemon=True)
            thread.start()
            result = fly(bridge, link, NullRecorder(), duration_s=5.5)
            report = link_report(link)
        thread.join(10.0)
    engaged = np.asarray(result.series.engaged, dtype=bool)
    changes = np.flatnonzero(np.diff(engaged.astype(int)))
    assert "plugged" in events, "the cable was never pulled: the bridge did not engage"
    assert report["reconnect"]["losses"] >= 1 and report["reconnect"]["reopens"] >= 1
    assert report["reconnect"]["failed_opens"] >= 1  # it kept trying while the device was gone
    assert bridge.counters.failsafes >= 1 and bridge.counters.engages >= 2
    assert engaged[-1]  # engaged again by the end of the flight
    first_off = changes[0] + 1
    assert engaged[:first_off].any() and not engaged[first_off]  # it had engaged, then failed safe
    assert len(changes) >= 2
    assert result.ended == "duration"
