"""Benchmarks of the run log: recording cost on the loop's thread, added delay, file size, analyze speed.

    PYTHONPATH=. python benchmarks/bench_logs.py [--quick]

1. Recording cost per tick on the calling thread: the wall time of one
   tick's ``record``/``record_raw`` calls (11 records, as the lockstep loop
   makes: 3 raw packets in, 2 telemetry, true state, setpoint, command,
   controller state, loop timing, 1 raw packet out) into a live
   ``McapRecorder`` whose writer thread runs; median, p99 and max over the
   ticks of a paced 400 Hz loop, and its share of the tick budget at 100 and
   400 Hz.
2. Largest delay recording adds to a tick: the same paced 400 Hz loop
   (sleep until each deadline, then record) run with ``NullRecorder`` and
   with ``McapRecorder`` in alternating 1 s blocks; per tick, wake lateness
   plus recording time. The figure is the difference, with minus without,
   of the median over blocks of each block's worst tick (robust to the rare
   stalls of a shared machine, which hit either condition); the overall
   maxima and p99.9 are printed beside it.
3. File size per hour at 100 Hz: a 60 s synthetic run (tests/logs/synthetic.py)
   recorded through the real recorder, scaled to one hour.
4. ``analyze`` on a one-hour 100 Hz run: the hour is synthesized directly as
   MCAP chunks (same channels, schemas and field names as the recorder
   writes, zstd, chunk CRCs; the controller, a one-hour scenario with an
   impulse disturbance at 60 s and a config with ``sim_disturbances`` on
   attached, so the prediction includes the disturbance as for a flown
   demo), then ``autopilot analyze --json`` is timed as a subprocess (wall,
   interpreter start-up and imports included: what the user waits for) and
   ``open_run`` + ``analyze_run`` in this process (imports warm); medians
   over ``--repeat`` runs. Always a real hour, also with ``--quick``
   (synthesized by two processes in about 5 s): a shorter run scaled up
   multiplies the fixed start-up (about 0.35 s of imports) too.

    PYTHONPATH=. python benchmarks/bench_logs.py --only analyze [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "logs"))

from autopilot.recording import NullRecorder  # noqa: E402
from logs import channels as ch  # noqa: E402
from logs.recorder import McapRecorder  # noqa: E402

GOAL_RECORD_US = 50.0
GOAL_ADDED_DELAY_MS = 1.0
GOAL_ANALYZE_HOUR_S = 5.0
SAMPLE_RUN = ROOT / "tests" / "data" / "sample_run.mcap"


def _tick_records(k: int, t_ns: int) -> list[tuple[bool, str, int, object]]:
    tick = {"tick": k, "tick_mono_ns": t_ns, "flight_time_s": k * 0.0025}
    telemetry = {
        "arrival_mono_ns": t_ns, "message": "VFR_HUD", "vehicle_time_us": float(k * 2500), "airspeed_m_s": 201.123456,
        "groundspeed_m_s": 201.1, "pitch_rad": None, "pitch_rate_rad_s": None, "roll_rad": None, "altitude_m": 1000.0,
        "climb_m_s": 0.01, "throttle_pct": 55.0, "accepted": True, "reject_reason": None,
    }
    raw = bytes(40)
    return [
        (True, ch.MAVLINK_IN.topic, t_ns, raw),
        (True, ch.MAVLINK_IN.topic, t_ns, raw),
        (True, ch.MAVLINK_IN.topic, t_ns, raw),
        (False, ch.TELEMETRY.topic, t_ns, telemetry),
        (False, ch.TELEMETRY.topic, t_ns, {**telemetry, "message": "ATTITUDE"}),
        (False, ch.SIM_TRUE_STATE.topic, t_ns, {"arrival_mono_ns": t_ns, "vehicle_time_us": 1.0, "airspeed_m_s": 201.1, "pitch_rad": 0.04, "pitch_rate_rad_s": 0.0, "altitude_m": 1000.0, "distance_m": None}),
        (False, ch.SETPOINT.topic, t_ns, {**tick, "airspeed_m_s": 205.0, "pitch_rad": 0.04}),
        (False, ch.COMMAND.topic, t_ns, {**tick, "engaged": True, "output": "hil", "elevator_rad": -0.01, "throttle_norm": 0.55, "elevator_norm": -0.02, "elevator_pwm_us": None, "throttle_pwm_us": None, "elevator_unlimited_rad": -0.01, "throttle_unlimited_norm": 0.55, "elevator_saturated": False, "throttle_saturated": False}),
        (False, ch.CONTROLLER_STATE.topic, t_ns, {**tick, "error_model": [0.001, 0.0002], "x": [0.1, 0.2, 0.3, 0.4], "measured_airspeed_m_s": 201.1, "measured_pitch_rad": 0.04}),
        (False, ch.LOOP_TIMING.topic, t_ns, {**tick, "deadline_mono_ns": t_ns, "wake_mono_ns": t_ns, "lateness_us": 30.0, "compute_us": 120.0, "telemetry_to_command_us": 300.0, "overruns": 0}),
        (True, ch.MAVLINK_OUT.topic, t_ns, raw),
    ]


def paced_loop(recorder, *, rate_hz: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Per tick: (wake lateness + recording time, recording time), in microseconds."""
    period_ns = int(1e9 / rate_hz)
    n = int(seconds * rate_hz)
    records = [_tick_records(k, 0) for k in range(8)]
    total_us = np.empty(n)
    record_us = np.empty(n)
    start = time.monotonic_ns() + 50_000_000
    for k in range(n):
        deadline = start + k * period_ns
        delay = (deadline - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)
        woke = time.perf_counter_ns()
        late_ns = time.monotonic_ns() - deadline
        for raw, topic, _, payload in records[k % 8]:
            if raw:
                recorder.record_raw(topic, deadline, payload)
            else:
                recorder.record(topic, deadline, payload)
        spent = time.perf_counter_ns() - woke
        record_us[k] = spent / 1e3
        total_us[k] = (late_ns + spent) / 1e3
    return total_us, record_us


