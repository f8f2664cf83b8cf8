"""The small simulated capture with ArUco markers of tests/video/conftest.py (the same folder
under the session's base temporary directory: whichever conftest runs first writes it)."""

import pytest

from pocketrefl.simulate import simulate_capture
from pocketrefl.simulate.markers import example_layout
from pocketrefl.simulate.scene import fallback_chart

MARKER_CAPTURE = dict(width=320, height=180, frames=60, seed=3)


@pytest.fixture(scope="session")
def marker_capture(tmp_path_factory):
    """capture.json (PNG frames, true corners), capture-video.json and capture.mp4 (H.264)."""
    out = tmp_path_factory.getbasetemp() / "marker-capture"
    if not (out / "capture.mp4").is_file():
        chart = example_layout(fallback_chart(), size_mm=18.0)
        simulate_capture(out, chart=chart, video=True, progress=False, **MARKER_CAPTURE)
    return out
