"""The simulator's own process and the ``autopilot sim`` command start and stop cleanly."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from hil.sim import SimConfig, SimError, run_simulator_process


class _Lines:
    """What a child writes to stdout and stderr, read as it comes (a thread for each)."""

    def __init__(self, process: subprocess.Popen) -> None:
        self._lines: list[str] = []
        self._err: list[str] = []
        self._changed = threading.Condition()
        self._threads = [
            threading.Thread(target=self._read, args=(process.stdout, self._lines), daemon=True),
            threading.Thread(target=self._read, args=(process.stderr, self._err), daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _read(self, stream, into: list[str]) -> None:
        for line in stream:
            with self._changed:
                into.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def wait_for(self, predicate, *, timeout_s: float) -> bool:
        """Whether a line satisfying ``predicate`` came within ``timeout_s``."""
        with self._changed:
            return self._changed.wait_for(lambda: any(predicate(line) for line in self._lines), timeout=timeout_s)

    def join(self) -> None:
        for thread in self._threads:
            thread.join(timeout=10.0)

    def text(self) -> str:
        return "".join(self._lines)

    def stderr(self) -> str:
        return "".join(self._err)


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
        with pytest.raises(SimError, match="cannot bind"), run_simulator_process(SimConfig(listen_port=free_udp_port)):
            pass


@pytest.mark.slow
def test_cli_runs_until_ctrl_c(free_udp_port, repo_root, make_client):
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    process = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "sim", "--listen", f"udp:127.0.0.1:{free_udp_port}", "--seed", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=repo_root,
    )
    lines = _Lines(process)
    try:
        client = make_client(f"udpout:127.0.0.1:{free_udp_port}")
        deadline = time.monotonic() + 20.0
        heartbeat = None
        while heartbeat is None and time.monotonic() < deadline:
            client.hello()
            heartbeat = client.recv("HEARTBEAT", timeout_s=1.0)
        assert heartbeat is not None
        assert lines.wait_for(lambda line: "peers=1" in line, timeout_s=20.0), "no status line with the peer"
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        lines.join()
    out, err = lines.text(), lines.stderr()
    assert process.returncode == 0, err
    assert f"udp:127.0.0.1:{free_udp_port}" in out
    assert "Stopped." in out
    assert "V=" in out and "peers=1" in out
