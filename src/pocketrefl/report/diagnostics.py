"""The optional ``diagnostics.npz`` of an SVBRDF folder: what the report shows of the alignment.

Written by ``pipeline.reconstruct(..., diagnostics=True)`` (off by default). Arrays:

* ``tile_names``, ``tile_roles`` (J,): the chart tiles in the capture's sampling order;
* ``before`` (J, T, 3) float32: each tile's calibrated sequence r̄ · d_L (method.md Eq. 5, in
  reflectance units) before alignment; ``after`` (J, T, 3): the same warped to the canonical
  reference (Eq. 10); ``match`` (J, T): the normalized matching signals (Eq. 7);
* ``positions`` (J, T): the source frame each reference frame was taken from (the warp);
* ``reference`` (): the canonical reference's name; ``neighbourhoods`` (N, k): the candidate
  neighbourhoods (indices into the chart's specular tiles).

A tiled run keeps no per-tile sequences; its file then holds ``neighbourhoods`` and
``reference`` only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.io import atomic_path

__all__ = [
    "FILE",
    "diagnostics_arrays",
    "write_diagnostics",
    "with_diagnostics",
    "read_diagnostics",
]

FILE = "diagnostics.npz"


def diagnostics_arrays(diag: dict[str, Any]) -> dict[str, np.ndarray]:
    """The arrays of ``diagnostics.npz`` from ``reconstruct_samples``' diagnostics dict."""
    out: dict[str, np.ndarray] = {
        "reference": np.array(str(diag.get("reference", ""))),
        "neighbourhoods": np.asarray(diag.get("neighbourhoods", np.zeros((0, 0))), np.int64),
    }
    cal, al = diag.get("calibrated"), diag.get("tiles_aligned")
    if cal is not None and al is not None:
        out.update(
            tile_names=np.array(cal.tile_names),
            tile_roles=np.array(cal.tile_roles),
            before=np.asarray(cal.tiles, np.float32),
            after=np.asarray(al.warped, np.float32),
            match=np.asarray(cal.tiles_match, np.float32),
            positions=np.asarray(al.positions, np.float32),
        )
    return out


def write_diagnostics(diag: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``diagnostics.npz`` atomically (compressed)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **diagnostics_arrays(diag))
    return path


def with_diagnostics(extra_files, diag: dict[str, Any]):
    """An ``extra_files`` callable for :func:`pocketrefl.svbrdf.save` that writes the
    diagnostics into the folder, then runs ``extra_files`` (if any)."""

    def write(folder: Path) -> None:
        write_diagnostics(diag, Path(folder) / FILE)
        if extra_files is not None:
            extra_files(folder)

    return write


def read_diagnostics(folder: str | os.PathLike[str]) -> dict[str, np.ndarray] | None:
    """The arrays of ``folder/diagnostics.npz``, or None if the folder has none."""
    path = Path(folder) / FILE
    if not path.exists():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