def bench_recording(seconds: float, *, block_s: float = 1.0) -> dict[str, float]:
    """The paced 400 Hz loop in alternating 1 s blocks, NullRecorder then McapRecorder (load drift hits both)."""
    null_total, null_rec, mcap_total, mcap_rec = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        paced_loop(NullRecorder(), rate_hz=400.0, seconds=0.5)  # warm up
        with McapRecorder.create(Path(tmp) / "bench.mcap", aircraft_name="bench") as recorder:
            for _ in range(max(1, int(seconds / block_s))):
                total, rec = paced_loop(NullRecorder(), rate_hz=400.0, seconds=block_s)
                null_total.append(total)
                null_rec.append(rec)
                total, rec = paced_loop(recorder, rate_hz=400.0, seconds=block_s)
                mcap_total.append(total)
                mcap_rec.append(rec)
        dropped = recorder.dropped
    nt, mt, mr, nr = (np.concatenate(x) for x in (null_total, mcap_total, mcap_rec, null_rec))
    block_max_null = float(np.median([b.max() for b in null_total])) / 1e3
    block_max_mcap = float(np.median([b.max() for b in mcap_total])) / 1e3
    return {
        "added_block_max_ms": block_max_mcap - block_max_null,
        "block_max_with_ms": block_max_mcap,
        "block_max_without_ms": block_max_null,
        "record_p50_us": float(np.percentile(mr, 50)),
        "record_p99_us": float(np.percentile(mr, 99)),
        "record_max_us": float(mr.max()),
        "null_record_p50_us": float(np.percentile(nr, 50)),
        "added_max_ms": float(mt.max() - nt.max()) / 1e3,
        "added_p999_ms": float(np.percentile(mt, 99.9) - np.percentile(nt, 99.9)) / 1e3,
        "with_max_ms": float(mt.max()) / 1e3,
        "without_max_ms": float(nt.max()) / 1e3,
        "with_p999_ms": float(np.percentile(mt, 99.9)) / 1e3,
        "without_p999_ms": float(np.percentile(nt, 99.9)) / 1e3,
        "dropped": float(dropped),
    }


