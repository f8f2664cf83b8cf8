"""Headless Chromium for the viewer's end-to-end tests (Debian's ``chromium``, software GL).

Locally the tests skip when Chromium or playwright is absent; in CI (``CI=true``) they fail.
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "render"))


def _missing(what: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{what} is missing in CI (.ci/run installs it)")
    pytest.skip(f"{what} is not installed")


@pytest.fixture(scope="session")
def chromium_context():
    """A persistent headless Chromium context with a fresh user data dir."""
    from pocketrefl.viewer.browser import find_chromium, headless_context

    if find_chromium() is None:
        _missing("chromium")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _missing("the playwright package")
    with headless_context() as ctx:
        yield ctx


@pytest.fixture(scope="session")
def viewer_url():
    """The viewer serving a uniform, glossy 32 × 32 SVBRDF (a broad lobe, dim diffuse)."""
    import numpy as np
    from tiny_svbrdf import shipped_packed, uniform_svbrdf

    from pocketrefl.viewer import serve

    P = shipped_packed()
    lobe = int(np.argmin(np.abs(P[:, 7] - 0.2)))  # a glossy reference, roughness ≈ 0.2
    server = serve(uniform_svbrdf(0.05, 0.5, lobe=lobe, ry=32, rx=32), port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server.url
    server.shutdown()
    server.server_close()
