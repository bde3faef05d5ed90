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
    err = capsys.readouterr().err
    assert "exists" in err
    assert "--force" in err and "overwrite=True" not in err  # the command line's words, not Python's
    assert main(["design", "--out", str(out_path), "--force"]) == 0
    assert read_controller_file(out_path).aircraft_name == "paper-1985"


def test_bad_rate_and_bad_file_exit_with_an_error(tmp_path: Path, capsys) -> None:
    assert main(["design", "--rate-hz", "1000"]) == 2
    assert "rate_hz 1000.0 is outside the allowed loop rates 10..400 Hz" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(builtin_aircraft_path("paper").read_text().replace("q = 50.0", "q = -1.0", 1))
    assert main(["design", str(bad)]) == 2
    assert "bad.toml: design.channels[0].q: got -1.0; allowed: a finite number > 0 (the output weight" in capsys.readouterr().err


GA = Path(__file__).parent / "data" / "ga_slow_engine.toml"


def test_verdicts_of_the_slow_engine_case_on_the_command_line(capsys) -> None:
    # Designed with the engine lag in the model (the file's default) N would be improper: the CLI says by how much.
    assert main(["design", str(GA)]) == 2
    assert "the lowest that works is 4" in capsys.readouterr().err
    assert main(["design", str(GA), "--actuators", "ignore"]) == 0
    out = capsys.readouterr().out
    assert "Verdict: DO NOT FLY" in out and "UNSTABLE" in out
    assert "Beside it (not in the controller file): the design with the actuators in the model" in out
    assert main(["design", str(GA), "--actuators", "ignore", "--strict"]) == 2
    assert "strict: the verdict is 'do not fly'" in capsys.readouterr().err
    assert main(["design", str(GA), "--raise-degrees", "--loop-delay-ms", "20", "--pole-rtol", "1e-9"]) == 0
    out = capsys.readouterr().out
    assert "Verdict: FLY WITH CARE" in out and "loop delay 20 ms" in out
    assert "the controller file holds the design with the actuators in the model with fast poles added" in out


def test_paper_report_keeps_the_printed_table_and_says_what_the_file_holds(capsys) -> None:
    assert main(["design", "--actuators", "in-model", "--raise-degrees"]) == 0
    out = capsys.readouterr().out
    assert "the controller file holds the design with the actuators in the model" in out
    assert "Beside it (not in the controller file): the rigid-body design" in out
    assert "Printed (paper) vs computed (the paper's rigid-body design)" in out
    assert "\nVerdict: FLY WITH CARE" in out
