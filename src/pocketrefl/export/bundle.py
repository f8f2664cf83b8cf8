"""One export run: fit the PBR material and write a glTF, MaterialX or texture-set folder."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import InputError
from .._shared.io import atomic_dir, write_json_atomic
from .._shared.validation import check_method
from ..svbrdf import SVBRDF
from ..svbrdf import load as load_svbrdf
from .gltf import write_glb
from .materialx import write_materialx
from .pbr import PBRFit, fit_pbr
from .textures import encode, write_png, write_texture_set

__all__ = ["export", "TARGETS", "FORMAT"]

FORMAT = "pocketrefl-pbr/1"
TARGETS = ("gltf", "materialx", "textures")


def _name(src: Any, name: str | None) -> str:
    raw = name if name is not None else (Path(src).name if not isinstance(src, SVBRDF) else "")
    clean = re.sub(r"[^A-Za-z0-9_-]+", "_", str(raw)).strip("_")
    if not clean or not clean[0].isalpha():
        clean = f"pocketrefl_{clean}" if clean else "pocketrefl"
    return clean


def _error_preview(fit: PBRFit, path: Path) -> None:
    import matplotlib

    e = np.nan_to_num(fit.fit_error, nan=0.0)
    top = float(np.percentile(e, 99)) or 1.0
    rgb = matplotlib.colormaps["magma"](np.clip(e / top, 0, 1))[..., :3]
    write_png(path, encode(rgb, srgb=False))


def export(
    src: SVBRDF | str | os.PathLike[str],
    to: str,
    out: str | os.PathLike[str],
    *,
    name: str | None = None,
    bits: int = 16,
    quadrature: str = "coarse",
    max_angle_deg: float | None = 80.0,
    fit: PBRFit | None = None,
    progress: bool = False,
) -> Path:
    """Fit the glTF PBR material to an SVBRDF and write it as ``to`` into the folder ``out``.

    Parameters
    ----------
    src
        An SVBRDF or its folder (formats.md).
    to
        ``"gltf"`` (``{name}.glb``), ``"materialx"`` (``{name}.mtlx`` + ``textures/``) or
        ``"textures"`` (the texture set: PNG and EXR per map).
    out
        Output folder; it appears only when complete (written to a temporary folder renamed at
        the end) and replaces an existing one.
    name
        Base name of the files (default: the SVBRDF folder's name).
    bits
        PNG bit depth of the texture set (8 or 16; the .glb always uses 8-bit PNGs).
    quadrature, max_angle_deg
        Passed to :func:`~pocketrefl.export.pbr.fit_pbr`.
    fit
        A fit already made (skips fitting).

    Every folder also holds ``pbr_fit.json`` (``pocketrefl-pbr/1``: the fit's summary, IOR,
    files) and ``fit_error.png`` (a preview of the per-texel fit error).
    """
    check_method(to, TARGETS, "export target")
    if bits not in (8, 16):
        raise InputError("bits must be 8 or 16", field="bits", value=bits)
    sv = src if isinstance(src, SVBRDF) else load_svbrdf(src)
    base = _name(src, name)
    if fit is None:
        fit = fit_pbr(sv, quadrature=quadrature, max_angle_deg=max_angle_deg, progress=progress)
    out = Path(out)
    with atomic_dir(out) as tmp:
        files: dict[str, Any]
        if to == "gltf":
            write_glb(fit, tmp / f"{base}.glb", base)
            files = {"glb": f"{base}.glb"}
        elif to == "materialx":
            tex = write_texture_set(fit, tmp / "textures", base, bits=bits)
            rel = {k: f"textures/{v['png']}" for k, v in tex.items() if "png" in v}
            write_materialx(fit, tmp / f"{base}.mtlx", rel, base)
            files = {"mtlx": f"{base}.mtlx", "textures": {k: f"textures/{v}" for k, v in
                     ((k, e.get("png", e.get("exr"))) for k, e in tex.items())}}  # fmt: skip
        else:
            files = {"textures": write_texture_set(fit, tmp, base, bits=bits)}
        _error_preview(fit, tmp / "fit_error.png")
        write_json_atomic(
            tmp / "pbr_fit.json",
            {
                "format": FORMAT,
                "target": to,
                "name": base,
                "size_mm": [float(v) for v in fit.size_mm],
                "resolution": [int(fit.resolution[1]), int(fit.resolution[0])],
                "ior": float(fit.ior),
                "summary": _json_safe(fit.summary()),
                "files": files,
            },
        )
    return out


def _json_safe(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}
