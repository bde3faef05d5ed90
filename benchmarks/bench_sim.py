"""Lockstep throughput of the simulated vehicle over UDP, beside its in-process cost.

Run: ``PYTHONPATH=. python benchmarks/bench_sim.py [--frames N] [--repeat R]``

* **over UDP**: the simulator in its own process (``hil.sim.run_simulator_process``,
  lockstep, default imperfections on), a minimal responder in this process on
  a plain socket with pymavlink's codec that answers the frame-closing
  HIL_STATE_QUATERNION with one HIL_ACTUATOR_CONTROLS (lockstep flag). It
  either decodes every message of the frame (``all``, what a bridge does) or
  only the frame-closing one (``end``, the simulator's own limit). Simulated
  seconds per wall second, with the CPU each side spent per frame (from /proc
  and ``time.process_time``).
* **in process**: the same simulator's work per frame without the network
  (advance one control period, build and pack the frame, parse and apply the
  answer), and the physics alone.

Goals (issue 3, 2-core machine): >= 80x real time at 50 Hz and >= 40x at
100 Hz over UDP.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import time
from collections import Counter

from hil.mavlink.frames import Encoder, FrameParser
from hil.sim import SimConfig, run_simulator_process
from hil.sim.simulator import Simulator

GOALS_X = {50.0: 80.0, 100.0: 40.0}
#: The responder polls this long before it blocks (``autopilot fly`` does the same in lockstep).
RESPONDER_SPIN_S = 0.0005


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


HIL_STATE_QUATERNION_ID = 115


def _frame_end_only(data: bytes) -> bytes:
    """The bytes of the HIL_STATE_QUATERNION in a datagram (MAVLink 2 framing), or b''."""
    i = 0
    while i + 10 <= len(data):
        total = 10 + data[i + 1] + 2 + (13 if data[i + 2] & 1 else 0)
        if data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16) == HIL_STATE_QUATERNION_ID:
            return data[i:i + total]
        i += total
    return b""


def _receive(sock: socket.socket, spin_s: float) -> bytes:
    """One datagram: polled without sleeping for up to ``spin_s`` (as the bridge does in lockstep), then blocking."""
    until = time.perf_counter() + spin_s
    while time.perf_counter() < until:
        try:
            return sock.recv(65535, socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass
    return sock.recv(65535)


def over_udp(rate_hz: float, frames: int, *, pack_frames: bool, decode_all: bool) -> dict[str, float]:
    config = SimConfig(lockstep=True, control_rate_hz=rate_hz, pack_frames=pack_frames, lockstep_timeout_s=5.0)
    with run_simulator_process(config) as sim:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect(("127.0.0.1", sim.port))
            sock.settimeout(5.0)
            encoder = Encoder(system_id=255, component_id=191)
            parser = FrameParser(Counter())
            answer = encoder.mav.hil_actuator_controls_encode(0, [0.0, 0.0, 0.0, 0.6] + [0.0] * 12, 0, 1)
            sock.send(encoder.pack(encoder.mav.heartbeat_encode(18, 8, 0, 0, 0)))
            seen, last_us = 0, 0
            warmup = min(200, frames // 10)
            while seen < frames + warmup:
                if seen == warmup:
                    t0, cpu_sim0, cpu_me0, first_us = time.perf_counter(), _cpu_s(sim.pid), time.process_time(), last_us
                data = _receive(sock, RESPONDER_SPIN_S)
                for msg in parser.parse(data if decode_all else _frame_end_only(data)):
                    if msg.get_type() == "HIL_STATE_QUATERNION":
                        seen += 1
                        last_us = msg.time_usec
                        answer.time_usec = msg.time_usec
                        sock.send(encoder.pack(answer))
            wall = time.perf_counter() - t0
            cpu_sim, cpu_me = _cpu_s(sim.pid) - cpu_sim0, time.process_time() - cpu_me0
        finally:
            sock.close()
        stats = sim.stats()
    return {
        "x_real_time": (last_us - first_us) / 1e6 / wall,
        "frames_per_s": frames / wall,
        "wall_us": wall / frames * 1e6,
        "sim_cpu_us": cpu_sim / frames * 1e6,
        "responder_cpu_us": cpu_me / frames * 1e6,
        "messages_per_frame": stats["messages_out"] / stats["lockstep_frames"],
        "timeouts": stats["lockstep_timeouts"],
    }


def in_process(rate_hz: float, frames: int) -> dict[str, float]:
    config = SimConfig(lockstep=True, control_rate_hz=rate_hz)
    with Simulator(config) as sim:
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        sink.setblocking(False)
        sim._peers[sink.getsockname()] = time.monotonic()  # a peer that never reads
        encoder = Encoder(system_id=255, component_id=191)
        packet = encoder.pack(encoder.mav.hil_actuator_controls_encode(0, [0.0, 0.0, 0.0, 0.6] + [0.0] * 12, 0, 1))
        steps = config.steps_per_frame
        t0 = time.perf_counter()
        for k in range(frames):
            sim._emit_frame()
            for msg in sim._parser.parse(packet):
                sim._handle(msg)
            sim._advance_to(sim.vehicle.steps + steps, emit=False)
            if k % 64 == 0:
                try:
                    while True:
                        sink.recv(65535)
                except BlockingIOError:
                    pass
        frame_us = (time.perf_counter() - t0) / frames * 1e6
        sink.close()
        vehicle = sim.vehicle
        t0 = time.perf_counter()
        for _ in range(frames):
            vehicle.step(steps)
        physics_us = (time.perf_counter() - t0) / frames * 1e6
    period_s = 1.0 / rate_hz
    return {
        "frame_us": frame_us,
        "x_frame": period_s / (frame_us * 1e-6),
        "physics_us": physics_us,
        "physics_steps_per_s": steps / (physics_us * 1e-6),
        "x_physics": period_s / (physics_us * 1e-6),
    }


def _median(runs: list[dict[str, float]]) -> dict[str, float]:
    return {key: statistics.median(run[key] for run in runs) for key in runs[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6000, help="frames per run (default 6000)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; median and best shown (default 3)")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2-core machine shared with other work)")
    print(f"{'control':>8} {'datagrams':>10} {'decode':>6} {'median':>8} {'best':>7} {'goal':>6} {'ok':>3} {'wall/frame':>11} "
          f"{'sim cpu':>8} {'resp cpu':>9} {'msgs':>5} | {'in-proc frame':>14} {'x':>6} {'physics':>8} {'steps/s':>9} {'x':>7}")
    for rate in (50.0, 100.0):
        local = _median([in_process(rate, args.frames) for _ in range(args.repeat)])
        for pack, decode_all in ((False, True), (True, True), (True, False)):
            runs = [over_udp(rate, args.frames, pack_frames=pack, decode_all=decode_all) for _ in range(args.repeat)]
            udp = _median(runs)
            best = max(run["x_real_time"] for run in runs)
            goal = GOALS_X[rate]
            print(
                f"{rate:6.0f}Hz {'per frame' if pack else 'per msg':>10} {'all' if decode_all else 'end':>6} "
                f"{udp['x_real_time']:7.1f}x {best:6.1f}x {goal:5.0f}x "
                f"{'yes' if udp['x_real_time'] >= goal else 'NO':>3} {udp['wall_us']:9.0f}us {udp['sim_cpu_us']:6.0f}us "
                f"{udp['responder_cpu_us']:7.0f}us {udp['messages_per_frame']:5.2f} | {local['frame_us']:12.0f}us "
                f"{local['x_frame']:5.0f}x {local['physics_us']:6.1f}us {local['physics_steps_per_s']:9.0f} {local['x_physics']:6.0f}x"
            )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("median/best = simulated s per wall s over UDP (ok judged on the median); sim/resp cpu = CPU per frame")
    print("in each process (user+system); in-proc frame = the simulator's own work per frame without the network")
    print("(one datagram per message); physics = vehicle.step for one control period.")


if __name__ == "__main__":
    main()
