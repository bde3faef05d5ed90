"""Benchmark of the fixed-rate loop against the real simulator over UDP.

    PYTHONPATH=. python benchmarks/bench_loop.py            # 30 s per run (about 9 min)
    PYTHONPATH=. python benchmarks/bench_loop.py --quick    # 5 s per run
    PYTHONPATH=. python benchmarks/bench_loop.py --sched-fifo   # the default rows must get SCHED_FIFO
    PYTHONPATH=. python benchmarks/bench_loop.py --no-pin   # let the kernel place simulator and loop

Side by side, each against a fresh built-in simulator (``hil``, its own
process, real time, telemetry requested at the loop rate):

* this loop (``autopilot.runner.fly``: absolute deadlines, sleep in
  ``select`` until the spin margin before the deadline, then spin) at 50,
  100 and 400 Hz, twice: with the default config (``sched_policy = "auto"``:
  SCHED_FIFO when permitted, as for root here) and with ``sched_policy =
  "other"`` (what a user without the permission gets). Both have the 1 ns
  timer slack, the memory lock when permitted and the learned spin margin.
  The ``policy`` column is what the loop thread really ran under (read in
  the loop at its first tick), and each goal is judged per policy, labelled.
  Once aligned to the telemetry, the default loop runs a tick as soon as
  its fresh telemetry is in (``tick_on_telemetry``); a third config at 100
  and 400 Hz (``deadlines``) turns that off, so every tick waits for its
  deadline and the timer-wake goals are judged over whole runs;
* a naive loop at the same rates: ``time.sleep(period)`` after each tick,
  same Bridge, same link, same reads, the normal policy.

With two CPUs or more (``--pin``, the default) the simulator's process runs
on the last CPU and the flying thread on the others (as ``autopilot fly``
places its built-in simulator): on one machine a
spinning SCHED_FIFO loop otherwise takes the CPU the simulator needs to send
the next sample on time, which no real vehicle (its own hardware) does.

Per run: wake-up lateness p50/p99/p99.9/max (this loop: timer wake minus the
absolute deadline, over the ticks that waited for their deadline; naive:
wake minus the instant it asked to wake), achieved rate (ticks over the
span of the tick instants) and its error, overruns (deadlines skipped), CPU
per tick and share of one core (process CPU time from the first tick to the
last, no recorder; the one-off start of a flight, waiting for the vehicle
and locking memory, about 20 ms, is not in it), telemetry-to-command
latency p50/p99 (the kernel's arrival of the freshest measurement the tick
used to the command sent; in real time this includes any wait for the
tick), and for the ticks run on their telemetry their share and reaction
(wake minus that telemetry's arrival: reading and decoding it). This loop
aligns its deadline grid to the telemetry's arrival phase 1.5 s into the
flight, and again if the phase moves (:class:`autopilot.timing.PhaseAligner`):
those steps are deliberate, so its achieved rate and telemetry-to-command
figures are taken from the first tick on the last aligned grid; lateness,
overruns and CPU cover the whole run.

Then lockstep with logging on (a real MCAP file): simulated seconds per
wall-clock second at 50 and 100 Hz, and frame-to-command latency (the
kernel's arrival of the frame's HIL_STATE_QUATERNION to the answer sent):
the loop's own processing, without a sampling wait.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("XDG_CONFIG_HOME", tempfile.mkdtemp(prefix="bench-loop-config-"))

from autopilot.bridge import Bridge  # noqa: E402
from autopilot.config import FlyConfig, LinkConfig, TimingConfig  # noqa: E402
from autopilot.link import MavlinkLink  # noqa: E402
from autopilot.loop_link import LoopLink, wait_for_vehicle  # noqa: E402  (the same reads the loop does)
from autopilot.realtime_os import split_cpus_for_simulator  # noqa: E402
from autopilot.recording import NullRecorder  # noqa: E402
from autopilot.runner import fly  # noqa: E402
from autopilot.scenario import parse_scenario_toml  # noqa: E402
from design.aircraft_file import builtin_aircraft_path, read_aircraft_file  # noqa: E402
from design.controller_file import controller_document, parse_controller_document  # noqa: E402
from design.pipeline import design_controller  # noqa: E402
from hil.sim import SimConfig, run_simulator_process  # noqa: E402

RATES_HZ = (50.0, 100.0, 400.0)
HOLD = "name = 'hold'\nduration_s = 3600.0\n"


def _controller(rate_hz: float):
    import json

    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    text = json.dumps(controller_document(design_controller(aircraft, rate_hz=rate_hz)), sort_keys=True)
    return parse_controller_document(text, source=f"paper at {rate_hz:g} Hz"), text


def _sim(rate_hz: float, *, lockstep: bool) -> SimConfig:
    physics = float(np.ceil(500.0 / rate_hz) * rate_hz)
    rates = {"ATTITUDE": rate_hz, "VFR_HUD": rate_hz, "HIL_STATE_QUATERNION": rate_hz if lockstep else 10.0}
    return SimConfig(
        lockstep=lockstep, turbulence="off", sensor_noise=False, control_rate_hz=rate_hz,
        physics_rate_hz=physics, rates_hz=rates,
    )


#: ``--pin`` (default with two CPUs or more): the simulator's process on one CPU, the flying thread on the
#: others, as ``autopilot fly`` places its built-in simulator (:func:`autopilot.realtime_os.split_cpus_for_simulator`).
PIN: dict = {"placement": None, "all": None}


def _placement() -> tuple[int, tuple[int, ...]] | None:
    return PIN["placement"]


def _pin_sim(sim) -> None:
    if (placement := _placement()) is not None:
        os.sched_setaffinity(sim.pid, {placement[0]})


def _loop_cpus() -> tuple[int, ...] | None:
    placement = _placement()
    return None if placement is None else placement[1]


def _pct(values: np.ndarray, q: float) -> float:
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if len(values) else float("nan")


def _policy_name(policy: int, priority: int) -> str:
    return f"FIFO {priority}" if policy == os.SCHED_FIFO else "OTHER" if policy == os.SCHED_OTHER else str(policy)


def _steal_and_total_jiffies() -> tuple[int, int]:
    """The machine's CPU time stolen by the hypervisor, and all CPU time, from /proc/stat (0, 0 elsewhere)."""
    try:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = [int(v) for v in stat.readline().split()[1:]]
    except OSError:
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


