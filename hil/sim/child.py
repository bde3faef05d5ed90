"""Entry point of the simulator's own process (``python -m hil.sim.child``), used by
:func:`hil.sim.process.run_simulator_process`.

Protocol on the pipes: the parent writes a 4-byte little-endian length and
the pickled :class:`~hil.sim.config.SimConfig` to stdin; the child answers one
JSON line on stdout, ``{"ready": PORT}`` or ``{"error": "..."}``. After that
the parent writes JSON lines ``"stats"`` (answered with ``{"stats": {...}}``)
or ``"stop"``; end of stdin also stops the child.
"""

from __future__ import annotations

import json
import os
import pickle
import select
import signal
import struct
import sys

from hil.mavlink.errors import MavlinkError
from hil.sim.config import SimConfig
from hil.sim.errors import SimError
from hil.sim.simulator import Simulator


def _reply(obj: object) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stdin = sys.stdin.buffer
    (length,) = struct.unpack("<I", stdin.read(4))
    config = pickle.loads(stdin.read(length))
    if not isinstance(config, SimConfig):
        _reply({"error": f"expected a SimConfig, got {type(config).__name__}"})
        return 1
    try:
        simulator = Simulator(config)
        simulator.open()
    except (SimError, MavlinkError) as exc:
        _reply({"error": str(exc)})
        return 1
    fd = stdin.fileno()
    os.set_blocking(fd, False)
    pending = b""
    stopping = False

    def stop() -> bool:
        return stopping

    def housekeeping() -> None:
        nonlocal pending, stopping
        readable, _, _ = select.select([fd], [], [], 0.0)
        if not readable:
            return
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return
        if not chunk:
            stopping = True
            return
        pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            request = json.loads(line)
            if request == "stats":
                _reply({"stats": simulator.stats()})
            elif request == "stop":
                stopping = True

    with simulator:
        _reply({"ready": simulator.port})
        simulator.run(stop, housekeeping=housekeeping)
    return 0


if __name__ == "__main__":
    sys.exit(main())
