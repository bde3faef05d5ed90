"""``analyze --plot``: the picture's title, markers, limits and timing come from the run; never overwritten."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))

from regenerate_sample import SAMPLE


@pytest.mark.slow
def test_plot_is_written_said_so_and_never_overwritten_without_force(tmp_path, capsys):
    from autopilot.cli import main

    plot = tmp_path / "run.png"
    assert main(["analyze", "--plot", str(plot), str(SAMPLE)]) == 0
    assert f"Plot written to {plot}" in capsys.readouterr().out
    first = plot.read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    plot.write_bytes(b"keep me")
    assert main(["analyze", "--plot", str(plot), str(SAMPLE)]) == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and str(plot) in err and "--force" in err
    assert plot.read_bytes() == b"keep me"
    assert main(["analyze", "--plot", str(plot), "--force", str(SAMPLE)]) == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_plot_context_is_the_runs_limits_period_steps_and_disturbances():
    from autopilot.run_log import sent_disturbances
    from logs.analyze_run import analyze_run
    from logs.plot import context_from_run, plot_title
    from logs.reader import open_run
    from logs.summary import controller_sha256, run_info

    run = open_run(SAMPLE)
    result, arrays, _ = analyze_run(run, disturbances=sent_disturbances(run))
    controller = run.attachment_json("controller.json")
    context = context_from_run(arrays, result, controller)
    outputs = {o["name"]: (o["min"], o["max"]) for o in controller["outputs"]}
    assert dict(context.limits) == outputs
    assert context.period_s == pytest.approx(1.0 / controller["rate_hz"])
    assert list(context.steps_s) == sorted({s["flight_time_s"] for s in result["steps"]}) and context.steps_s
    events = arrays["/events"]
    assert len(context.disturbances_s) == int((events["name"] == "disturbance").sum())
    title = plot_title(run_info(run), controller_sha256(run))
    info = run_info(run)
    assert info["file"] in title and f"aircraft {info['aircraft']}" in title
    assert controller_sha256(run)[:12] in title and info["start_time_utc"] in title


def test_the_plot_library_refuses_an_existing_file(tmp_path):
    import numpy as np

    from logs.errors import LogError
    from logs.plot import plot_run

    existing = tmp_path / "x.png"
    existing.write_bytes(b"")
    with pytest.raises(LogError, match="refusing to overwrite"):
        plot_run({}, np.zeros((0, 2)), existing)