class _TickCpu:
    """``on_tick``: process CPU and monotonic time at the first and the latest tick, the thread's policy,
    and the host's steal over the run."""

    def __init__(self) -> None:
        self.first: tuple[float, int] | None = None
        self.last: tuple[float, int] = (0.0, 0)
        self.policy = "?"
        self.stat0 = (0, 0)

    def __call__(self, out) -> None:
        now = (time.process_time(), time.monotonic_ns())
        if self.first is None:
            self.first = now
            self.policy = _policy_name(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            self.stat0 = _steal_and_total_jiffies()
        self.last = now

    def cpu_and_wall_s(self) -> tuple[float, float]:
        return self.last[0] - self.first[0], (self.last[1] - self.first[1]) / 1e9

    def steal_pct(self) -> float:
        steal, total = _steal_and_total_jiffies()
        elapsed = total - self.stat0[1]
        return 100.0 * (steal - self.stat0[0]) / elapsed if elapsed > 0 else float("nan")


def _learned_spin_us(events) -> float:
    for _, name, _, message in events:
        found = re.match(r"spin margin (\d+) µs", message) if name == "realtime" else None
        if found:
            return float(found.group(1))
    return float("nan")


def run_this_loop(
    controller,
    rate_hz: float,
    duration_s: float,
    *,
    sched_policy: str = "auto",
    cpu_dma_latency_us: int | None = None,
    tick_on_telemetry: bool = True,
) -> dict[str, float]:
    scenario = parse_scenario_toml(HOLD, source="hold")
    config = FlyConfig(
        timing=TimingConfig(rate_hz=rate_hz, sched_policy=sched_policy, cpu_dma_latency_us=cpu_dma_latency_us, cpu_affinity=_loop_cpus(), tick_on_telemetry=tick_on_telemetry),
        link=LinkConfig(heartbeat_wait_s=30.0),
    )
    tick_cpu = _TickCpu()
    with run_simulator_process(_sim(rate_hz, lockstep=False)) as sim:
        _pin_sim(sim)
        bridge = Bridge(controller, scenario, config)
        with MavlinkLink(sim.connect_url) as link:
            result = fly(bridge, link, NullRecorder(), duration_s=duration_s, on_tick=tick_cpu)
    s = result.series
    ticks = np.asarray(s.tick_mono_ns, dtype=np.int64)
    cpu_s, wall_s = tick_cpu.cpu_and_wall_s()
    # rate and telemetry-to-command from the first tick on the (last) aligned grid: the deliberate phase steps excluded
    steady = result.aligned_at_tick or 0
    early = np.asarray(s.early, dtype=bool)
    lateness = np.asarray(s.lateness_us)
    row = _row(
        "this loop", rate_hz, lateness[~early], ticks, result.overruns, cpu_s, wall_s,
        np.asarray(s.telemetry_to_command_us)[steady:], rate_ticks_ns=ticks[steady:],
    )
    row["early_pct"] = 100.0 * early[steady:].mean() if len(early) > steady else float("nan")
    row["react_p50_us"], row["react_p99_us"] = _pct(lateness[early], 50), _pct(lateness[early], 99)
    row["alignments"] = result.alignments
    row["aligned_at_tick"] = steady
    row["policy"] = tick_cpu.policy
    row["config"] = (
        f"sched_policy={sched_policy}" + ("" if cpu_dma_latency_us is None else f",dma={cpu_dma_latency_us}")
        + ("" if tick_on_telemetry else ",deadlines")
    )
    row["settings"] = "; ".join(e[3] for e in s.events if e[1] == "realtime" and not e[3].startswith("spin margin"))
    row["spin_us"] = _learned_spin_us(s.events)
    row["steal_pct"] = tick_cpu.steal_pct()
    return row


def run_naive_loop(controller, rate_hz: float, duration_s: float) -> dict[str, float]:
    scenario = parse_scenario_toml(HOLD, source="hold")
    config = FlyConfig(timing=TimingConfig(rate_hz=rate_hz), link=LinkConfig(heartbeat_wait_s=30.0))
    period_s = 1.0 / rate_hz
    with run_simulator_process(_sim(rate_hz, lockstep=False)) as sim:
        _pin_sim(sim)
        if _placement() is not None:
            os.sched_setaffinity(0, set(_loop_cpus()))
        bridge = Bridge(controller, scenario, config)
        with MavlinkLink(sim.connect_url) as link:
            io = LoopLink(bridge, link, NullRecorder(), time.monotonic_ns)
            wait_for_vehicle(io, config.link.heartbeat_wait_s)
            lateness, ticks, t2c = [], [], []
            tick_cpu = _TickCpu()
            start = time.monotonic_ns()
            k = 0
            while True:
                asked = time.monotonic_ns() + round(period_s * 1e9)
                time.sleep(period_s)
                wake = time.monotonic_ns()
                if wake - start > duration_s * 1e9:
                    break
                io.drain()
                tick_ns = time.monotonic_ns()
                out = bridge.tick(tick_ns, k * period_s)
                sent = io.send(out)
                lateness.append((wake - asked) / 1e3)
                ticks.append(tick_ns)
                arrival = out.telemetry_arrival_mono_ns
                t2c.append(np.nan if arrival is None else (sent - arrival) / 1e3)
                tick_cpu(out)
                k += 1
            cpu_s, wall_s = tick_cpu.cpu_and_wall_s()
            steal_pct = tick_cpu.steal_pct()
            io.send(bridge.stop(time.monotonic_ns(), "benchmark end"))
    row = _row(
        "naive sleep", rate_hz, np.array(lateness), np.array(ticks, dtype=np.int64), 0, cpu_s, wall_s, np.array(t2c)
    )
    if _placement() is not None:
        os.sched_setaffinity(0, PIN["all"])
    row["policy"] = tick_cpu.policy
    row["config"] = "time.sleep"
    row["early_pct"] = row["react_p50_us"] = row["react_p99_us"] = float("nan")
    row["alignments"] = 0
    row["spin_us"] = float("nan")
    row["steal_pct"] = steal_pct
    return row


def _row(name, rate_hz, lateness_us, ticks_ns, overruns, cpu_s, wall_s, t2c_us, rate_ticks_ns=None) -> dict[str, float]:
    rate_ticks_ns = ticks_ns if rate_ticks_ns is None else rate_ticks_ns
    span_s = (rate_ticks_ns[-1] - rate_ticks_ns[0]) / 1e9
    achieved = (len(rate_ticks_ns) - 1) / span_s
    return {
        "loop": name,
        "rate_hz": rate_hz,
        "ticks": len(ticks_ns),
        "late_p50_us": _pct(lateness_us, 50),
        "late_p99_us": _pct(lateness_us, 99),
        "late_p999_us": _pct(lateness_us, 99.9),
        "late_max_us": float(np.nanmax(lateness_us)),
        "achieved_hz": achieved,
        "rate_error_pct": 100.0 * (achieved - rate_hz) / rate_hz,
        "overruns": overruns,
        "cpu_per_tick_us": 1e6 * cpu_s / max(len(ticks_ns) - 1, 1),
        "cpu_pct": 100.0 * cpu_s / wall_s,
        "t2c_p50_us": _pct(t2c_us, 50),
        "t2c_p99_us": _pct(t2c_us, 99),
    }


def run_lockstep(controller, controller_text: str, rate_hz: float, flight_s: float) -> dict[str, float]:
    from logs.recorder import McapRecorder

    scenario = parse_scenario_toml(
        f"name = 'steps'\nduration_s = {flight_s}\n[[airspeed_m_s]]\nkind = 'step'\nat_s = 1.0\ndelta = 0.5\n",
        source="steps",
    )
    config = FlyConfig(timing=TimingConfig(rate_hz=rate_hz, lockstep=True), link=LinkConfig(heartbeat_wait_s=30.0))
    if _placement() is not None:
        os.sched_setaffinity(0, set(_loop_cpus()))  # the runner applies cpu_affinity in real time only
    with tempfile.TemporaryDirectory() as folder, run_simulator_process(_sim(rate_hz, lockstep=True)) as sim:
        _pin_sim(sim)
        bridge = Bridge(controller, scenario, config)
        recorder = McapRecorder.create(
            Path(folder) / "bench.mcap",
            aircraft_name="paper-1985",
            attachments={"controller.json": controller_text.encode(), "config.toml": config.to_toml().encode()},
        )
        try:
            with MavlinkLink(sim.connect_url) as link:
                result = fly(bridge, link, recorder, duration_s=flight_s)
        finally:
            recorder.close()
        size = (Path(folder) / "bench.mcap").stat().st_size
    if _placement() is not None:
        os.sched_setaffinity(0, PIN["all"])
    compute = np.asarray(result.series.compute_us)
    # Lockstep lateness is frame arrival to tick snapshot; with compute (snapshot to sent) it is frame to command.
    frame_to_command = np.asarray(result.series.lateness_us) + compute
    return {
        "rate_hz": rate_hz,
        "ticks": result.ticks,
        "realtime_factor": result.flight_time_s / result.wall_s,
        "f2c_p50_us": _pct(frame_to_command, 50),
        "f2c_p99_us": _pct(frame_to_command, 99),
        "compute_p50_us": _pct(compute, 50),
        "log_bytes": size,
        "dropped": recorder.dropped,
    }


#: The ablation (``--ablation``): each latency mechanism of this loop turned off alone, against all of them on,
#: at 100 Hz. Name -> (TimingConfig keys, pin the simulator, Python's collector between ticks).
ABLATION: dict[str, tuple[dict, bool, bool]] = {
    "all on": ({}, True, True),
    "-tick_on_telem": ({"tick_on_telemetry": False}, True, True),
    "-spin margin": ({"spin_us": 0.0, "spin_adaptive": False}, True, True),
    "-gc collector": ({}, True, False),
    "-SCHED_FIFO": ({"sched_policy": "other"}, True, True),
    "-pinning": ({}, False, True),
}


class _AutomaticCollector:
    """Python's own automatic collection left on (the ablation of :class:`autopilot.collector.SlackCollector`)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def collect(self) -> None:
        return None

    def describe(self) -> str:
        return "garbage collection automatic (CPython's thresholds, inside ticks)"


def _ablation_samples(controller, rate_hz: float, duration_s: float, timing: dict, *, pin: bool, collector: bool):
    """One flight of this loop with ``timing`` over the defaults: its per-tick arrays, CPU and wall seconds."""
    import autopilot.loop_link as loop_link_module

    scenario = parse_scenario_toml(HOLD, source="hold")
    affinity = {"cpu_affinity": _loop_cpus()} if pin else {}
    config = FlyConfig(timing=TimingConfig(rate_hz=rate_hz, **{**affinity, **timing}), link=LinkConfig(heartbeat_wait_s=30.0))
    tick_cpu = _TickCpu()
    slack_collector = loop_link_module.SlackCollector
    if not collector:
        loop_link_module.SlackCollector = _AutomaticCollector
    try:
        with run_simulator_process(_sim(rate_hz, lockstep=False)) as sim:
            if pin:
                _pin_sim(sim)
            bridge = Bridge(controller, scenario, config)
            with MavlinkLink(sim.connect_url) as link:
                result = fly(bridge, link, NullRecorder(), duration_s=duration_s, on_tick=tick_cpu)
    finally:
        loop_link_module.SlackCollector = slack_collector
    s = result.series
    steady = result.aligned_at_tick or 0
    early = np.asarray(s.early, dtype=bool)
    cpu_s, wall_s = tick_cpu.cpu_and_wall_s()
    return {
        "lateness_us": np.asarray(s.lateness_us)[~early],
        "t2c_us": np.asarray(s.telemetry_to_command_us)[steady:],
        "early": early[steady:],
        "ticks": len(s.tick_mono_ns),
        "overruns": result.overruns,
        "cpu_s": cpu_s,
        "wall_s": wall_s,
        "policy": tick_cpu.policy,
        "steal_pct": tick_cpu.steal_pct(),
    }


def run_ablation(controller, rate_hz: float, round_s: float, rounds: int) -> list[dict]:
    """Every :data:`ABLATION` config, ``rounds`` times in turn (``round_s`` each), so that a host whose load
    drifts loads them alike; each row pools its rounds."""
    pooled: dict[str, list[dict]] = {name: [] for name in ABLATION}
    for k in range(rounds):
        names = list(ABLATION) if k % 2 == 0 else list(reversed(ABLATION))
        for name in names:
            timing, pin, collector = ABLATION[name]
            pooled[name].append(_ablation_samples(controller, rate_hz, round_s, timing, pin=pin, collector=collector))
        print(f"  ablation round {k + 1}/{rounds} done", file=sys.stderr)
    rows = []
    for name, runs in pooled.items():
        t2c = np.concatenate([r["t2c_us"] for r in runs])
        late = np.concatenate([r["lateness_us"] for r in runs])
        early = np.concatenate([r["early"] for r in runs])
        ticks = sum(r["ticks"] for r in runs)
        rows.append({
            "name": name, "rate_hz": rate_hz, "ticks": ticks,
            "t2c_p50_us": _pct(t2c, 50), "t2c_p99_us": _pct(t2c, 99),
            "late_p50_us": _pct(late, 50), "late_p99_us": _pct(late, 99),
            "early_pct": 100.0 * early.mean() if len(early) else float("nan"),
            "overruns": sum(r["overruns"] for r in runs),
            "cpu_per_tick_us": 1e6 * sum(r["cpu_s"] for r in runs) / max(ticks - len(runs), 1),
            "cpu_pct": 100.0 * sum(r["cpu_s"] for r in runs) / sum(r["wall_s"] for r in runs),
            "policy": "/".join(sorted({r["policy"] for r in runs})),
            "steal_pct": float(np.mean([r["steal_pct"] for r in runs])),
        })
    return rows


def print_ablation(rows: list[dict], round_s: float, rounds: int) -> None:
    """The ablation table, and what each mechanism buys: the cut in telemetry-to-command p99 with it on."""
    print(f"\nAblation at {rows[0]['rate_hz']:g} Hz, the same run: each latency mechanism off alone, {rounds} rounds "
          f"of {round_s:g} s per config, interleaved (rows pool their rounds):\n")
    head = (f"{'config':<15} {'policy':<8} {'ticks':>6} {'t2c p50':>8} {'t2c p99':>8} {'late p50':>9} {'p99':>7} "
            f"{'early %':>7} {'overruns':>8} {'cpu/tick':>9} {'cpu %':>6} {'steal %':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:<15} {r['policy']:<8} {r['ticks']:>6} {r['t2c_p50_us']:>8.0f} {r['t2c_p99_us']:>8.0f} "
              f"{r['late_p50_us']:>9.1f} {r['late_p99_us']:>7.1f} {r['early_pct']:>7.1f} {r['overruns']:>8} "
              f"{r['cpu_per_tick_us']:>9.1f} {r['cpu_pct']:>6.2f} {r['steal_pct']:>7.2f}")
    print("(µs; t2c from the last alignment on, lateness over the ticks that waited for their deadline; "
          "each '-' row is 'all on' with that one mechanism off)\n")
    base = rows[0]
    for r in rows[1:]:
        cut = 100.0 * (r["t2c_p99_us"] - base["t2c_p99_us"]) / r["t2c_p99_us"]
        cpu = base["cpu_per_tick_us"] - r["cpu_per_tick_us"]
        print(f"  {r['name'][1:]:<14} cuts t2c p99 by {cut:+6.1f} % ({r['t2c_p99_us']:.0f} -> {base['t2c_p99_us']:.0f} µs), "
              f"late p99 {r['late_p99_us']:.0f} -> {base['late_p99_us']:.0f} µs, costs {cpu:+.1f} µs CPU per tick")


def run_low_cpu(controller, rate_hz: float, duration_s: float) -> list[dict]:
    """The ``low-cpu`` timing mode against the default ``low-latency`` one, one flight each at ``rate_hz``."""
    rows = []
    for mode in ("low-cpu", "low-latency"):
        r = _ablation_samples(controller, rate_hz, duration_s, {"mode": mode}, pin=True, collector=True)
        rows.append({
            "mode": mode, "rate_hz": rate_hz, "ticks": r["ticks"], "policy": r["policy"],
            "late_p50_us": _pct(r["lateness_us"], 50), "late_p99_us": _pct(r["lateness_us"], 99),
            "late_max_us": float(np.nanmax(r["lateness_us"])), "overruns": r["overruns"],
            "t2c_p50_us": _pct(r["t2c_us"], 50), "t2c_p99_us": _pct(r["t2c_us"], 99),
            "cpu_per_tick_us": 1e6 * r["cpu_s"] / max(r["ticks"] - 1, 1), "cpu_pct": 100.0 * r["cpu_s"] / r["wall_s"],
            "steal_pct": r["steal_pct"],
        })
    return rows


def print_low_cpu(rows: list[dict], duration_s: float) -> list[tuple[str, float, float]]:
    """The timing modes side by side, and the low-CPU mode's goals."""
    print(f"\nTiming modes at {rows[0]['rate_hz']:g} Hz, {duration_s:g} s each (cpu: the process's user + system time, "
          "getrusage, from the first tick to the last):\n")
    head = (f"{'mode':<12} {'policy':<8} {'ticks':>6} {'late p50':>9} {'p99':>7} {'max':>7} {'overruns':>8} "
            f"{'t2c p50':>8} {'t2c p99':>8} {'cpu/tick':>9} {'cpu %':>6} {'steal %':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['mode']:<12} {r['policy']:<8} {r['ticks']:>6} {r['late_p50_us']:>9.1f} {r['late_p99_us']:>7.0f} "
              f"{r['late_max_us']:>7.0f} {r['overruns']:>8} {r['t2c_p50_us']:>8.0f} {r['t2c_p99_us']:>8.0f} "
              f"{r['cpu_per_tick_us']:>9.1f} {r['cpu_pct']:>6.2f} {r['steal_pct']:>7.2f}")
    low = rows[0]
    return [
        (f"[low-cpu, {low['policy']}] CPU <= 2 % of one core at {low['rate_hz']:g} Hz", low["cpu_pct"], 2.0),
        (f"[low-cpu, {low['policy']}] timer-wake lateness p99 < 1000 µs at {low['rate_hz']:g} Hz",
         low["late_p99_us"], 1000.0),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 s per run instead of 30 s")
    parser.add_argument(
        "--sched-fifo", action="store_true",
        help="the default rows with sched_policy = fifo (refused without the permission) instead of auto",
    )
    parser.add_argument(
        "--cpu-dma-latency", type=int, default=None, metavar="US",
        help="the default rows with cpu_dma_latency_us = US (root; machine-wide while they run; off)",
    )
    parser.add_argument(
        "--pin", action=argparse.BooleanOptionalAction, default=(os.cpu_count() or 1) >= 2,
        help="real-time rows: the simulator on the first CPU, the flying thread on the last "
        "(default with two CPUs or more; --no-pin lets the kernel place them)",
    )
    parser.add_argument("--ablation-only", action="store_true", help="only the ablation table (about 5 min; 1 with --quick)")
    args = parser.parse_args()
    PIN["all"] = os.sched_getaffinity(0)
    PIN["placement"] = split_cpus_for_simulator(PIN["all"]) if args.pin else None
    duration_s = 5.0 if args.quick else 30.0
    controllers = {rate: _controller(rate) for rate in RATES_HZ}
    round_s, rounds = (2.5 if args.quick else 10.0), 3
    ablation = run_ablation(controllers[100.0][0], 100.0, round_s, rounds)
    low_cpu = run_low_cpu(controllers[50.0][0], 50.0, duration_s)
    if args.ablation_only:
        print_ablation(ablation, round_s, rounds)
        _print_goals(print_low_cpu(low_cpu, duration_s), [])
        return 0
    default_policy = "fifo" if args.sched_fifo else "auto"
    rows = []
    for rate in RATES_HZ:
        rows.append(run_this_loop(
            controllers[rate][0], rate, duration_s, sched_policy=default_policy, cpu_dma_latency_us=args.cpu_dma_latency
        ))
        rows.append(run_this_loop(controllers[rate][0], rate, duration_s, sched_policy="other"))
        if rate in (100.0, 400.0):  # every tick on its deadline: the timer-wake goals over whole runs
            rows.append(run_this_loop(
                controllers[rate][0], rate, duration_s, sched_policy=default_policy, tick_on_telemetry=False
            ))
        rows.append(run_naive_loop(controllers[rate][0], rate, duration_s))
        print(f"  done {rate:g} Hz", file=sys.stderr)
    flight_s = 30.0 if args.quick else 120.0
    lock = [run_lockstep(*controllers[rate], rate, flight_s) for rate in (50.0, 100.0)]

    where = _placement()
    placement = ("placed by the kernel (--no-pin)" if where is None
                 else f"simulator on CPU {where[0]}, flying thread on CPUs {list(where[1])}")
    print(f"\nReal time against the simulator over UDP, {duration_s:g} s per run "
          f"(policy: what the loop thread ran under; {placement}):\n")
    head = (f"{'loop':<12} {'config':<19} {'policy':<8} {'Hz':>5} {'ticks':>6} {'late p50':>9} {'p99':>8} {'p99.9':>8} "
            f"{'max':>8} {'achieved Hz':>12} {'err %':>8} {'overruns':>8} {'cpu/tick':>9} {'cpu %':>6} "
            f"{'t2c p50':>8} {'t2c p99':>8} {'early %':>7} {'react p50':>9} {'p99':>6} {'align':>5} {'spin':>5} "
            f"{'steal %':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['loop']:<12} {r['config']:<19} {r['policy']:<8} {r['rate_hz']:>5.0f} {r['ticks']:>6} "
            f"{r['late_p50_us']:>9.1f} {r['late_p99_us']:>8.1f} {r['late_p999_us']:>8.1f} {r['late_max_us']:>8.0f} "
            f"{r['achieved_hz']:>12.4f} {r['rate_error_pct']:>8.4f} {r['overruns']:>8} {r['cpu_per_tick_us']:>9.1f} "
            f"{r['cpu_pct']:>6.2f} {r['t2c_p50_us']:>8.0f} {r['t2c_p99_us']:>8.0f} {r['early_pct']:>7.1f} "
            f"{r['react_p50_us']:>9.0f} {r['react_p99_us']:>6.0f} {r['alignments']:>5} {r['spin_us']:>5.0f} "
            f"{r['steal_pct']:>7.2f}"
        )
    print("(µs; lateness of this loop is timer wake minus the absolute deadline, over the ticks that waited for "
          "their deadline; of the naive loop wake minus the instant it asked for;\n"
          " early %: ticks run before their deadline once their fresh telemetry was in (tick_on_telemetry), react: "
          "their wake minus that telemetry's arrival (reading and decoding it included);\n"
          " t2c includes the wait for the next tick; cpu from the first tick to the last;\n"
          " this loop aligns its grid to the telemetry 1.5 s in, and again when the phase moves (align: how many "
          "times): its achieved rate and t2c are from the first tick on the last aligned grid, lateness and overruns "
          "from the start;\n"
          " spin: the spin margin learned by the end; steal %: CPU time the hypervisor took from this machine's "
          "CPUs during the run, /proc/stat)")
    for config in dict.fromkeys(r["config"] for r in rows if r["loop"] == "this loop"):
        settings = dict.fromkeys(r["settings"] for r in rows if r["config"] == config)
        print(f"  {config}: " + " | ".join(f"{r['rate_hz']:g} Hz {r['settings']}" for r in rows if r["config"] == config)
              if len(settings) > 1 else f"  {config}: {next(iter(settings))}")
    print(f"\nLockstep with MCAP logging on, {flight_s:g} s of flight:\n")
    print(f"{'Hz':>5} {'ticks':>6} {'x real time':>12} {'frame->cmd p50':>15} {'p99':>8} {'compute p50':>12} {'log MiB':>8} {'dropped':>8}")
    for r in lock:
        print(
            f"{r['rate_hz']:>5.0f} {r['ticks']:>6} {r['realtime_factor']:>12.1f} {r['f2c_p50_us']:>15.0f} "
            f"{r['f2c_p99_us']:>8.0f} {r['compute_p50_us']:>12.0f} {r['log_bytes'] / 2**20:>8.2f} {r['dropped']:>8}"
        )

    print_ablation(ablation, round_s, rounds)
    low_cpu_goals = print_low_cpu(low_cpu, duration_s)

    lock100 = next(r for r in lock if r["rate_hz"] == 100.0)
    goals = []
    for config in dict.fromkeys(r["config"] for r in rows if r["loop"] == "this loop"):
        ours = {r["rate_hz"]: r for r in rows if r["config"] == config}
        policies = sorted({r["policy"] for r in ours.values()})
        label = f"[{', '.join(policies)}; {config}]"
        goals += [
            (f"{label} timer-wake lateness p50 <= 5 µs at 100 and 400 Hz",
             max(ours[100.0]["late_p50_us"], ours[400.0]["late_p50_us"]), 5.0),
            (f"{label} timer-wake lateness p99 <= 100 µs at 100 and 400 Hz",
             max(ours[100.0]["late_p99_us"], ours[400.0]["late_p99_us"]), 100.0),
            (f"{label} achieved rate within 0.01 % (worst |error| %)",
             max(abs(r["rate_error_pct"]) for r in ours.values()), 0.01),
            (f"{label} no overruns at 100 Hz", ours[100.0]["overruns"], 0),
            (f"{label} CPU < 10 % of one core at 100 Hz", ours[100.0]["cpu_pct"], 10.0),
        ]
        if "deadlines" not in config:  # that config waits for each deadline, a guard after the arrivals, by design
            goals.append((f"{label} telemetry-to-command p99 < 300 µs at 100 Hz (incl. the wait for the deadline)",
                          ours[100.0]["t2c_p99_us"], 300.0))
    goals += [
        ("[lockstep] frame-to-command p99 < 300 µs at 100 Hz (the loop's own processing)", lock100["f2c_p99_us"], 300.0),
    ]
    at_least = [("[lockstep] >= 40x real time at 100 Hz, logging on", lock100["realtime_factor"], 40.0)]
    print("\nGoals (each real-time goal judged for each config, labelled with the policy its rows ran under; "
          "telemetry-to-command not for ',deadlines', whose ticks wait for a deadline set a guard after the "
          "arrivals, by design):\n")
    _print_goals(goals + low_cpu_goals, at_least)
    return 0


def _print_goals(at_most: list[tuple[str, float, float]], at_least: list[tuple[str, float, float]]) -> None:
    for name, value, goal, met in [(*g, g[1] <= g[2]) for g in at_most] + [(*g, g[1] >= g[2]) for g in at_least]:
        print(f"  {'MET ' if met else 'MISS'}  {name:<74} measured {value:.4g}  goal {goal:g}")


if __name__ == "__main__":
    raise SystemExit(main())
