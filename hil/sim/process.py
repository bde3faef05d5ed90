"""Run the simulator beside the caller: in its own process, or in a thread.

:func:`run_simulator_process` is what tests and the flying demo use: it
starts ``python -m hil.sim.child`` (its own interpreter, so its pacing does not
share a GIL with the caller, and no ``if __name__ == "__main__"`` guard is
needed in the caller), hands it the pickled :class:`SimConfig` on stdin,
waits until it reports its bound port, yields a :class:`SimProcess` and on
exit asks the child to stop, then terminates and finally kills it, each step
bounded. Requests and answers after start-up are JSON lines on the child's
stdin/stdout (:mod:`hil.sim.child`).

:func:`run_simulator_thread` runs it in a daemon thread of the caller's
process, for tests where starting an interpreter would cost more than the
test (lockstep, where the caller's pace is the simulator's anyway).
"""

from __future__ import annotations

import json
import os
import pickle
import select
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hil.sim.config import SimConfig
from hil.sim.errors import SimError
from hil.sim.simulator import Simulator

_LENGTH = struct.Struct("<I")


class SimProcess:
    """Handle on a simulator running in a child process."""

    def __init__(self, process: subprocess.Popen, config: SimConfig, port: int) -> None:
        self._process = process
        self.config = config
        self.port = port
        self._lock = threading.Lock()

    @property
    def connect_url(self) -> str:
        """pymavlink connection string for a client, e.g. ``udpout:127.0.0.1:14560``."""
        return f"udpout:{self.config.listen_host}:{self.port}"

    @property
    def alive(self) -> bool:
        return self._process.poll() is None

    @property
    def pid(self) -> int:
        return self._process.pid

    def stats(self, *, timeout_s: float = 5.0) -> dict[str, Any]:
        """The child's :meth:`Simulator.stats` (answered within about 50 ms)."""
        with self._lock:
            try:
                self._process.stdin.write(b'"stats"\n')
                self._process.stdin.flush()
            except OSError as exc:
                raise SimError(f"simulator process {self.pid} is gone (exit code {self._process.poll()})") from exc
            answer = _read_line(self._process, timeout_s)
        if "stats" not in answer:
            raise SimError(f"simulator process {self.pid} answered {answer!r} to a stats request")
        return answer["stats"]

    def stop(self, *, timeout_s: float = 5.0) -> int | None:
        """Ask the child to stop; terminate, then kill, if it does not. Returns its exit code."""
        process = self._process
        if process.poll() is None:
            try:
                with self._lock:
                    process.stdin.write(b'"stop"\n')
                    process.stdin.flush()
            except OSError:
                pass
        _finish(process, timeout_s)
        return process.returncode


def _read_line(process: subprocess.Popen, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    stdout = process.stdout
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise SimError(f"simulator process {process.pid} did not answer within {timeout_s} s")
        readable, _, _ = select.select([stdout], [], [], remaining)
        if readable:
            line = stdout.readline()
            if not line:
                raise SimError(f"simulator process {process.pid} exited (exit code {process.poll()})")
            return json.loads(line)


def _finish(process: subprocess.Popen, timeout_s: float) -> None:
    for action in (None, process.terminate, process.kill):
        if process.poll() is not None:
            break
        if action is not None:
            action()
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            continue
    for stream in (process.stdin, process.stdout):
        if stream is not None:
            try:
                stream.close()
            except OSError:
                pass


@contextmanager
def run_simulator_process(config: SimConfig | None = None, *, start_timeout_s: float = 60.0) -> Iterator[SimProcess]:
    """Start the simulator in its own process; yield a :class:`SimProcess`; stop it.

    ``config`` defaults to ``SimConfig()`` (paper aircraft, real time, a free
    loopback port). Raises :class:`SimError` if the child does not report a
    bound socket within ``start_timeout_s`` or reports an error.
    """
    config = SimConfig() if config is None else config
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    process = subprocess.Popen(
        [sys.executable, "-m", "hil.sim.child"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
    )
    try:
        blob = pickle.dumps(config)
        process.stdin.write(_LENGTH.pack(len(blob)) + blob)
        process.stdin.flush()
        answer = _read_line(process, start_timeout_s)
        if "ready" not in answer:
            raise SimError(f"the simulator process failed to start: {answer.get('error', answer)}")
        handle = SimProcess(process, config, int(answer["ready"]))
    except (OSError, ValueError) as exc:
        _finish(process, 5.0)
        raise SimError(f"the simulator process failed to start: {exc}") from exc
    except BaseException:
        _finish(process, 5.0)
        raise
    try:
        yield handle
    finally:
        handle.stop()


@contextmanager
def run_simulator_thread(config: SimConfig | None = None) -> Iterator[Simulator]:
    """Run the simulator in a daemon thread of this process; yield it (bound); stop and close it."""
    config = SimConfig() if config is None else config
    stop_event = threading.Event()
    errors: list[BaseException] = []
    with Simulator(config) as simulator:

        def target() -> None:
            try:
                simulator.run(stop_event.is_set)
            except BaseException as exc:  # noqa: BLE001 - anything the thread dies of is reported to the caller on exit
                errors.append(exc)

        thread = threading.Thread(target=target, name="hil-simulator", daemon=True)
        thread.start()
        try:
            yield simulator
        finally:
            stop_event.set()
            thread.join(5.0)
    if errors:
        raise SimError(f"the simulator thread failed: {errors[0]!r}") from errors[0]
    if thread.is_alive():
        raise SimError("the simulator thread did not stop within 5 s")
