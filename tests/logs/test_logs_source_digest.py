"""A run log names the exact code that flew (``source_sha256``), not just the version."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from logs.reader import open_run
from logs.recorder import McapRecorder
from logs.run_file import source_digest

ROOT = Path(__file__).resolve().parents[2]


def test_the_digest_changes_when_any_source_file_changes(tmp_path: Path) -> None:
    for package in ("autopilot", "design", "hil", "logs"):
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    before = source_digest(tmp_path)
    assert before == source_digest(ROOT)
    law = tmp_path / "autopilot" / "law.py"
    law.write_text(law.read_text() + "\n# one more line\n")
    changed = source_digest(tmp_path)
    assert changed != before
    (tmp_path / "hil" / "__pycache__").mkdir(exist_ok=True)
    (tmp_path / "hil" / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"compiled")
    assert source_digest(tmp_path) == changed  # compiled files are not source: the digest ignores them


def test_every_run_log_carries_the_digest(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder.create(path, aircraft_name="paper-1985") as recorder:
        recorder.record("/events", 0, {"timestamp": {"sec": 0, "nsec": 0}, "level": 2, "message": "x", "name": "t", "file": "", "line": 0})
    run = open_run(path)
    assert run.run_metadata["source_sha256"] == source_digest()
    assert len(run.run_metadata["source_sha256"]) == 64


def test_log_info_shows_the_digest(tmp_path: Path) -> None:
    from logs.summary import format_info, run_info

    path = tmp_path / "run.mcap"
    with McapRecorder.create(path, aircraft_name="paper-1985"):
        pass
    info = run_info(open_run(path))
    assert info["source_sha256"] == source_digest()
    assert f"(source sha256 {source_digest()[:16]})" in format_info(info)


@pytest.mark.slow
def test_replay_says_when_the_run_was_flown_by_other_code(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    sample = ROOT / "tests" / "data" / "sample_run.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "autopilot", "replay", str(sample)],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=120,
    )
    # The committed sample predates source_sha256: replay says it cannot tell.
    assert "does not say which code flew it" in result.stdout, result.stdout + result.stderr
