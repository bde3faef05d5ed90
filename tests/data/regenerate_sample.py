"""Regenerate the committed sample run and its golden summaries.

    PYTHONPATH=. python tests/data/regenerate_sample.py [--goldens-only]

Flies ``autopilot fly`` in lockstep against the built-in simulator (the
paper's aircraft, controller designed on the fly at 50 Hz, scenario
``tests/data/sample_scenario.toml``: an airspeed step, a pitch step and an
impulse disturbance in 30 s) and keeps its run log as
``tests/data/sample_run.mcap``; then writes the goldens
``sample_run.info.json``, ``sample_run.info.txt``, ``sample_run.analyze.json``
and ``sample_run.analyze.txt`` from the library functions behind ``autopilot
log info`` and ``autopilot analyze``. The goldens are outputs, never edited by
hand; ``tests/logs/test_logs_sample.py`` compares them with what the code says
about the committed file today. ``--goldens-only`` keeps the sample file and
rewrites the goldens (after a deliberate change of what the commands print).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SAMPLE = HERE / "sample_run.mcap"
SCENARIO = HERE / "sample_scenario.toml"


def write_sample(path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "sample_run.mcap"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CONFIG_HOME": str(Path(tmp) / "config")}
        subprocess.run(
            [sys.executable, "-m", "autopilot", "fly", "--scenario", str(SCENARIO.relative_to(ROOT)),
             "--log", str(log), "--rerun", "off", "--quiet"],
            check=True, cwd=ROOT, env=env, timeout=300, stdout=subprocess.DEVNULL,
        )
        path.unlink(missing_ok=True)
        path.write_bytes(log.read_bytes())


def goldens(path: Path) -> dict[str, str]:
    """File name -> text of every golden summary of the run at ``path``."""
    from autopilot.run_log import sent_disturbances
    from logs.analyze_run import analyze_run
    from logs.reader import open_run
    from logs.summary import format_analysis, format_info, run_info

    run = open_run(path)
    info = run_info(run)
    result, _, _ = analyze_run(run, disturbances=sent_disturbances(run))
    return {
        "sample_run.info.json": json.dumps(info, indent=2) + "\n",
        "sample_run.info.txt": format_info(info) + "\n",
        "sample_run.analyze.json": json.dumps(result, indent=2) + "\n",
        "sample_run.analyze.txt": format_analysis(result) + "\n",
    }


def main() -> int:
    if "--goldens-only" not in sys.argv[1:]:
        write_sample(SAMPLE)
    for name, text in goldens(SAMPLE).items():
        (HERE / name).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
