"""The loop starts and flies on a headless companion computer: no display, and Rerun never imported.

``autopilot fly`` runs in a fresh interpreter with ``DISPLAY`` and
``WAYLAND_DISPLAY`` unset and ``--rerun off``, logging to MCAP as a
deployment does; afterwards the interpreter reports whether any ``rerun``
module was imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

_PROBE = """
import json, sys
from autopilot.cli import main
status = main(sys.argv[1:])
rerun = sorted(m for m in sys.modules if m == "rerun" or m.startswith(("rerun.", "rerun_")))
print("PROBE " + json.dumps({"status": status, "rerun_modules": rerun}))
"""


@pytest.mark.slow
def test_flies_without_a_display_and_without_importing_rerun(repo_root, tmp_path, controller_file) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(repo_root)
    env["XDG_CONFIG_HOME"] = str(tmp_path / "xdg")
    args = ["fly", "--controller", str(controller_file), "--duration", "3", "--rerun", "off", "--quiet",
            "--log", str(tmp_path / "runs")]
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=90
    )
    probe = json.loads(next(line for line in done.stdout.splitlines() if line.startswith("PROBE "))[6:])
    assert probe["status"] == 0, done.stderr
    assert probe["rerun_modules"] == []
    assert "1 engage(s)" in done.stdout  # it flew
    assert list((tmp_path / "runs").glob("*.mcap")) and not list((tmp_path / "runs").glob("*.rrd"))
