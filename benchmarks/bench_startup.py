"""Benchmark: start-up time to the first command, and memory in steady state, of ``autopilot fly``.

    PYTHONPATH=. python benchmarks/bench_startup.py            # 5 start-ups, a 20 s flight for memory
    PYTHONPATH=. python benchmarks/bench_startup.py --quick    # 3 start-ups, a 8 s flight

The deployment path, as the systemd unit runs it: a fresh interpreter runs
``python -m autopilot fly --controller FILE --connect udpout:... --rerun off
--quiet`` with an MCAP log, real time at 50 Hz, against the built-in
simulator already running in its own process (its start is not counted).
Every datagram the bridge sends passes through a tap on 127.0.0.1 that
stamps it, so the times are measured outside the bridge:

* first packet: process start to the bridge's first datagram (its HEARTBEAT
  hello): interpreter, imports, config, controller file, link;
* first command: process start to its first HIL_ACTUATOR_CONTROLS. The
  difference is mostly waiting for the vehicle's next 1 Hz heartbeat (the
  bridge starts flying only once it heard the vehicle), which a flight
  controller makes the same;
* memory: the process's resident set (``VmRSS``) sampled each second of a
  longer flight; steady state is the median after the first 5 s, growth the
  last sample minus the one at 5 s.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

GOAL_FIRST_COMMAND_S = 5.0
GOAL_RSS_MB = 200.0
GOAL_GROWTH_MB = 5.0


class _Tap:
    """Relay on 127.0.0.1 that stamps the bridge's datagrams (first packet, first command)."""

    def __init__(self, sim_port: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self._mavlink = mavlink
        self._sim = ("127.0.0.1", sim_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.first_packet: float | None = None
        self.first_command: float | None = None
        self._client = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        parser = self._mavlink.MAVLink(None)
        while not self._stop.is_set():
            readable, _, _ = select.select([self.front, self.back], [], [], 0.02)
            for sock in readable:
                data, address = sock.recvfrom(65535)
                now = time.monotonic()
                if sock is self.front:
                    self._client = address
                    if self.first_packet is None:
                        self.first_packet = now
                    if self.first_command is None:
                        for msg in parser.parse_buffer(data) or []:
                            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                                self.first_command = now
                    self.back.sendto(data, self._sim)
                elif self._client is not None:
                    self.front.sendto(data, self._client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.front.close()
        self.back.close()


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _fly(sim_port: int, controller: Path, workdir: Path, duration_s: float, *, sample_rss: bool) -> dict:
    tap = _Tap(sim_port)
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["XDG_CONFIG_HOME"] = str(workdir / "xdg")
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    argv = [
        sys.executable, "-m", "autopilot", "fly", "--controller", str(controller),
        "--connect", f"udpout:127.0.0.1:{tap.port}", "--rerun", "off", "--quiet",
        "--duration", str(duration_s), "--log", str(workdir / "runs"),
    ]
    start = time.monotonic()
    process = subprocess.Popen(argv, cwd=workdir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    samples: list[tuple[float, float]] = []
    try:
        while process.poll() is None:
            if sample_rss and tap.first_command is not None:
                rss = _rss_mb(process.pid)
                if rss is not None:
                    samples.append((time.monotonic() - tap.first_command, rss))
            time.sleep(1.0 if sample_rss else 0.05)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
        tap.close()
    if process.returncode != 0 or tap.first_command is None:
        raise SystemExit(f"autopilot fly failed (exit {process.returncode}): {err.decode(errors='replace')[-2000:]}")
    return {
        "first_packet_s": tap.first_packet - start,
        "first_command_s": tap.first_command - start,
        "rss": samples,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 start-ups and an 8 s flight")
    args = parser.parse_args()
    runs, memory_s = (3, 8.0) if args.quick else (5, 20.0)

    from autopilot.cli import main as autopilot_main
    from hil.sim import SimConfig, run_simulator_process

    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        workdir = Path(tmp)
        os.environ["XDG_CONFIG_HOME"] = str(workdir / "xdg")
        controller = workdir / "controller.json"
        with open(os.devnull, "w") as devnull:
            stdout, sys.stdout = sys.stdout, devnull
            try:
                autopilot_main(["design", "--out", str(controller)])
            finally:
                sys.stdout = stdout
        with run_simulator_process(SimConfig(turbulence="off", sensor_noise=False)) as sim:
            starts = [_fly(sim.port, controller, workdir, 1.0, sample_rss=False) for _ in range(runs)]
            memory = _fly(sim.port, controller, workdir, memory_s, sample_rss=True)
    first_packet = np.array([r["first_packet_s"] for r in starts])
    first_command = np.array([r["first_command_s"] for r in starts])
    rss = memory["rss"]
    steady = [mb for t, mb in rss if t >= 5.0]
    at_5 = steady[0] if steady else float("nan")
    growth = steady[-1] - at_5 if steady else float("nan")
    steady_mb = float(np.median(steady)) if steady else float("nan")
    load = os.getloadavg()[0]
    print(f"autopilot fly start-up and memory ({runs} start-ups; {memory_s:g} s flight; load average {load:.2f}, "
          f"{os.cpu_count()} cores)")
    print(f"{'measure':<38} {'median':>9} {'best':>9} {'goal':>10}  verdict")
    rows = [
        ("start to first packet (s)", float(np.median(first_packet)), float(first_packet.min()), None),
        ("start to first command (s)", float(np.median(first_command)), float(first_command.min()), GOAL_FIRST_COMMAND_S),
        ("steady RSS after 5 s (MB)", steady_mb, min(steady) if steady else float("nan"), GOAL_RSS_MB),
        (f"RSS growth 5 s -> {memory_s:g} s (MB)", growth, growth, GOAL_GROWTH_MB),
    ]
    for name, median, best, goal in rows:
        verdict = "" if goal is None else ("ok" if median <= goal else "MISSED")
        goal_text = "" if goal is None else f"<= {goal:g}"
        print(f"{name:<38} {median:9.3f} {best:9.3f} {goal_text:>10}  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
