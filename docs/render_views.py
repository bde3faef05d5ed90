"""Render what a person sees into ``docs/images/``: the demo's Rerun view and the ``--plot`` pictures.

Flies the demo (``autopilot fly``, the built-in simulator, 80 s in
lockstep), then

* opens the demo's own recording (the live sink's ``.rrd``) in Rerun's
  viewer run headless (``rerun --headless``, listening on 127.0.0.1 only) and
  saves a screenshot of its default layout: ``rerun_default.png``;
* builds the recording again from the run log (``autopilot view --save``)
  and screenshots it too: ``rerun_from_log.png`` (the two must look alike);
* ``autopilot analyze --plot``: ``analyze_plot.png``.

The headless viewer needs a Vulkan adapter; without a GPU, Mesa's software
one (Debian: ``apt-get install mesa-vulkan-drivers``) works and takes about
20 s a picture on two cores. Run from the repository root::

    XDG_CONFIG_HOME=$(mktemp -d) PYTHONPATH=. python docs/render_views.py [--out docs/images]

``tests/viewer/test_render_views.py`` runs it (into a temporary folder) in the
slow suite.
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Window size of the screenshots (logical points).
WINDOW = "1600x1000"
#: Seconds the viewer is given to load and lay out a recording before the screenshot.
SETTLE_S = 15.0
#: How long the viewer may take to answer (software rendering is slow).
ANSWER_TIMEOUT_S = 120.0


def vulkan_adapter_missing() -> str | None:
    """Why the headless viewer cannot start here, or ``None`` when an ICD is installed."""
    if shutil.which("rerun") is None and not (Path(sys.executable).parent / "rerun").exists():
        return "the rerun executable (rerun-sdk) is not installed"
    icds = [p for d in ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d") for p in glob.glob(f"{d}/*.json")]
    if not icds and "VK_ICD_FILENAMES" not in os.environ:
        return "no Vulkan driver for the headless Rerun viewer (apt-get install mesa-vulkan-drivers)"
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _autopilot(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "autopilot", *args], check=True, stdout=subprocess.DEVNULL)


def screenshot(rrd: Path, png: Path, *, settle_s: float = SETTLE_S) -> Path:
    """Open ``rrd`` in a headless viewer on a free loopback port and save its whole window to ``png``."""
    import rerun as rr

    rerun_exe = Path(sys.executable).parent / "rerun"
    viewer = rr.Viewer.spawn(
        headless=True,
        port=_free_port(),
        hide_welcome_screen=True,
        executable_path=str(rerun_exe) if rerun_exe.exists() else None,
        extra_args=["--window-size", WINDOW, "--bind", "127.0.0.1"],
    )
    try:
        _retry(lambda: viewer.open(str(rrd.resolve())))
        time.sleep(settle_s)
        _retry(lambda: viewer.save_screenshot(str(png.resolve())))
    finally:
        viewer.quit()
    if not png.exists():
        raise RuntimeError(f"the viewer said it saved {png}, but there is no such file")
    return png


def _retry(call, *, timeout_s: float = ANSWER_TIMEOUT_S) -> None:
    """Call until the viewer answers (each call waits up to 15 s); raise the last error after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            call()
            return
        except (ConnectionError, TimeoutError, RuntimeError):
            if time.monotonic() > deadline:
                raise
            time.sleep(2.0)


def render(out: Path, *, duration_s: float | None = None) -> list[Path]:
    """Fly the demo and write the pictures into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="render-views-") as tmp:
        work = Path(tmp)
        mcap = work / "demo.mcap"
        fly = ["fly", "--log", str(mcap), "--quiet"]
        if duration_s is not None:
            fly += ["--duration", str(duration_s)]
        _autopilot(*fly)
        _autopilot("view", str(mcap), "--save", str(work / "from_log.rrd"))
        written = [
            screenshot(mcap.with_suffix(".rrd"), out / "rerun_default.png"),
            screenshot(work / "from_log.rrd", out / "rerun_from_log.png"),
        ]
        plot = out / "analyze_plot.png"
        plot.unlink(missing_ok=True)
        _autopilot("analyze", str(mcap), "--plot", str(plot))
        written.append(plot)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "images")
    parser.add_argument("--duration", type=float, default=None, help="flight time (default: the demo's 80 s)")
    args = parser.parse_args(argv)
    missing = vulkan_adapter_missing()
    if missing:
        print(f"Error: cannot render: {missing}", file=sys.stderr)
        return 1
    for path in render(args.out, duration_s=args.duration):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
