"""``autopilot design``: report, --json, --out, refusals (in process, through the real dispatcher)."""

from __future__ import annotations

import json
from pathlib import Path

from autopilot.cli import main
from design.aircraft_file import builtin_aircraft_path
from design.controller_file import read_controller_file


def test_default_report_shows_design_and_printed_table(capsys) -> None:
    assert main(["design"]) == 0
    out = capsys.readouterr().out
    for needle in ("Decoupler N(s)", "Channel 1: airspeed", "Channel 2: pitch", "J*  =", "hidden modes",
                   "Printed (paper) vs computed", "DIFFERS: (6)", "2% settling"):
        assert needle in out, needle


def test_json_report_and_controller_file(tmp_path: Path, capsys) -> None:
    out_path = tmp_path / "controller.json"
    assert main(["design", str(builtin_aircraft_path("navion")), "--rate-hz", "100", "--out", str(out_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["aircraft"]["name"] == "navion" and report["reference"] == []
    controller = read_controller_file(out_path)
    assert controller.rate_hz == 100.0 and controller.sha256 == report["controller_file"]["sha256"]
    assert main(["design", "--out", str(out_path)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["design", "--out", str(out_path), "--force"]) == 0
    assert read_controller_file(out_path).aircraft_name == "paper-1985"


def test_bad_rate_and_bad_file_exit_with_an_error(tmp_path: Path, capsys) -> None:
    assert main(["design", "--rate-hz", "1000"]) == 2
    assert "rate_hz 1000.0 is outside the allowed loop rates 10..400 Hz" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(builtin_aircraft_path("paper").read_text().replace("q = 50.0", "q = -1.0", 1))
    assert main(["design", str(bad)]) == 2
    assert "bad.toml: design.channels[0].q: got -1.0; allowed: a finite number > 0 (the output weight" in capsys.readouterr().err
