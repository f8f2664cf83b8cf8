"""What the viewer's page uploads as textures, computed from an SVBRDF folder at serve time.

* the maps d, s (RGB), the normal map (flat when absent), the residual, and the k lobe indices
  and weights per texel, padded to a multiple of four (RGBA layers);
* each chart lobe b_j (method.md Eq. 13's normalized lobes, conventions.md) tabulated in the
  isotropic bivariate form b_j(θ_h, θ_d) on the φ_d = 90° slice (Romeiro et al. 2008: the
  (θ_h, θ_d) plane carries nearly all of an isotropic BRDF's variation): ``LOBE_SIZE`` bins in
  each, θ_h sampled as (i / n)² · 90° (MERL's square-root spacing, dense at the peak), θ_d
  uniform;
* a handful of directional lights standing for the procedural sky (equal-energy samples of its
  upper hemisphere, ``env_lights``);
* optionally the glTF PBR fit (``pocketrefl.export.fit_pbr``) for comparison.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..brdf._kernels import PART_SPECULAR, eval_packed_many
from ..svbrdf import SVBRDF

__all__ = ["LOBE_SIZE", "lobe_tables", "lobe_directions", "env_lights", "pack", "pbr_pack"]

#: Bins of the (θ_h, θ_d) lobe tables.
LOBE_SIZE = 90
#: Largest value a half-float texture holds.
HALF_MAX = 65000.0


def lobe_directions(n: int = LOBE_SIZE) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """wi, wo (n·n, 3) at the bin centres: θ_h = ((i + ½)/n)² 90°, θ_d = (j + ½)/n · 90°,
    φ_h = 0, φ_d = 90° (Rusinkiewicz 1998 half/difference angles), row-major in (i, j)."""
    th = ((np.arange(n) + 0.5) / n) ** 2 * (np.pi / 2)
    td = (np.arange(n) + 0.5) / n * (np.pi / 2)
    TH, TD = np.meshgrid(th, td, indexing="ij")
    # difference vector at φ_d = 90° is (0, sin θ_d, cos θ_d); rotate about y by θ_h
    d = np.stack([np.zeros_like(TD), np.sin(TD), np.cos(TD)], -1).reshape(-1, 3)
    c, s = np.cos(TH).ravel(), np.sin(TH).ravel()
    wi = np.stack([c * d[:, 0] + s * d[:, 2], d[:, 1], -s * d[:, 0] + c * d[:, 2]], 1)
    h = np.stack([s, np.zeros_like(s), c], 1)
    wo = 2 * np.sum(wi * h, 1, keepdims=True) * h - wi
    return wi, wo


def lobe_tables(sv: SVBRDF, n: int = LOBE_SIZE) -> NDArray[np.float32]:
    """(J, n, n) normalized lobes b_j(θ_h, θ_d) of the chart's specular tiles, 0 below the
    horizon, clipped to the half-float range."""
    packed, norms = sv._lobes()
    wi, wo = lobe_directions(n)
    out = np.zeros((len(norms), n * n))
    for j, t in enumerate(sv.chart.specular):
        if packed is not None:
            rgb = eval_packed_many(packed[j], wi, wo, PART_SPECULAR)
        else:
            rgb = t.brdf.eval_specular(wi, wo)
        out[j] = rgb.sum(axis=1) / norms[j] if norms[j] > 0 else 0.0
    out[:, (wi[:, 2] <= 0) | (wo[:, 2] <= 0)] = 0.0
    return np.clip(out, 0.0, HALF_MAX).reshape(len(norms), n, n).astype(np.float32)


def env_lights(n: int = 16, height: int = 64) -> NDArray[np.float32]:
    """``n`` directional lights (n, 6) = direction, irradiance at normal incidence (RGB), that
    split the procedural sky's upper hemisphere into equal-energy parts (stratified inversion of
    its luminance × solid-angle distribution; each light carries 1/n of the hemisphere's power
    with its texel's colour)."""
    from ..render.lights import _directions, sky

    rad = sky(height).astype(np.float64)
    h, w = rad.shape[:2]
    d = _directions(h, w)
    edges = np.cos(np.arange(h + 1) / h * np.pi)
    omega = np.broadcast_to(((2 * np.pi / w) * (edges[:-1] - edges[1:]))[:, None], (h, w))
    up = d[..., 2] > 0
    energy = np.where(up, rad.mean(axis=2) * omega, 0.0).ravel()
    cdf = np.cumsum(energy)
    total = cdf[-1]
    picks = np.searchsorted(cdf, (np.arange(n) + 0.5) / n * total)
    out = np.zeros((n, 6), np.float32)
    for i, p in enumerate(picks):
        col = rad.reshape(-1, 3)[p]
        out[i, :3] = d.reshape(-1, 3)[p]
        out[i, 3:] = col / col.mean() * (total / n)
    return out


