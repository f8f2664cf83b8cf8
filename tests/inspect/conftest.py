"""The ``marker_capture`` fixture of tests/video/conftest.py (both build the same folder under
the session's base temporary directory, so it is simulated once per session)."""

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "_video_conftest", Path(__file__).parents[1] / "video" / "conftest.py"
)
_video = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_video)
marker_capture = _video.marker_capture
