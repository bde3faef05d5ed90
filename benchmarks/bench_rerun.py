"""Benchmark the Rerun view: cost on the control thread, and converting an hour of log.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_rerun.py [--seconds 10] [--minutes 60] [--switch-interval-ms MS]

1. Control thread. A paced loop (absolute monotonic deadlines at 100 and
   400 Hz) hands each tick's records to the recorder port exactly as the loop
   does: two telemetry messages, the simulator's true state, setpoint,
   controller state, command, loop timing, and four raw MAVLink frames. The
   time spent in those calls is measured per tick, and so is the wake-up
   lateness of the tick (which a background thread holding the GIL would
   stretch). The recorders take turns in 1 s blocks within one paced run,
   so the shared machine's load falls on all alike (the first 0.25 s of a
   block, when the previous block's batch may still be sending, is not
   counted). Rerun disabled = ``autopilot.recording.NullRecorder``; ``off`` =
   ``logs.rerun_live.NoViewSink``; enabled = ``RerunSink`` saving an ``.rrd``
   (its thread converting and sending while the loop runs). Goal: under 20 µs
   added per tick.
2. Conversion. An hour of flight at 50 Hz is synthesized into an MCAP file
   with the real recorder (the paper's controller attached; per tick three
   received and one sent raw MAVLink frame, SERVO_OUTPUT_RAW at 10 Hz), then converted
   into an ``.rrd`` the way ``autopilot view --save`` does: read, draw, design
   prediction, write.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "viewer"))  # the synthetic flight shared with the tests
os.environ.setdefault("XDG_CONFIG_HOME", tempfile.mkdtemp(prefix="bench-rerun-config-"))
os.environ.setdefault("RERUN_ANALYTICS", "0")

from synthetic_run import synthetic_records  # noqa: E402

GOAL_ADDED_US = 20.0
RAW_FRAMES_PER_TICK = 4


def _paper_controller() -> tuple[object, str]:
    from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
    from design.controller_file import controller_document, parse_controller_document
    from design.pipeline import design_controller

    aircraft = read_aircraft_file(builtin_aircraft_path("paper"))
    text = json.dumps(controller_document(design_controller(aircraft, rate_hz=50.0)), sort_keys=True)
    return parse_controller_document(text, source="paper-50hz"), text


def _ticks(rate_hz: float, seconds: float) -> list[list[tuple[str, int, dict]]]:
    """The synthetic records grouped per tick (a tick ends with its /loop_timing)."""
    ticks: list[list[tuple[str, int, dict]]] = [[]]
    for record in synthetic_records(rate_hz=rate_hz, duration_s=seconds):
        ticks[-1].append(record)
        if record[0] == "/loop_timing":
            ticks.append([])
    return [t for t in ticks if t]


def _paced(
    recorders: list[object],
    ticks: list[list[tuple[str, int, dict]]],
    rate_hz: float,
    *,
    block_s: float = 1.0,
    settle_s: float = 0.25,
) -> list[tuple[list[float], list[float]]]:
    """Per recorder: (record-call cost per tick in µs, wake lateness per tick in µs).

    The recorders take turns in blocks of ``block_s``, so a change in the
    machine's load (it is shared) hits all of them alike; the first
    ``settle_s`` of a block are not counted (the sink's thread may still be
    sending the previous block's batch).
    """
    block_ticks = max(1, int(round(block_s * rate_hz)))
    settle_ticks = int(round(settle_s * rate_hz))
    frame = b"\xfd" + bytes(40)
    period_ns = int(1e9 / rate_hz)
    results: list[tuple[list[float], list[float]]] = [([], []) for _ in recorders]
    deadline = time.monotonic_ns() + period_ns
    for index, tick in enumerate(ticks):
        which = (index // block_ticks) % len(recorders)
        recorder, (cost_us, late_us) = recorders[which], results[which]
        delay = deadline - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        woke = time.monotonic_ns()
        late_us.append((woke - deadline) / 1e3)
        start = time.perf_counter_ns()
        for topic, mono_ns, payload in tick:
            recorder.record(topic, mono_ns, payload)
        for _ in range(RAW_FRAMES_PER_TICK):
            recorder.record_raw("/mavlink/in", woke, frame)
        if index % block_ticks >= settle_ticks:
            cost_us.append((time.perf_counter_ns() - start) / 1e3)
        else:
            late_us.pop()
        deadline += period_ns
    return results


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def bench_control_thread(seconds: float, folder: Path, controller: object) -> list[tuple[str, str, str, str]]:
    from autopilot.recording import NullRecorder
    from logs.rerun_live import NoViewSink, open_rerun_sink

    rows = []
    for rate_hz in (100.0, 400.0):
        ticks = _ticks(rate_hz, 3.0 * seconds / 0.75)
        sink = open_rerun_sink(["save", str(folder / f"live-{rate_hz:g}.rrd")], controller=controller)
        (base_cost, base_late), (off_cost, _), (on_cost, on_late) = _paced(
            [NullRecorder(), NoViewSink(), sink], ticks, rate_hz
        )
        stats = sink.close()
        added_median = statistics.median(on_cost) - statistics.median(base_cost)
        added_p99 = _pct(on_cost, 0.99) - _pct(base_cost, 0.99)
        per = f"{len(ticks[0]) + RAW_FRAMES_PER_TICK} calls/tick"
        rows += [
            (f"{rate_hz:g} Hz record calls, disabled (median / p99 / max)", _triple(base_cost), "", per),
            (f"{rate_hz:g} Hz record calls, off (median / p99 / max)", _triple(off_cost), "", ""),
            (f"{rate_hz:g} Hz record calls, Rerun on (median / p99 / max)", _triple(on_cost), "", f"dropped {stats.dropped}"),
            (
                f"{rate_hz:g} Hz added by Rerun (median / p99)",
                f"{added_median:.2f} / {added_p99:.2f} µs",
                f"< {GOAL_ADDED_US:g} µs",
                "ok (median)" if added_median < GOAL_ADDED_US else "MISSED",
            ),
            (f"{rate_hz:g} Hz wake lateness, disabled (median / p99 / max)", _triple(base_late), "", ""),
            (f"{rate_hz:g} Hz wake lateness, Rerun on (median / p99 / max)", _triple(on_late), "", ""),
        ]
    return rows


def _triple(values: list[float]) -> str:
    return f"{statistics.median(values):.2f} / {_pct(values, 0.99):.2f} / {max(values):.2f} µs"


def _frames() -> tuple[list[bytes], bytes, bytes]:
    """Raw MAVLink 2 frames as a simulator frame brings them: per tick, and the 10 Hz SERVO_OUTPUT_RAW; one sent."""
    from pymavlink.dialects.v20 import common as mavlink

    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    bridge = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    per_tick = [
        bytes(vehicle.attitude_encode(1000, 0.0, 0.03, 0.0, 0.0, 0.001, 0.0).pack(vehicle)),
        bytes(vehicle.vfr_hud_encode(201.0, 198.0, 90, 60, 1000.0, 0.5).pack(vehicle)),
        bytes(
            vehicle.hil_state_quaternion_encode(
                1000, [1, 0, 0, 0], 0, 0, 0, 0, 0, 1_000_000, 20100, 0, 0, 20100, 20100, 0, 0, 0
            ).pack(vehicle)
        ),
    ]
    servo = bytes(vehicle.servo_output_raw_encode(0, 0, 1500, 1480, 1600, 1500, 0, 0, 0, 0).pack(vehicle))
    sent = bytes(bridge.hil_actuator_controls_encode(1000, [0.0] * 16, 0, 1).pack(bridge))
    return per_tick, servo, sent


def _write_hour(path: Path, minutes: float, controller_text: str) -> int:
    from logs.channels import ATTACHMENT_CONTROLLER
    from logs.recorder import McapRecorder

    recorder = McapRecorder.create(
        path, aircraft_name="synthetic", attachments={ATTACHMENT_CONTROLLER: controller_text.encode()}, fsync=False
    )
    per_tick, servo, sent = _frames()
    count = 0
    for record in synthetic_records(rate_hz=50.0, duration_s=60.0 * minutes):
        while recorder.queued > 50_000:  # let the writer keep up instead of dropping
            time.sleep(0.005)
        topic, mono_ns, payload = record
        recorder.record(topic, mono_ns, payload)
        count += 1
        if topic == "/loop_timing":
            for frame in per_tick:
                recorder.record_raw("/mavlink/in", mono_ns - 500_000, frame)
            if payload["tick"] % 5 == 0:
                recorder.record_raw("/mavlink/in", mono_ns - 400_000, servo)
            recorder.record_raw("/mavlink/out", mono_ns + 200_000, sent)
            count += 5 if payload["tick"] % 5 == 0 else 4
    recorder.close(timeout_s=600.0)
    return count


def bench_conversion(minutes: float, folder: Path, controller_text: str) -> list[tuple[str, str, str, str]]:
    import rerun as rr

    from logs.reader import open_run
    from logs.rerun_layout import APPLICATION_ID, default_blueprint
    from logs.rerun_log import convert_run

    mcap = folder / "hour.mcap"
    start = time.perf_counter()
    records = _write_hour(mcap, minutes, controller_text)
    synth_s = time.perf_counter() - start
    out = folder / "hour.rrd"
    start = time.perf_counter()
    run = open_run(mcap)
    recording = rr.RecordingStream(APPLICATION_ID)
    recording.save(out, default_blueprint=default_blueprint())
    drawn = convert_run(run, recording)
    recording.flush()
    recording.disconnect()
    convert_s = time.perf_counter() - start
    flight_s = 60.0 * minutes
    return [
        (f"synthesized run: {minutes:g} min at 50 Hz", f"{records} records, {mcap.stat().st_size / 1e6:.1f} MB", "", f"{synth_s:.1f} s to write"),
        (
            "MCAP -> .rrd (read, draw, predict, write)",
            f"{convert_s:.1f} s = {records / convert_s / 1e3:.0f} k records/s",
            "",
            f"{flight_s / convert_s:.0f}x real time",
        ),
        (".rrd written", f"{out.stat().st_size / 1e6:.1f} MB, {drawn.rows} rows", "", drawn.prediction[:40]),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="paced loop time per recorder and rate (default 10)"
    )
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the synthesized run (default 60)")
    parser.add_argument(
        "--switch-interval-ms",
        type=float,
        default=None,
        help="sys.setswitchinterval for the paced loop (default: the interpreter's; a fly run's MCAP recorder sets 0.5)",
    )
    args = parser.parse_args()
    if args.switch_interval_ms is not None:
        sys.setswitchinterval(args.switch_interval_ms / 1e3)
    controller, controller_text = _paper_controller()
    with tempfile.TemporaryDirectory(prefix="bench-rerun-") as tmp:
        folder = Path(tmp)
        rows = bench_control_thread(args.seconds, folder, controller)
        rows += bench_conversion(args.minutes, folder, controller_text)
    widths = [max(len(r[i]) for r in rows + [("measure", "value", "goal", "note")]) for i in range(4)]
    line = " | ".join(f"{{:<{w}}}" for w in widths)
    print(line.format("measure", "value", "goal", "note"))
    print("-+-".join("-" * w for w in widths))
    for row in rows:
        print(line.format(*row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