def _rgba(a: NDArray, fill: float = 0.0) -> NDArray[np.float32]:
    a = np.asarray(a, np.float32)
    if a.ndim == 2:
        a = a[..., None]
    pad = np.full((*a.shape[:2], 4 - a.shape[2]), fill, np.float32)
    return np.concatenate([a, pad], axis=2)


def pack(sv: SVBRDF, *, name: str = "") -> tuple[dict[str, Any], bytes]:
    """The page's data: a JSON header naming each float32 array's offset, and the bytes."""
    ry, rx = sv.resolution
    k = sv.lobe_index.shape[2]
    k4 = -(-k // 4) * 4
    idx = np.zeros((ry, rx, k4), np.float32)
    wts = np.zeros((ry, rx, k4), np.float32)
    idx[..., :k] = sv.lobe_index
    wts[..., :k] = sv.lobe_weight
    normal = (
        sv.normal
        if sv.normal is not None
        else np.dstack([np.zeros((ry, rx, 2)), np.ones((ry, rx))])
    )
    dom = np.take_along_axis(sv.lobe_index, np.argmax(sv.lobe_weight, axis=2)[..., None], 2)
    res = np.nan_to_num(sv.residual, nan=-1.0)
    arrays = {
        "diffuse": _rgba(sv.diffuse),
        "specular": _rgba(sv.specular),
        "normal": _rgba(normal),
        "extra": _rgba(np.dstack([res, dom[..., 0].astype(np.float32)])),
        # (layers, ry, rx, 4): layer l holds lobes 4l .. 4l + 3
        "lobe_index": np.ascontiguousarray(idx.reshape(ry, rx, k4 // 4, 4).transpose(2, 0, 1, 3)),
        "lobe_weight": np.ascontiguousarray(wts.reshape(ry, rx, k4 // 4, 4).transpose(2, 0, 1, 3)),
        "lobes": lobe_tables(sv),
        "env": env_lights(),
    }
    return _bundle(
        arrays,
        {
            "name": name,
            "size_mm": [float(v) for v in sv.size_mm],
            "resolution": [int(rx), int(ry)],
            "k": int(k),
            "layers": k4 // 4,
            "lobe_size": LOBE_SIZE,
            "lobe_names": [t.name for t in sv.chart.specular],
            "has_normal": sv.normal is not None,
        },
    )


def pbr_pack(sv: SVBRDF) -> tuple[dict[str, Any], bytes] | None:
    """The glTF PBR fit's maps (``pocketrefl.export.fit_pbr``), or None if it is unavailable:
    ``pbr_a`` = (base colour, metallic), ``pbr_b`` = (f0, roughness), ``pbr_c`` =
    (specular weight, fit error)."""
    try:
        from ..export import fit_pbr
    except ImportError:
        return None
    fit = fit_pbr(sv)
    arrays = {
        "pbr_a": _rgba(np.dstack([fit.base_color, fit.metallic])),
        "pbr_b": _rgba(np.dstack([fit.f0, fit.roughness])),
        "pbr_c": _rgba(np.dstack([fit.specular, np.nan_to_num(fit.fit_error, nan=-1.0)])),
    }
    return _bundle(arrays, {"summary": json.loads(json.dumps(fit.summary()))})


def _bundle(arrays: dict[str, NDArray], header: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """Concatenate float32 arrays; ``header["arrays"][name]`` = their byte offset and shape."""
    header = {**header, "arrays": {}}
    chunks, offset = [], 0
    for key, a in arrays.items():
        b = np.ascontiguousarray(a, np.float32).tobytes()
        header["arrays"][key] = {"offset": offset, "shape": list(a.shape)}
        chunks.append(b)
        offset += len(b)
    return header, b"".join(chunks)
