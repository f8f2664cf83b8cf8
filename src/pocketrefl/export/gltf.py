"""A binary glTF 2.0 (.glb) of the fitted material on a quad of the target's size.

The container (glTF 2.0 spec, "GLB File Format Specification"): a 12-byte header (magic
``glTF``, version 2, total length), a JSON chunk (padded with spaces to 4 bytes) and a BIN chunk
(padded with zeros), all little-endian.

Geometry: the target lies in glTF's ground plane, normal +Y, in metres, centred on the origin:
our world (X right, Y, Z up; conventions.md) maps to glTF (x, y, z) = (X, Z, −Y), so the
target's corner (x_mm, y_mm) sits at ((x_mm − W/2)/1000, 0, −(y_mm − H/2)/1000). glTF puts the
UV origin at the top-left of an image, and the maps have the target's y = 0 edge in their top
row, so TEXCOORD_0 = (x_mm / W, y_mm / H), the SVBRDF's own uv, with no flip. The tangent is
+x (increasing u) with w = +1, so glTF's bitangent N × T = −z points to increasing Y = image up,
the +Y of the OpenGL-convention normal map.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._shared.io import atomic_path
from .pbr import PBRFit
from .textures import encode, opengl_normal, png_bytes

__all__ = ["glb_bytes", "write_glb", "quad_geometry"]

_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_FLOAT = 5126
_UNSIGNED_SHORT = 5123
_LINEAR, _LINEAR_MIPMAP_LINEAR, _CLAMP = 9729, 9987, 33071


def quad_geometry(size_mm) -> dict[str, np.ndarray]:
    """Positions (m), normals, tangents, UVs and indices of the target quad (module docstring)."""
    w, h = float(size_mm[0]), float(size_mm[1])
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)  # (x_mm, y_mm)
    pos = np.stack(
        [(corners[:, 0] - w / 2) / 1000, np.zeros(4), -(corners[:, 1] - h / 2) / 1000], axis=1
    )
    return {
        "POSITION": pos.astype(np.float32),
        "NORMAL": np.tile(np.float32([0, 1, 0]), (4, 1)),
        "TANGENT": np.tile(np.float32([1, 0, 0, 1]), (4, 1)),
        "TEXCOORD_0": (corners / [w, h]).astype(np.float32),
        "indices": np.array([0, 1, 2, 0, 2, 3], np.uint16),  # counter-clockwise seen from +y
    }


class _Bin:
    """The BIN chunk under construction: 4-byte aligned buffer views."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []

    def add(self, payload: bytes, target: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        view: dict[str, Any] = {
            "buffer": 0,
            "byteOffset": len(self.data),
            "byteLength": len(payload),
        }
        if target is not None:
            view["target"] = target
        self.data += payload
        self.views.append(view)
        return len(self.views) - 1


def _accessors(bin_: _Bin, geom: dict[str, np.ndarray]) -> tuple[list[dict], dict[str, int]]:
    accessors, attributes = [], {}
    kinds = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
    for key in ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_0"):
        a = geom[key]
        acc = {
            "bufferView": bin_.add(a.tobytes(), _ARRAY_BUFFER),
            "componentType": _FLOAT,
            "count": len(a),
            "type": kinds[a.shape[1]],
        }
        if key == "POSITION":  # required for positions (spec 3.6.2.4)
            acc["min"] = [float(v) for v in a.min(axis=0)]
            acc["max"] = [float(v) for v in a.max(axis=0)]
        attributes[key] = len(accessors)
        accessors.append(acc)
    idx = geom["indices"]
    accessors.append(
        {
            "bufferView": bin_.add(idx.tobytes(), _ELEMENT_ARRAY_BUFFER),
            "componentType": _UNSIGNED_SHORT,
            "count": len(idx),
            "type": "SCALAR",
        }
    )
    return accessors, attributes


def _images(fit: PBRFit) -> dict[str, bytes]:
    """PNG payloads: baseColor (sRGB), metallicRoughness (linear, G = roughness, B = metallic),
    specular (RGB = specularColor, sRGB; A = specular, linear), normal (linear, OpenGL)."""
    ones = np.ones(fit.resolution, np.float32)
    spec = np.dstack(
        [encode(fit.specular_color, srgb=True), encode(fit.specular, srgb=False)[..., None]]
    )
    out = {
        "baseColor": png_bytes(encode(fit.base_color, srgb=True)),
        "metallicRoughness": png_bytes(
            encode(np.dstack([ones, fit.roughness, fit.metallic]), srgb=False)
        ),
        "specular": png_bytes(spec),
    }
    if fit.normal is not None:
        out["normal"] = png_bytes(encode(opengl_normal(fit.normal), srgb=False))
    return out


def glb_bytes(fit: PBRFit, name: str = "pocketrefl") -> bytes:
    """The .glb file of the fit: one node, one quad mesh, one material with 8-bit textures."""
    bin_ = _Bin()
    accessors, attributes = _accessors(bin_, quad_geometry(fit.size_mm))
    images, textures, index = [], [], {}
    for key, payload in _images(fit).items():
        images.append({"name": key, "mimeType": "image/png", "bufferView": bin_.add(payload)})
        textures.append({"sampler": 0, "source": len(images) - 1})
        index[key] = len(textures) - 1
    material: dict[str, Any] = {
        "name": name,
        "pbrMetallicRoughness": {
            "baseColorTexture": {"index": index["baseColor"]},
            "metallicRoughnessTexture": {"index": index["metallicRoughness"]},
        },
        "extensions": {
            "KHR_materials_specular": {
                "specularTexture": {"index": index["specular"]},
                "specularColorTexture": {"index": index["specular"]},
            },
            "KHR_materials_ior": {"ior": float(fit.ior)},
        },
        "extras": {"pocketrefl_fit": fit.summary()},
    }
    if "normal" in index:
        material["normalTexture"] = {"index": index["normal"]}
    doc = {
        "asset": {"version": "2.0", "generator": f"pocketrefl {__version__}"},
        "extensionsUsed": ["KHR_materials_ior", "KHR_materials_specular"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [
            {
                "name": name,
                "primitives": [{"attributes": attributes, "indices": 4, "material": 0, "mode": 4}],
            }
        ],
        "materials": [material],
        "textures": textures,
        "images": images,
        "samplers": [
            {
                "magFilter": _LINEAR,
                "minFilter": _LINEAR_MIPMAP_LINEAR,
                "wrapS": _CLAMP,
                "wrapT": _CLAMP,
            }
        ],
        "accessors": accessors,
        "bufferViews": bin_.views,
    }
    bin_.data += b"\0" * (-len(bin_.data) % 4)
    doc["buffers"] = [{"byteLength": len(bin_.data)}]
    js = json.dumps(_finite(doc), separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_.data)
    return b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(js), b"JSON"),
            js,
            struct.pack("<I4s", len(bin_.data), b"BIN\0"),
            bytes(bin_.data),
        ]
    )


def _finite(obj: Any) -> Any:
    """JSON has no NaN: replace non-finite floats (e.g. an empty fit's statistics) by None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_glb(fit: PBRFit, path: str | os.PathLike[str], name: str = "pocketrefl") -> Path:
    """Write :func:`glb_bytes` atomically to ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(glb_bytes(fit, name))
    return path
