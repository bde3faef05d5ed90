"""The live sink: the recorder port that never blocks or raises, whatever the viewer does."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from rrd_contents import rrd_columns, scalars
from synthetic_run import synthetic_records

from logs import rerun_layout as lay
from logs.errors import LogError
from logs.rerun_live import NoViewSink, RerunSink, RerunSinkWarning, RerunTarget, open_rerun_sink

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("off", RerunTarget("off")),
        (["spawn"], RerunTarget("spawn")),
        (["save", "run.rrd"], RerunTarget("save", path=Path("run.rrd"))),
        ("save=run.rrd", RerunTarget("save", path=Path("run.rrd"))),
        ("save run.rrd", RerunTarget("save", path=Path("run.rrd"))),
        (["connect"], RerunTarget("connect")),
        (["connect", "rerun+http://10.0.0.2:9876/proxy"], RerunTarget("connect", url="rerun+http://10.0.0.2:9876/proxy")),
    ],
)
def test_rerun_option_values_parse(value, expected):
    assert RerunTarget.parse(value) == expected


@pytest.mark.parametrize(
    ("value", "says"),
    [
        (["save"], "needs a PATH"),
        (["record"], "must be one of"),
        (["spawn", "x"], "takes no argument"),
        (["save", "a", "b"], "takes 'off'"),
        ([], "takes 'off'"),
    ],
)
def test_bad_rerun_option_values_say_what_is_allowed(value, says):
    with pytest.raises(LogError, match=says):
        RerunTarget.parse(value)


def test_off_does_not_import_rerun():
    code = (
        "import sys\n"
        "from logs.rerun_live import open_rerun_sink\n"
        "sink = open_rerun_sink('off')\n"
        "sink.record('/setpoint', 1, {'tick': 0})\n"
        "sink.record_raw('/mavlink/in', 1, b'')\n"
        "assert sink.close().dropped == 1\n"
        "assert not [m for m in sys.modules if m == 'rerun' or m.startswith('rerun.')], 'rerun imported'\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_save_refuses_to_overwrite(tmp_path):
    existing = tmp_path / "live.rrd"
    existing.write_bytes(b"keep me")
    with pytest.raises(LogError, match="refusing to overwrite"):
        open_rerun_sink(["save", str(existing)])
    assert existing.read_bytes() == b"keep me"


def test_a_full_queue_drops_and_counts_and_keeps_what_it_had(tmp_path):
    import rerun as rr

    recording = rr.RecordingStream(lay.APPLICATION_ID, recording_id="queue")
    recording.save(tmp_path / "q.rrd")
    records = [r for r in synthetic_records(duration_s=1.0) if r[0] == "/setpoint"]
    # The background thread sends only when woken by close: the queue holds exactly 5.
    sink = RerunSink(recording, queue_size=5, flush_period_s=3600.0)
    for record in records:
        sink.record(*record)
    stats = sink.close()
    assert (stats.records, stats.dropped) == (5, len(records) - 5)
    times, values = scalars(rrd_columns(tmp_path / "q.rrd"), lay.AIRSPEED_SETPOINT)
    assert np.array_equal(values, [r[2]["airspeed_m_s"] for r in records[:5]])
    assert len(times) == 5


def test_a_record_off_its_schema_is_counted_and_warned_not_raised(tmp_path):
    sink = open_rerun_sink(["save", str(tmp_path / "bad.rrd")])
    with pytest.warns(RerunSinkWarning, match="could not be drawn"):
        sink.record("/command", 1, {"tick": "not a number"})
        for record in synthetic_records(duration_s=0.2):
            sink.record(*record)
        stats = sink.close()
    assert stats.bad_records == 1 and stats.send_errors == 0
    assert lay.ELEVATOR_COMMANDED in rrd_columns(tmp_path / "bad.rrd")


def test_a_telemetry_record_off_its_schema_is_skipped_and_the_ticks_after_it_drawn(tmp_path):
    records = list(synthetic_records(duration_s=0.5))
    sink = open_rerun_sink(["save", str(tmp_path / "tel.rrd")])
    sink.record("/telemetry", records[0][1], {"arrival_mono_ns": records[0][1], "throttle_pct": "full", "accepted": True})
    with pytest.warns(RerunSinkWarning, match="could not be drawn"):
        for record in records:
            sink.record(*record)
        stats = sink.close()
    assert stats.bad_records == 1
    times, _ = scalars(rrd_columns(tmp_path / "tel.rrd"), lay.ELEVATOR_COMMANDED)
    assert len(times) == sum(1 for r in records if r[0] == "/command")


class _FailingStream:
    """Stands in for a stream whose viewer went away: every call raises (a real one cannot be made to)."""

    def __init__(self) -> None:
        self.calls = 0

    def _fail(self, *args: object, **kwargs: object) -> None:
        self.calls += 1
        raise ConnectionError("viewer gone")

    log = send_columns = flush = disconnect = _fail


def test_a_failing_viewer_gives_a_warning_and_a_counter_never_an_exception():
    stream = _FailingStream()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sink = RerunSink(stream, flush_period_s=0.01)
        for record in synthetic_records(duration_s=0.5):
            sink.record(*record)
        stats = sink.close()
    assert stream.calls >= 1
    assert stats.send_errors >= 1 and stats.dropped > 0
    assert any(issubclass(w.category, RerunSinkWarning) for w in caught)


class _StuckStream:
    """Stands in for a stream whose viewer stopped reading: sending blocks until released."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()

    def log(self, *args: object, **kwargs: object) -> None:
        del args, kwargs

    def send_columns(self, *args: object, **kwargs: object) -> None:
        del args, kwargs
        self.entered.set()
        self.release.wait(30.0)

    def flush(self, *, timeout_sec: float) -> None:
        del timeout_sec

    def disconnect(self) -> None:
        pass


