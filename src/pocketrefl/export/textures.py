"""Texture maps of a PBR fit, encoded as Blender, Unreal and glTF expect (docs/export.md).

Colour maps (base colour, specular colour) are sRGB-encoded in PNG; data maps (metallic,
roughness, specular, packed ORM, normal) are linear; EXR files hold every map in linear float.
Images have the target's y = 0 edge in their top row (the SVBRDF's row 0), which is glTF's
v = 0 (UV origin at the top-left) and v = 1 in the v-up conventions of Blender and MaterialX.
The normal map is in the OpenGL convention (+X right = +x_mm, +Y up in the image = −y_mm).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_path
from ..svbrdf.images import write_exr
from .pbr import PBRFit

__all__ = [
    "Texture",
    "texture_maps",
    "encode",
    "png_bytes",
    "write_png",
    "write_texture_set",
    "BITS",
]

BITS = (8, 16)


@dataclass(frozen=True)
class Texture:
    """One texture map: a file-name suffix, its linear values (H, W[, C]) and its encoding."""

    suffix: str
    values: NDArray[np.float32]
    srgb: bool
    description: str


def _srgb(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """IEC 61966-2-1 sRGB encoding of linear [0, 1] values."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def encode(values: ArrayLike, *, srgb: bool, bits: int = 8) -> NDArray[np.integer]:
    """Linear [0, 1] values -> uint8 / uint16 codes, sRGB-encoded if ``srgb``."""
    if bits not in BITS:
        raise InputError("PNG bit depth must be 8 or 16", field="bits", value=bits)
    x = np.asarray(values, dtype=np.float64)
    y = _srgb(x) if srgb else np.clip(x, 0.0, 1.0)
    top = 255 if bits == 8 else 65535
    return np.round(y * top).astype(np.uint8 if bits == 8 else np.uint16)


def png_bytes(codes: NDArray[np.integer]) -> bytes:
    """PNG file bytes of a grey, RGB or RGBA uint8/uint16 image (channels in RGB(A) order)."""
    a = np.ascontiguousarray(codes)
    if a.ndim == 3 and a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    elif a.ndim == 3 and a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_RGBA2BGRA)
    elif a.ndim != 2:
        raise InputError(f"cannot encode an image of shape {a.shape} as PNG")
    ok, buf = cv2.imencode(".png", a)
    if not ok:  # pragma: no cover - OpenCV fails only on unsupported dtypes
        raise InputError("could not encode PNG", value=str(a.dtype))
    return buf.tobytes()


def write_png(path: str | os.PathLike[str], codes: NDArray[np.integer]) -> None:
    """Write :func:`png_bytes` atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(png_bytes(codes))


def opengl_normal(normal: NDArray[np.float32]) -> NDArray[np.float32]:
    """Tangent-space normals (local frame: x = x_mm, y = y_mm) -> OpenGL-convention values
    in [0, 1]: (n_x, −n_y, n_z)/2 + 1/2, since the image's up is −y_mm."""
    n = np.asarray(normal, np.float32) * np.float32([1, -1, 1])
    return (0.5 * n + 0.5).astype(np.float32)


def texture_maps(fit: PBRFit) -> list[Texture]:
    """Every map of the texture set (docs/export.md), in a fixed order."""
    ones = np.ones(fit.resolution, np.float32)
    maps = [
        Texture("BaseColor", fit.base_color, True, "glTF baseColor (sRGB)"),
        Texture("Metallic", fit.metallic, False, "glTF metallic (linear)"),
        Texture("Roughness", fit.roughness, False, "glTF perceptual roughness, α = r² (linear)"),
        Texture(
            "ORM",
            np.dstack([ones, fit.roughness, fit.metallic]),
            False,
            "packed R = occlusion (1), G = roughness, B = metallic (linear; Unreal, glTF)",
        ),
        Texture("Specular", fit.specular, False, "KHR_materials_specular specular (linear)"),
        Texture(
            "SpecularColor",
            fit.specular_color,
            True,
            "KHR_materials_specular specularColor (sRGB); f0 = ((ior−1)/(ior+1))² × it",
        ),
    ]
    if fit.normal is not None:
        maps.append(Texture("Normal", opengl_normal(fit.normal), False, "OpenGL normal (linear)"))
    return maps


def write_texture_set(
    fit: PBRFit, folder: str | os.PathLike[str], name: str, *, bits: int = 16, exr: bool = True
) -> dict[str, dict[str, str]]:
    """Write ``{name}_{suffix}.png`` (and ``.exr``) for every map into ``folder``.

    Returns ``{suffix: {"png": file, "exr": file, "colorspace": ...}}`` (names relative to the
    folder). The fit error goes to ``{name}_FitError.exr`` only (data, not a texture; NaN where the
    SVBRDF was not reconstructed).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, dict[str, str]] = {}
    for t in texture_maps(fit):
        entry = {"png": f"{name}_{t.suffix}.png", "colorspace": "srgb" if t.srgb else "linear"}
        write_png(folder / entry["png"], encode(t.values, srgb=t.srgb, bits=bits))
        if exr:
            entry["exr"] = f"{name}_{t.suffix}.exr"
            write_exr(folder / entry["exr"], t.values)
        files[t.suffix] = entry
    if exr:
        write_exr(folder / f"{name}_FitError.exr", fit.fit_error)  # NaN: not fitted
        files["FitError"] = {"exr": f"{name}_FitError.exr", "colorspace": "data"}
    return files
