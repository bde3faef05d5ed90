"""Unfinished, truncated, corrupt and foreign files: read what can be read, else a clear error, never a traceback."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from logs import channels
from logs.errors import LogFormatError
from logs.mcap_format import MAGIC as MCAP_MAGIC
from logs.reader import open_run

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "tests" / "data" / "sample_run.mcap"


def _cli_process(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autopilot", *args], capture_output=True, text=True, timeout=60, cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


def _first_chunk_end(data: bytes) -> int:
    """Byte offset just past the first chunk record (opcode 0x06)."""
    pos = len(MCAP_MAGIC)
    while True:
        opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        pos += 9 + length
        if opcode == 0x06:
            return pos


@pytest.mark.parametrize("fraction", [0.15, 0.3, 0.5, 0.7, 0.9, 0.97, 0.999])
def test_a_cut_file_is_read_up_to_its_last_complete_chunk(tmp_path: Path, fraction: float) -> None:
    data = SAMPLE.read_bytes()
    full = open_run(SAMPLE)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    run = open_run(cut)
    assert not run.finished and run.recovered and "never finished" in run.recovery_note
    assert 0 < run.counts[channels.SETPOINT.topic] <= full.counts[channels.SETPOINT.topic]
    ticks = run.arrays(channels.SETPOINT.topic)["tick"]
    assert list(ticks) == list(range(len(ticks)))  # a prefix of the run, nothing skipped
    assert run.attachments.keys() == full.attachments.keys()
    assert run.run_metadata == full.run_metadata


def test_more_bytes_never_give_fewer_messages(tmp_path: Path) -> None:
    data = SAMPLE.read_bytes()
    counts = []
    for k, end in enumerate(range(_first_chunk_end(data), len(data) + 1, max(1, len(data) // 23))):
        cut = tmp_path / f"cut{k}.mcap"
        cut.write_bytes(data[:end])
        counts.append(open_run(cut).message_count)
    assert counts == sorted(counts) and counts[-1] > counts[0]


def test_cut_before_the_first_chunk_is_a_clear_error(tmp_path: Path) -> None:
    data = SAMPLE.read_bytes()
    cut = tmp_path / "head.mcap"
    cut.write_bytes(data[: _first_chunk_end(data) - 1])
    with pytest.raises(LogFormatError, match="truncated"):
        open_run(cut)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", "not an MCAP file"),
        (b"hello, this is a text file\n", "not an MCAP file"),
        (b'{"format": "hil-autopilot/controller"}', "not an MCAP file"),
        (MCAP_MAGIC, "truncated"),
    ],
)
def test_not_mcap_is_a_clear_error(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFormatError, match=match):
        open_run(path)


def test_a_flipped_byte_inside_a_chunk_is_a_clear_error(tmp_path: Path) -> None:
    data = bytearray(SAMPLE.read_bytes())
    end = _first_chunk_end(bytes(data))
    data[end - 100] ^= 0xFF
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match="chunk at byte"):
        run = open_run(bad)
        run.arrays_many(run.topics)


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess[str]:
    """``autopilot ARGS`` in this process: an uncaught exception (a traceback) fails the test."""
    from autopilot.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, out.out, out.err)


@pytest.mark.parametrize("command", [["log", "info"], ["analyze"], ["analyze", "--json"]])
def test_cli_reports_damaged_files_without_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]
) -> None:
    data = bytearray(SAMPLE.read_bytes())
    cases = {"text.mcap": b"not an mcap file", "head.mcap": bytes(data[:200])}
    data[_first_chunk_end(bytes(data)) - 100] ^= 0xFF
    cases["corrupt.mcap"] = bytes(data)
    for name, content in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        done = _cli(capsys, *command, str(path))
        assert done.returncode == 2, (name, done.stdout, done.stderr)
        assert done.stderr.startswith("Error: ") and "Traceback" not in done.stderr, done.stderr


def test_analyze_names_the_missing_channels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from logs.recorder import McapRecorder

    path = tmp_path / "telemetry_only.mcap"
    with McapRecorder.create(path, aircraft_name="paper") as rec:
        rec.record_raw(channels.MAVLINK_IN.topic, 1, b"\xfd\x00")
    done = _cli(capsys, "analyze", str(path))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    for topic in (channels.SETPOINT.topic, channels.COMMAND.topic, channels.CONTROLLER_STATE.topic):
        assert topic in done.stderr
    info = _cli(capsys, "log", "info", "--json", str(path))
    assert info.returncode == 0 and json.loads(info.stdout)["messages"] == 2


def test_missing_file_is_a_clear_error_from_the_real_command(tmp_path: Path) -> None:
    done = _cli_process("log", "info", str(tmp_path / "nope.mcap"))
    assert done.returncode == 2 and "No such file" in done.stderr and "Traceback" not in done.stderr


def test_strict_mcap_reader_rejects_what_we_recover(tmp_path: Path) -> None:
    """The independent reader needs the summary; ours recovers the same file (documents the difference)."""
    from mcap.reader import make_reader

    data = SAMPLE.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    shutil.copy(cut, tmp_path / "copy.mcap")
    with open(cut, "rb") as f, pytest.raises(Exception):  # noqa: B017 - any error of the other library
        list(make_reader(f, validate_crcs=True).iter_messages())
    assert open_run(tmp_path / "copy.mcap").message_count > 0


def test_a_damaged_record_length_in_a_finished_file_is_corrupt_not_recovered(tmp_path: Path) -> None:
    data = bytearray(SAMPLE.read_bytes())
    end = _first_chunk_end(bytes(data))
    data[end + 1 : end + 9] = (2**40).to_bytes(8, "little")  # the record after the first chunk claims 1 TiB
    bad = tmp_path / "bad_length.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"corrupt.*footer"):
        open_run(bad)