def test_a_stuck_viewer_never_stalls_the_caller():
    stream = _StuckStream()
    sink = RerunSink(stream, queue_size=100, flush_period_s=0.01, close_timeout_s=0.2)
    records = list(synthetic_records(duration_s=1.0))
    first_tick = 1 + next(i for i, r in enumerate(records) if r[0] == "/loop_timing")
    try:
        for record in records[:first_tick]:
            sink.record(*record)
        assert stream.entered.wait(10.0), "the sink thread never sent"
        for record in records[first_tick:]:
            sink.record(*record)  # returns although the sink thread is stuck
        with pytest.warns(RerunSinkWarning, match="did not finish"):
            stats = sink.close()
        # Taken by the thread before it got stuck, held in the full queue, dropped: every record accounted for.
        assert stats.records >= 1 and stats.dropped > 0
        assert stats.records + 100 + stats.dropped == len(records)
    finally:
        stream.release.set()


def _listening_addresses_of_this_process() -> set[str]:
    """Local addresses of this process's listening TCP sockets (Linux /proc)."""
    inodes = set()
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addresses = set()
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] != "0A" or fields[9] not in inodes:  # 0A = LISTEN
                continue
            raw = bytes.fromhex(fields[1].split(":")[0])
            words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
            addresses.add(socket.inet_ntop(family, words))
    return addresses


def test_connect_to_a_missing_viewer_neither_blocks_nor_raises_nor_listens(free_udp_port):
    url = f"rerun+http://127.0.0.1:{free_udp_port}/proxy"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RerunSinkWarning)
        sink = open_rerun_sink(["connect", url], close_timeout_s=0.5)
        assert isinstance(sink, RerunSink)
        for record in synthetic_records(duration_s=0.5):
            sink.record(*record)
        assert _listening_addresses_of_this_process() <= {"127.0.0.1", "::1"}
        stats = sink.close()
    assert stats.bad_records == 0


def test_nothing_is_written_to_the_real_rerun_config(tmp_path):
    real = Path(os.path.expanduser("~")) / ".config" / "rerun"

    def snapshot() -> dict[str, float]:
        if not real.exists():
            return {}
        return {str(p): p.stat().st_mtime for p in real.rglob("*")} | {str(real): real.stat().st_mtime}

    assert Path(os.environ["XDG_CONFIG_HOME"]).resolve() != (Path.home() / ".config").resolve()
    before = snapshot()
    sink = open_rerun_sink(["save", str(tmp_path / "cfg.rrd")])
    for record in synthetic_records(duration_s=0.2):
        sink.record(*record)
    sink.close()
    assert snapshot() == before


def test_no_view_sink_counts_what_it_did_not_draw():
    sink = NoViewSink()
    for record in synthetic_records(duration_s=0.1):
        sink.record(*record)
    sink.record_raw("/mavlink/out", 0, b"\xfd")
    stats = sink.close()
    assert stats.dropped == len(list(synthetic_records(duration_s=0.1)))
    assert stats.raw_ignored == 1 and stats.records == 0


def test_a_spawned_viewer_listens_on_loopback_only():
    from logs.rerun_live import viewer_command

    command = viewer_command("/opt/rerun", port=9877)
    assert command[0] == "/opt/rerun"
    assert command[command.index("--bind") + 1] == "127.0.0.1"
    assert command[command.index("--port") + 1] == "9877"


def test_a_servo_frame_with_a_bad_crc_is_not_drawn(tmp_path, paper_controller):
    from pymavlink.dialects.v20 import common as mavlink

    from logs.rerun_convert import servo_output_raw_frame

    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = bytes(encoder.servo_output_raw_encode(0, 0, 1500, 1750, 1400, 1500, 0, 0, 0, 0).pack(encoder))
    bad = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    assert servo_output_raw_frame(good) == good and servo_output_raw_frame(bad) == bad
    sink = open_rerun_sink(["save", str(tmp_path / "servo.rrd")], controller=paper_controller[0])
    records = list(synthetic_records(duration_s=0.2))
    first_tick = 1 + next(i for i, r in enumerate(records) if r[0] == "/loop_timing")
    for record in records[:first_tick]:
        sink.record(*record)
    sink.record_raw("/mavlink/in", records[first_tick - 1][1], good)
    sink.record_raw("/mavlink/in", records[first_tick - 1][1] + 1, bad)
    sink.record_raw("/mavlink/out", records[first_tick - 1][1] + 2, good)
    for record in records[first_tick:]:
        sink.record(*record)
    stats = sink.close()
    assert stats.raw_ignored == 1  # the frame we sent, not one we received
    outputs = {o.name: o for o in paper_controller[0].outputs}
    low, high = outputs["elevator"].min, outputs["elevator"].max
    _, values = scalars(rrd_columns(tmp_path / "servo.rrd"), lay.ELEVATOR_ACTUAL)
    assert values.tolist() == [low + 0.5 * (0.5 + 1.0) * (high - low)]


def test_the_servo_frame_is_found_inside_a_packed_datagram():
    from pymavlink.dialects.v20 import common as mavlink

    from logs.rerun_convert import servo_output_raw_frame

    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    attitude = bytes(encoder.attitude_encode(10, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0).pack(encoder))
    servo = bytes(encoder.servo_output_raw_encode(0, 0, 1500, 1750, 1400, 1500, 0, 0, 0, 0).pack(encoder))
    state = bytes(encoder.hil_state_quaternion_encode(10, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(encoder))
    assert servo_output_raw_frame(attitude + servo + state) == servo
    assert servo_output_raw_frame(attitude + state) is None
    assert servo_output_raw_frame(b"\x00garbage" + servo) is None  # no walking through bytes that start no frame