def bench_file_size(seconds: float) -> dict[str, float]:
    from synthetic import SyntheticRun, record_synthetic_run

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "size.mcap"
        with McapRecorder.create(path, aircraft_name="bench", fsync=False) as recorder:
            record_synthetic_run(recorder, SyntheticRun(rate_hz=100.0, duration_s=seconds, failsafe_at_s=None))
        size = path.stat().st_size
    return {"mib_per_hour": size * (3600.0 / seconds) / 2**20, "records_per_tick": recorder.written / (seconds * 100.0)}


# --------------------------------------------------------------- one hour, fast
_MSG = struct.Struct("<BQHIQQ")


#: When the synthesized run's impulse disturbance is sent (flight time), as the demo scenario's.
DISTURBANCE_AT_S = 60.0


def _scenario_text(seconds: float) -> str:
    """A scenario as long as the synthesized run, with the demo's impulse disturbance (its steps are in the data)."""
    return (
        f'name = "bench"\nduration_s = {seconds!r}\n\n[[airspeed_m_s]]\nkind = "step"\nat_s = 30.0\ndelta = 4.0\n\n'
        f"[[disturbance]]\nat_s = {DISTURBANCE_AT_S!r}\ne0 = [0.0025, 0.01]\n"
    )


def synthesize_hour(path: Path, *, rate_hz: float = 100.0, seconds: float = 3600.0) -> int:
    """Write ``seconds`` of a 100 Hz run as MCAP chunks directly (one chunk per second); returns messages.

    The chunks are made by two forked processes, 5-minute pieces each, written in order.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from mcap.data_stream import RecordBuilder
    from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Metadata, Schema

    from autopilot.config import config_from_mapping
    from design.aircraft_file import read_aircraft_file
    from design.controller_file import controller_document
    from design.pipeline import design_controller

    document = controller_document(design_controller(read_aircraft_file(ROOT / "design" / "aircraft" / "paper.toml"), rate_hz=rate_hz))
    config = config_from_mapping({"timing": {"rate_hz": rate_hz, "lockstep": True}, "simulator": {"disturbances": True}})
    out = RecordBuilder()
    Header(profile="", library="bench_logs").write(out)
    Metadata(name=ch.METADATA_RUN, metadata={"run_clock_wall_ns": str(_WALL0), "run_clock_mono_ns": str(_MONO0), "aircraft": "paper"}).write(out)
    for name, media_type, data in (
        (ch.ATTACHMENT_CONTROLLER, "application/json", json.dumps(document).encode()),
        (ch.ATTACHMENT_SCENARIO, "application/toml", _scenario_text(seconds).encode()),
        (ch.ATTACHMENT_CONFIG, "application/toml", config.to_toml().encode()),
    ):
        Attachment(create_time=_WALL0, log_time=_WALL0, name=name, media_type=media_type, data=data).write(out)
    for n, c in enumerate(ch.ALL_CHANNELS):
        if c.schema is not None:
            Schema(id=n + 1, name=c.schema_name, encoding="jsonschema", data=json.dumps(c.schema).encode()).write(out)
        Channel(id=n + 1, topic=c.topic, message_encoding=c.message_encoding, schema_id=n + 1 if c.schema else 0, metadata={}).write(out)
    n_ticks = int(seconds * rate_hz)
    piece = int(300 * rate_hz)
    messages = 0
    with open(path, "wb") as f, ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        f.write(b"\x89MCAP0\r\n")
        f.write(out.end())
        starts = range(0, n_ticks, piece)
        for data, count in pool.map(_synth_chunks, starts, [min(n_ticks, k + piece) for k in starts], [rate_hz] * len(starts)):
            f.write(data)
            messages += count
        tail = RecordBuilder()
        DataEnd(data_section_crc=0).write(tail)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(tail)
        f.write(tail.end())
        f.write(b"\x89MCAP0\r\n")
    return messages


_WALL0, _MONO0 = 1_797_000_000_000_000_000, 1_000_000_000
_INDEX = struct.Struct("<BQHI")  # message index record: opcode, length, channel id, entries' bytes


def _synth_chunks(k0: int, k1: int, rate_hz: float) -> tuple[bytes, int]:
    """Chunk and message index records of ticks ``k0 .. k1 - 1`` (one chunk per second), and their message count."""
    import zlib

    import zstandard
    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk

    ids = {c.topic: n + 1 for n, c in enumerate(ch.ALL_CHANNELS)}
    compressor = zstandard.ZstdCompressor()
    period_ns = int(1e9 / rate_hz)
    per_chunk = int(rate_hz)
    noise = np.random.default_rng([0, k0]).normal(0.0, 1.0, size=(k1 - k0, 4)).tolist()  # Python floats: %r gives plain JSON
    raw_in, raw_out = bytes(range(40)), bytes(range(50))
    disturbance_tick = round(DISTURBANCE_AT_S * rate_hz)
    messages = 0
    records: list[bytes] = []
    for c0 in range(k0, k1, per_chunk):
        parts: list[bytes] = []
        index: dict[int, list[tuple[int, int]]] = {}
        pos = 0
        for k in range(c0, min(k1, c0 + per_chunk)):
            t_ns = _MONO0 + 100_000_000 + k * period_ns
            log = _WALL0 + (t_ns - _MONO0)
            ft = k / rate_hz
            sp_v = 201.0 + (4.0 if (k // 3000) % 2 else 0.0)
            sp_q = 0.04 + (0.05 if (k // 2000) % 2 else 0.0)
            n0, n1, n2, n3 = noise[k - k0]
            v = sp_v + 0.05 * n0
            q = sp_q + 0.001 * n1
            tick = b'"tick":%d,"tick_mono_ns":%d,"flight_time_s":%r' % (k, t_ns, ft)
            payloads = (
                (ids[ch.MAVLINK_IN.topic], raw_in),
                (ids[ch.TELEMETRY.topic], b'{"arrival_mono_ns":%d,"message":"VFR_HUD","vehicle_time_us":%r,"airspeed_m_s":%r,"groundspeed_m_s":%r,"pitch_rad":null,"pitch_rate_rad_s":null,"roll_rad":null,"altitude_m":1000.0,"climb_m_s":0.0,"throttle_pct":55.0,"accepted":true,"reject_reason":null}' % (t_ns, ft * 1e6, v, v)),
                (ids[ch.MAVLINK_IN.topic], raw_in),
                (ids[ch.TELEMETRY.topic], b'{"arrival_mono_ns":%d,"message":"ATTITUDE","vehicle_time_us":%r,"airspeed_m_s":null,"groundspeed_m_s":null,"pitch_rad":%r,"pitch_rate_rad_s":0.0,"roll_rad":0.0,"altitude_m":null,"climb_m_s":null,"throttle_pct":null,"accepted":true,"reject_reason":null}' % (t_ns, ft * 1e6, q)),
                (ids[ch.MAVLINK_IN.topic], raw_in),
                (ids[ch.SIM_TRUE_STATE.topic], b'{"arrival_mono_ns":%d,"vehicle_time_us":%r,"airspeed_m_s":%r,"pitch_rad":%r,"pitch_rate_rad_s":0.0,"altitude_m":1000.0,"distance_m":null}' % (t_ns, ft * 1e6, v, q)),
                (ids[ch.SETPOINT.topic], b'{%s,"airspeed_m_s":%r,"pitch_rad":%r}' % (tick, sp_v, sp_q)),
                (ids[ch.COMMAND.topic], b'{%s,"engaged":true,"output":"hil","elevator_rad":%r,"throttle_norm":%r,"elevator_norm":%r,"elevator_pwm_us":null,"throttle_pwm_us":null,"elevator_unlimited_rad":%r,"throttle_unlimited_norm":%r,"elevator_saturated":false,"throttle_saturated":%s}' % (tick, -0.01 * n2, 0.55 + 0.01 * n3, -0.03 * n2, -0.01 * n2, 0.55 + 0.01 * n3, b"true" if n3 > 2.5 else b"false")),
                (ids[ch.CONTROLLER_STATE.topic], b'{%s,"error_model":[%r,%r],"x":[%r,%r,%r,%r],"measured_airspeed_m_s":%r,"measured_pitch_rad":%r}' % (tick, (sp_v - v) / 201.0, sp_q - q, n0, n1, n2, n3, v, q)),
                (ids[ch.MAVLINK_OUT.topic], raw_out),
                (ids[ch.LOOP_TIMING.topic], b'{%s,"deadline_mono_ns":%d,"wake_mono_ns":%d,"lateness_us":%r,"compute_us":%r,"telemetry_to_command_us":%r,"overruns":0}' % (tick, t_ns, t_ns, 30.0 + abs(n0) * 10, 120.0 + abs(n1) * 10, 300.0 + abs(n2) * 10)),
            )
            if k in (0, disturbance_tick):
                name, text = ("engage", "engaged") if k == 0 else ("disturbance", "impulse e0 = [0.0025, 0.01]")
                payloads += (
                    (ids[ch.EVENTS.topic], b'{"timestamp":{"sec":%d,"nsec":%d},"level":2,"message":"%s","name":"%s","file":"autopilot/runner.py","line":0}' % (t_ns // 1_000_000_000, t_ns % 1_000_000_000, text.encode(), name.encode())),
                )
            for cid, data in payloads:
                head = _MSG.pack(0x05, 22 + len(data), cid, 0, log, log)
                index.setdefault(cid, []).append((log, pos))
                parts.append(head)
                parts.append(data)
                pos += len(head) + len(data)
                messages += 1
        raw = b"".join(parts)
        start = _WALL0 + 100_000_000 + c0 * period_ns
        chunk = Chunk(compression="zstd", data=compressor.compress(raw), message_start_time=start, message_end_time=log, uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        builder = RecordBuilder()
        chunk.write(builder)
        records.append(builder.end())
        for cid, entries in index.items():
            body = np.array(entries, dtype="<u8").tobytes()
            records.append(_INDEX.pack(0x07, 6 + len(body), cid, len(body)) + body)
    return b"".join(records), messages


def bench_analyze_hour(seconds: float, *, repeat: int = 1) -> dict[str, float]:
    """Medians over ``repeat`` runs of the CLI (subprocess wall) and of open_run + analyze_run in-process."""
    from autopilot.run_log import sent_disturbances
    from logs.analyze_run import analyze_run
    from logs.reader import open_run

    cli, in_process, start_up = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hour.mcap"
        t0 = time.perf_counter()
        messages = synthesize_hour(path, seconds=seconds)
        synth_s = time.perf_counter() - t0
        env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": os.environ.get("XDG_CONFIG_HOME", str(Path(tmp) / "config"))}

        def analyze_cli(run_path: Path) -> tuple[float, subprocess.CompletedProcess[str]]:
            t0 = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-m", "autopilot", "analyze", "--json", str(run_path)],
                capture_output=True, text=True, timeout=600, cwd=ROOT, env=env,
            )
            if done.returncode != 0:
                raise RuntimeError(f"autopilot analyze failed: {done.stderr}")
            return time.perf_counter() - t0, done

        for _ in range(repeat):
            start_up.append(analyze_cli(SAMPLE_RUN)[0])
            wall_s, done = analyze_cli(path)
            cli.append(wall_s)
            t0 = time.perf_counter()
            run = open_run(path)
            result, _, _ = analyze_run(run, disturbances=sent_disturbances(run))
            in_process.append(time.perf_counter() - t0)
        size = path.stat().st_size
    assert result["ticks"] == int(seconds * 100), result["ticks"]
    assert "impulse disturbances" in result["prediction"], result["prediction"]
    assert done.stdout.rstrip("\n") == json.dumps(result, indent=2), "CLI and in-process results differ"
    return {
        "analyze_s": float(np.median(in_process)), "analyze_min_s": min(in_process), "analyze_max_s": max(in_process),
        "cli_s": float(np.median(cli)), "cli_min_s": min(cli), "cli_max_s": max(cli),
        "synth_s": synth_s, "messages": float(messages), "mib": size / 2**20, "steps": float(len(result["steps"])),
        "start_up_s": float(np.median(start_up)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter recording and file-size runs (analyze always reads a full hour)")
    parser.add_argument("--only", choices=("all", "recording", "size", "analyze"), default="all", help="run one part only")
    parser.add_argument("--repeat", type=int, default=1, metavar="N", help="analyze: runs to take the median of (default 1)")
    args = parser.parse_args()
    loop_s = 5.0 if args.quick else 20.0

    rows: list[tuple[str, str, str, bool | None]] = []
    if args.only in ("all", "recording"):
        rows += _recording_rows(bench_recording(loop_s))
    if args.only in ("all", "size"):
        size = bench_file_size(20.0 if args.quick else 60.0)
        rows.append(("file size per hour at 100 Hz", f"{size['mib_per_hour']:.0f} MiB", "", None))
    if args.only in ("all", "analyze"):
        hour = bench_analyze_hour(3600.0, repeat=max(1, args.repeat))
        spread = f"{args.repeat} runs" if args.repeat > 1 else "1 run"
        rows += [
            (f"`autopilot analyze` on a one-hour 100 Hz run ({hour['messages'] / 1e6:.1f} M messages, {hour['mib']:.0f} MiB), wall, median of {spread}", f"{hour['cli_s']:.2f} s", f"< {GOAL_ANALYZE_HOUR_S:.0f} s", hour["cli_s"] < GOAL_ANALYZE_HOUR_S),
            ("  wall min / max", f"{hour['cli_min_s']:.2f} / {hour['cli_max_s']:.2f} s", "", None),
            ("  open_run + analyze_run in-process (imports warm), median", f"{hour['analyze_s']:.2f} s", f"< {GOAL_ANALYZE_HOUR_S:.0f} s", hour["analyze_s"] < GOAL_ANALYZE_HOUR_S),
            ("  in-process min / max", f"{hour['analyze_min_s']:.2f} / {hour['analyze_max_s']:.2f} s", "", None),
            ("  start-up: `autopilot analyze` of the 30 s sample run, wall, median", f"{hour['start_up_s']:.2f} s", "", None),
            ("  (synthesizing that hour)", f"{hour['synth_s']:.1f} s", "", None),
        ]
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'value':>22}  {'goal':>8}  ok")
    for name, value, goal, ok in rows:
        mark = "" if ok is None else ("yes" if ok else "MISS")
        print(f"{name:<{width}}  {value:>22}  {goal:>8}  {mark}")
    print(f"(load average {' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    return 0


def _recording_rows(rec: dict[str, float]) -> list[tuple[str, str, str, bool | None]]:
    return [
        ("recording cost per tick (11 records), median", f"{rec['record_p50_us']:.1f} us", f"< {GOAL_RECORD_US:.0f} us", rec["record_p50_us"] < GOAL_RECORD_US),
        ("recording cost per tick, p99", f"{rec['record_p99_us']:.1f} us", f"< {GOAL_RECORD_US:.0f} us", rec["record_p99_us"] < GOAL_RECORD_US),
        ("  share of tick budget at 100 Hz (p99)", f"{100 * rec['record_p99_us'] / 10_000:.2f} %", "", None),
        ("  share of tick budget at 400 Hz (p99)", f"{100 * rec['record_p99_us'] / 2_500:.2f} %", "", None),
        ("recording cost per tick, max", f"{rec['record_max_us']:.1f} us", "", None),
        ("largest added delay to a tick: median over 1 s blocks of the block's worst tick, with - without", f"{rec['added_block_max_ms']:.3f} ms", f"< {GOAL_ADDED_DELAY_MS:.0f} ms", rec["added_block_max_ms"] < GOAL_ADDED_DELAY_MS),
        ("  worst tick per 1 s block (median) with / without recorder", f"{rec['block_max_with_ms']:.3f} / {rec['block_max_without_ms']:.3f} ms", "", None),
        ("  overall max with - max without (machine stalls included)", f"{rec['added_max_ms']:.3f} ms", "", None),
        ("  p99.9 added delay", f"{rec['added_p999_ms']:.3f} ms", "", None),
        ("  max lateness+recording with / without recorder", f"{rec['with_max_ms']:.3f} / {rec['without_max_ms']:.3f} ms", "", None),
        ("  p99.9 lateness+recording with / without recorder", f"{rec['with_p999_ms']:.3f} / {rec['without_p999_ms']:.3f} ms", "", None),
        ("  records dropped in the paced run", f"{rec['dropped']:.0f}", "0", rec["dropped"] == 0),
    ]


if __name__ == "__main__":
    sys.exit(main())
