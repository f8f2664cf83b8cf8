"""Headless Chromium for the viewer's tests, benchmark and screenshots (playwright).

Debian's ``chromium`` (``/usr/bin/chromium``) with software GL (SwiftShader through ANGLE), a
fresh user data folder, no network services; playwright never downloads a browser here.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "find_chromium", "headless_context"]

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def find_chromium() -> str | None:
    """The Chromium executable: /usr/bin/chromium, else ``chromium`` on PATH, else None."""
    return CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")


@contextlib.contextmanager
def headless_context(**kw: Any) -> Iterator[Any]:
    """A playwright persistent browser context of headless Chromium (keyword arguments go to
    ``launch_persistent_context``, e.g. ``viewport``)."""
    from playwright.sync_api import sync_playwright

    exe = find_chromium()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (apt-get install chromium)")
    with sync_playwright() as p, tempfile.TemporaryDirectory() as user_dir:
        ctx = p.chromium.launch_persistent_context(
            user_dir, executable_path=exe, headless=True, args=list(CHROMIUM_ARGS), **kw
        )
        try:
            yield ctx
        finally:
            ctx.close()
