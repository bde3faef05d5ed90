"""Write-then-read: every channel and field through the real recorder and reader, and independent readers."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic import SyntheticRun, record_synthetic_run, synthetic_controller_document

from autopilot.recording import FanoutRecorder
from logs import channels
from logs.errors import LogError
from logs.reader import open_run
from logs.recorder import McapRecorder


class ListRecorder:
    """Keeps every record it is handed, to compare against what the file gives back."""

    def __init__(self) -> None:
        self.json: dict[str, list[tuple[int, dict[str, Any]]]] = {}
        self.raw: dict[str, list[tuple[int, bytes]]] = {}

    def record(self, topic: str, mono_ns: int, payload: Any) -> None:
        self.json.setdefault(topic, []).append((mono_ns, payload))

    def record_raw(self, topic: str, mono_ns: int, data: bytes) -> None:
        self.raw.setdefault(topic, []).append((mono_ns, data))


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ListRecorder, McapRecorder]:
    path = tmp_path_factory.mktemp("roundtrip") / "run.mcap"
    kept = ListRecorder()
    attachments = {
        channels.ATTACHMENT_CONTROLLER: json.dumps(synthetic_controller_document()).encode(),
        channels.ATTACHMENT_SCENARIO: b'name = "demo"\n',
    }
    with McapRecorder.create(path, aircraft_name="paper", metadata={"note": "round trip"}, attachments=attachments) as rec:
        record_synthetic_run(FanoutRecorder(rec, kept), SyntheticRun(duration_s=6.0))
    return path, kept, rec


def _expected_column(values: list[Any]) -> list[Any]:
    return [float("nan") if v is None else v for v in values]


def test_every_json_channel_and_field_round_trips(written: tuple[Path, ListRecorder, McapRecorder]) -> None:
    path, kept, _ = written
    run = open_run(path)
    json_channels = [c for c in channels.ALL_CHANNELS if c.schema is not None and c.topic != channels.RECORDER.topic]
    for channel in json_channels:
        records = kept.json[channel.topic]
        assert set(records[0][1]) == set(channel.schema["properties"]), f"synthetic run misses fields of {channel.topic}"
        arrays = run.arrays(channel.topic)
        wall0, mono0 = run.run_clock
        np.testing.assert_array_equal(arrays["log_time_ns"], [wall0 + (t - mono0) for t, _ in records])
        for name, prop in channel.schema["properties"].items():
            values = [p[name] for _, p in records]
            if prop.get("type") == "object":
                for sub in prop["properties"]:
                    np.testing.assert_array_equal(arrays[f"{name}_{sub}"], [v[sub] for v in values])
            elif prop.get("type") == "array":
                np.testing.assert_array_equal(arrays[name], np.array(values, dtype=float))
            elif "string" in prop.get("type", ()):
                assert list(arrays[name]) == values
            else:
                np.testing.assert_array_equal(arrays[name], _expected_column(values), err_msg=f"{channel.topic} {name}")


def test_raw_channels_round_trip_byte_for_byte(written: tuple[Path, ListRecorder, McapRecorder]) -> None:
    path, kept, _ = written
    run = open_run(path)
    for channel in (channels.MAVLINK_IN, channels.MAVLINK_OUT):
        _times, datas = run.raw_messages(channel.topic)
        assert datas == [d for _, d in kept.raw[channel.topic]]
        assert run.channel(channel.topic).schema is None
        assert len(run.arrays(channel.topic)["data"]) == len(datas)


def test_metadata_attachments_and_counters(written: tuple[Path, ListRecorder, McapRecorder]) -> None:
    path, kept, rec = written
    run = open_run(path)
    assert run.finished and not run.recovered
    assert run.run_metadata["note"] == "round trip"
    assert run.run_metadata["aircraft"] == "paper"
    for key in ("software_version", "command_line", "host", "start_time_utc"):
        assert run.run_metadata[key]
    assert run.attachments[channels.ATTACHMENT_SCENARIO].data == b'name = "demo"\n'
    assert run.attachments[channels.ATTACHMENT_CONTROLLER].media_type == "application/json"
    total = sum(len(v) for v in kept.json.values()) + sum(len(v) for v in kept.raw.values())
    assert rec.records == rec.written == total and rec.dropped == 0 and rec.failed == 0
    assert run.run_end is not None and run.run_end["ended"] == "clean" and run.run_end["records"] == str(total)
    assert run.recorder_stats() == {"records": total, "dropped": 0, "failed": 0}
    assert run.message_count == total + run.counts[channels.RECORDER.topic]


def test_iteration_is_in_time_order_and_complete(written: tuple[Path, ListRecorder, McapRecorder]) -> None:
    path, _, _ = written
    run = open_run(path)
    messages = list(run.iter_messages())
    assert len(messages) == run.message_count
    times = [m.log_time_ns for m in messages]
    assert times == sorted(times)
    tick_topics = [m.topic for m in messages if m.topic in (channels.SETPOINT.topic, channels.COMMAND.topic)]
    assert tick_topics[:2] == [channels.SETPOINT.topic, channels.COMMAND.topic]


SAMPLE = Path(__file__).resolve().parents[2] / "tests" / "data" / "sample_run.mcap"


@pytest.mark.parametrize("which", ["synthetic", "flown sample"])
def test_strict_mcap_reader_accepts_the_finished_file(written: tuple[Path, ListRecorder, McapRecorder], which: str) -> None:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    path = written[0] if which == "synthetic" else SAMPLE
    run = open_run(path)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == run.message_count
        assert sum(1 for _ in reader.iter_messages()) == run.message_count
    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    assert type(records[-1]).__name__ == "Footer"
    schemas = {s.name: json.loads(s.data) for s in records if type(s).__name__ == "Schema"}
    assert schemas[channels.COMMAND.schema_name] == channels.COMMAND.schema


@pytest.mark.parametrize("which", ["synthetic", "flown sample"])
def test_rerun_mcap_convert_reads_the_file(
    written: tuple[Path, ListRecorder, McapRecorder], tmp_path: Path, which: str
) -> None:
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(rerun).exists():
        pytest.skip("rerun CLI not installed")
    path = written[0] if which == "synthetic" else SAMPLE
    out = tmp_path / "run.rrd"
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "config"), "RERUN_ANALYTICS": "0"}
    done = subprocess.run(
        [rerun, "mcap", "convert", str(path), "-o", str(out)], capture_output=True, text=True, timeout=60, env=env
    )
    assert done.returncode == 0, done.stderr
    assert "error" not in done.stderr.lower(), done.stderr
    assert out.stat().st_size > 0
    assert "/command" in done.stderr and "/setpoint" in done.stderr, done.stderr


def test_never_overwrites_and_default_names_are_unique(tmp_path: Path) -> None:
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(LogError, match="already exists"):
        McapRecorder.create(existing, aircraft_name="paper")
    assert existing.read_bytes() == b"keep me"
    paths = []
    for _ in range(2):
        with McapRecorder.create(tmp_path / "runs", aircraft_name="paper one/two") as rec:
            rec.record(channels.SETPOINT.topic, 0, {"tick": 0, "tick_mono_ns": 0, "flight_time_s": 0.0, "airspeed_m_s": 1.0, "pitch_rad": 0.0})
        paths.append(rec.path)
    assert paths[0] != paths[1]
    assert paths[0].parent == tmp_path / "runs" and paths[0].name.endswith("Z-paper_one_two.mcap")
    assert paths[1].parent == tmp_path / "runs"
    assert paths[1].name.endswith(("Z-paper_one_two.mcap", "Z-paper_one_two-1.mcap"))


def test_full_queue_drops_and_counts_and_the_count_is_in_the_file(tmp_path: Path) -> None:
    path = tmp_path / "drops.mcap"
    payload = {"tick": 0, "tick_mono_ns": 0, "flight_time_s": 0.0, "airspeed_m_s": 1.0, "pitch_rad": 0.0}
    with McapRecorder.create(path, aircraft_name="paper", queue_size=5) as rec:
        for k in range(2000):
            rec.record(channels.SETPOINT.topic, k, payload)
    assert rec.dropped > 0
    assert rec.records + rec.dropped == 2000 and rec.written == rec.records
    run = open_run(path)
    assert run.counts[channels.SETPOINT.topic] == rec.written
    assert run.recorder_stats()["dropped"] == rec.dropped
    assert run.arrays(channels.RECORDER.topic)["dropped"][-1] == rec.dropped


def test_bad_records_never_raise_and_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    good = {"tick": 1, "tick_mono_ns": 5, "flight_time_s": 0.0, "airspeed_m_s": math.nan, "pitch_rad": np.float64(0.25)}
    with McapRecorder.create(path, aircraft_name="paper") as rec:
        rec.record("/no/such/topic", 1, {"a": 1})
        rec.record(channels.SETPOINT.topic, 2, {"x": object()})
        rec.record_raw(channels.SETPOINT.topic, 3, b"\x00")
        rec.record(channels.MAVLINK_IN.topic, 4, {"not": "bytes"})
        rec.record(channels.SETPOINT.topic, 5, {**good, "tick": np.int64(1)})
    rec.record(channels.SETPOINT.topic, 6, good)
    assert (rec.failed, rec.written, rec.dropped) == (4, 1, 1)
    arrays = open_run(path).arrays(channels.SETPOINT.topic)
    assert math.isnan(arrays["airspeed_m_s"][0]) and arrays["pitch_rad"][0] == 0.25 and arrays["tick"][0] == 1


def test_replayed_run_clock_keeps_log_times(tmp_path: Path) -> None:
    path = tmp_path / "clock.mcap"
    clock = (1_700_000_000_000_000_000, 42_000_000_000)
    with McapRecorder.create(path, aircraft_name="paper", run_clock=clock) as rec:
        rec.record_raw(channels.MAVLINK_IN.topic, clock[1] + 123, b"\xfd")
    run = open_run(path)
    assert run.run_clock == clock
    assert run.raw_messages(channels.MAVLINK_IN.topic)[0].tolist() == [clock[0] + 123]


def test_gil_switch_interval_is_lowered_while_open_and_restored(tmp_path: Path) -> None:
    before = sys.getswitchinterval()
    with McapRecorder.create(tmp_path / "gil.mcap", aircraft_name="paper", gil_switch_interval_s=before / 4) as rec:
        assert sys.getswitchinterval() == pytest.approx(before / 4)
    assert sys.getswitchinterval() == before and rec.written == 0
    with McapRecorder.create(tmp_path / "gil2.mcap", aircraft_name="paper", gil_switch_interval_s=None):
        assert sys.getswitchinterval() == before


def test_an_open_recording_is_readable_while_it_is_written(tmp_path: Path) -> None:
    import time

    path = tmp_path / "live.mcap"
    payload = {"tick": 0, "tick_mono_ns": 0, "flight_time_s": 0.0, "airspeed_m_s": 1.0, "pitch_rad": 0.0}
    with McapRecorder.create(path, aircraft_name="paper", flush_period_s=0.1, fsync=False) as rec:
        for k in range(100):
            rec.record(channels.SETPOINT.topic, k, {**payload, "tick": k})
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            time.sleep(0.05)
            try:
                if open_run(path).counts[channels.SETPOINT.topic] == 100:
                    break
            except LogError:
                continue
        run = open_run(path)
        assert run.recovered and run.counts[channels.SETPOINT.topic] == 100
    assert open_run(path).finished


def test_a_failing_disk_stops_the_writer_without_raising_in_the_loop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    import logs.recorder as recorder_module

    def full_disk(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recorder_module.os, "fsync", full_disk)
    payload = {"tick": 0, "tick_mono_ns": 0, "flight_time_s": 0.0, "airspeed_m_s": 1.0, "pitch_rad": 0.0}
    rec = McapRecorder.create(tmp_path / "full.mcap", aircraft_name="paper", flush_period_s=0.05)
    rec.record(channels.SETPOINT.topic, 1, payload)
    deadline = time.monotonic() + 10.0
    while rec.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert isinstance(rec.error, OSError)
    rec.record(channels.SETPOINT.topic, 2, payload)  # never raises, counted as dropped
    assert rec.dropped == 1
    with pytest.raises(LogError, match="No space left"):
        rec.close()
    rec.close()  # idempotent
