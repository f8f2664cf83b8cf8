"""The machine and the package versions a figure was measured with.

The paper's method on the clipped metals is sensitive to rounding (its DTW paths through their
saturated runs), and the DTW kernel's speed depends on the CPU's vector unit: the same capture
and code gave other figures in another environment (README), so the validation and speed JSONs
say which one it was.
"""

from __future__ import annotations

import hashlib
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["ENV_PACKAGES", "environment", "source_digest"]

#: Packages whose versions :func:`environment` records.
ENV_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "opencv-python-headless", "av")


def environment() -> dict[str, Any]:
    """pocketrefl's version, Python, the CPU (model, AVX/FMA extensions, count) and the
    versions of :data:`ENV_PACKAGES` (None where one is not installed)."""
    from .. import __version__

    versions = {}
    for name in ENV_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    cpu, flags = _cpu()
    return {
        "pocketrefl": __version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": cpu,
        "vector_extensions": flags,
        "cpu_count": os.cpu_count(),
        "packages": versions,
    }


def _cpu() -> tuple[str, list[str] | None]:
    """The CPU's model name and its vector extensions from /proc/cpuinfo (Linux); elsewhere
    what platform knows, and None."""
    name, flags = None, None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and name is None:
                    name = value.strip()
                elif key == "flags" and flags is None:
                    flags = sorted(f for f in value.split() if f.startswith(("avx", "fma")))
                if name is not None and flags is not None:
                    break  # the first processor's lines are enough
    except OSError:
        pass
    return name or platform.processor() or platform.machine(), flags


def source_digest(root: str | os.PathLike[str] | None = None) -> str:
    """SHA-256 of every file of the package (code and data, not ``__pycache__``), by path and
    content: it changes with anything that could change a result computed by this code.

    ``root``: the folder to digest (default: the installed ``pocketrefl`` package).
    """
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts or path.suffix == ".pyc":
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()
