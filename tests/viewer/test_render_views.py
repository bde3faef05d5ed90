"""docs/render_views.py renders the demo's views headless; run in the slow suite so the pictures cannot rot."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _render_module():
    spec = importlib.util.spec_from_file_location("render_views", ROOT / "docs" / "render_views.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_the_demo_views_render_headless(tmp_path, monkeypatch):
    render_views = _render_module()
    missing = render_views.vulkan_adapter_missing()
    if missing:
        pytest.skip(f"cannot render the Rerun view headless: {missing}")
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    written = render_views.render(tmp_path, duration_s=12.0)
    assert [p.name for p in written] == ["rerun_default.png", "rerun_from_log.png", "analyze_plot.png"]
    import matplotlib.image as mpimg

    for path in written:
        image = mpimg.imread(path)
        assert image.shape[0] >= 600 and image.shape[1] >= 800, (path, image.shape)
        assert float(np.std(image[..., :3])) > 0.02, f"{path} is a blank picture"
