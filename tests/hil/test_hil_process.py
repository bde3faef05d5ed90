"""The simulator's own process and the ``autopilot sim`` command start and stop cleanly."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from hil.sim import SimConfig, SimError, run_simulator_process


def test_process_binds_a_free_loopback_port_and_frees_it_on_exit(make_client):
    with run_simulator_process(SimConfig(turbulence="off")) as sim:
        assert sim.connect_url == f"udpout:127.0.0.1:{sim.port}"
        client, ground_station = make_client(sim.connect_url), make_client(sim.connect_url)
        client.hello()
        assert client.recv("HEARTBEAT", timeout_s=10.0) is not None
        assert ground_station.recv("HEARTBEAT", timeout_s=0.5) is None  # silent peers get nothing
        ground_station.hello()
        assert ground_station.recv("HEARTBEAT", timeout_s=5.0) is not None  # every peer gets telemetry
        assert client.recv("ATTITUDE", timeout_s=5.0) is not None
        assert sim.stats()["peers"] == 2
        assert sim.alive
    assert not sim.alive
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", sim.port))  # the child released it


def test_a_start_up_error_is_reported(free_udp_port):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", free_udp_port))
        with pytest.raises(SimError, match="cannot bind"):
            with run_simulator_process(SimConfig(listen_port=free_udp_port)):
                pass


def test_cli_runs_until_ctrl_c(free_udp_port, repo_root, make_client):
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    process = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "sim", "--listen", f"udp:127.0.0.1:{free_udp_port}", "--seed", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=repo_root,
    )
    try:
        client = make_client(f"udpout:127.0.0.1:{free_udp_port}")
        deadline = time.monotonic() + 20.0
        heartbeat = None
        while heartbeat is None and time.monotonic() < deadline:
            client.hello()
            heartbeat = client.recv("HEARTBEAT", timeout_s=1.0)
        assert heartbeat is not None
        time.sleep(0.6)  # at least one status line
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, err
    assert f"udp:127.0.0.1:{free_udp_port}" in out
    assert "Stopped." in out
    assert "V=" in out and "peers=1" in out
