"""Height fields of bumpy targets and their tangent-space normal maps (method.md §7).

Each builder returns an ``(R_y, R_x)`` height map in mm over the target's frame (texel
convention of docs/conventions.md: row r, column c at ``((c + 0.5) W / R_x, (r + 0.5) H / R_y)``
mm); :func:`normal_map` turns heights into unit normals ``(-dh/dx, -dh/dy, 1) / norm`` in the
local shading frame (x along x_mm, y along y_mm, z out of the surface).

* :func:`embossing`: raised plateaus (discs and rings) with smooth shoulders, like embossed card;
* :func:`weave`: the over–under undulation of a plain weave, ``A sin(2 pi x / p) sin(2 pi y / p)``;
* :func:`hammered`: hammered metal, paraboloid dimples on a jittered lattice, softened creases.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from .._shared.errors import InputError

__all__ = ["HEIGHTFIELD_METHODS", "embossing", "weave", "hammered", "normal_map", "texel_grid"]


def texel_grid(
    size_mm: tuple[float, float], resolution: tuple[int, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Texel-centre coordinates ``(x_mm, y_mm)``, each ``(R_y, R_x)``."""
    ry, rx = (int(v) for v in resolution)
    if not (ry >= 4 and rx >= 4):
        raise InputError("a height field needs at least 4 x 4 texels", value=resolution)
    w, h = (float(v) for v in size_mm)
    x = (np.arange(rx) + 0.5) * w / rx
    y = (np.arange(ry) + 0.5) * h / ry
    return np.meshgrid(x, y)


def _smoothstep(t: NDArray[np.float64]) -> NDArray[np.float64]:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def embossing(
    size_mm: tuple[float, float],
    resolution: tuple[int, int],
    seed: int = 0,
    *,
    height_mm: float = 0.35,
    shoulder_mm: float = 2.0,
    shapes: int = 14,
) -> NDArray[np.float64]:
    """Raised discs and rings of ``height_mm`` with smoothstep shoulders ``shoulder_mm`` wide.

    The steepest slope is ``1.5 height / shoulder`` (15° with the defaults; 90 % of the texels
    are tilted by under 6°).
    """
    x, y = texel_grid(size_mm, resolution)
    rng = np.random.default_rng([int(seed), 0xE3B])
    w, h = (float(v) for v in size_mm)
    hgt = np.zeros_like(x)
    for _ in range(int(shapes)):
        cx, cy = rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h
        r = rng.uniform(0.05, 0.14) * min(w, h)
        d = np.hypot(x - cx, y - cy)
        if rng.uniform() < 0.5:  # a disc
            prof = _smoothstep((r - d) / shoulder_mm + 0.5)
        else:  # a ring of width r / 2
            prof = _smoothstep((r / 4 - np.abs(d - r)) / shoulder_mm + 0.5)
        hgt = np.maximum(hgt, prof)
    return height_mm * hgt


def weave(
    size_mm: tuple[float, float],
    resolution: tuple[int, int],
    seed: int = 0,
    *,
    height_mm: float = 0.25,
    pitch_mm: float = 6.0,
) -> NDArray[np.float64]:
    """A plain weave's undulation ``A sin(2 pi x / p) sin(2 pi y / p)`` (``seed`` unused).

    The steepest slope is ``2 pi A / p`` (14.7° with the defaults; median tilt 10°).
    """
    del seed
    x, y = texel_grid(size_mm, resolution)
    k = 2.0 * np.pi / float(pitch_mm)
    return float(height_mm) * np.sin(k * x) * np.sin(k * y)


def hammered(
    size_mm: tuple[float, float],
    resolution: tuple[int, int],
    seed: int = 0,
    *,
    depth_mm: float = 1.5,
    spacing_mm: float = 8.0,
    soften_mm: float = 0.6,
) -> NDArray[np.float64]:
    """Hammered metal: ``-depth (1 - (d / spacing)^2)`` about the nearest of jittered lattice
    sites (d: distance to it), the creases between dimples blurred by a Gaussian of
    ``soften_mm``. With the defaults the median tilt is 6.5°, the 99th percentile 12°."""
    x, y = texel_grid(size_mm, resolution)
    rng = np.random.default_rng([int(seed), 0x4A33])
    w, h = (float(v) for v in size_mm)
    s = float(spacing_mm)
    gx = np.arange(-s, w + 2 * s, s)
    gy = np.arange(-s, h + 2 * s, s)
    sx, sy = np.meshgrid(gx, gy)
    sx = sx.ravel() + rng.uniform(-0.3, 0.3, sx.size) * s
    sy = sy.ravel() + rng.uniform(-0.3, 0.3, sy.size) * s
    best = np.full(x.shape, np.inf)
    for px, py in zip(sx, sy, strict=True):
        best = np.minimum(best, (x - px) ** 2 + (y - py) ** 2)
    hgt = -float(depth_mm) * (1.0 - best / (s * s))
    ry, rx = x.shape
    sigma = (float(soften_mm) * ry / h, float(soften_mm) * rx / w)
    return gaussian_filter(hgt, sigma, mode="nearest")


HEIGHTFIELD_METHODS: dict[str, Callable[..., NDArray[np.float64]]] = {
    "embossing": embossing,
    "weave": weave,
    "hammered": hammered,
}
"""Name → height-field builder ``(size_mm, resolution, seed) -> (R_y, R_x)`` mm."""


def normal_map(height_mm: NDArray[np.float64], size_mm: tuple[float, float]) -> NDArray[np.float64]:
    """Unit tangent-space normals ``(R_y, R_x, 3)`` of a height map (central differences).

    ``n = (-dh/dx, -dh/dy, 1) / |.|`` with x along the columns (x_mm) and y along the rows
    (y_mm), texel spacings ``W / R_x`` and ``H / R_y``.
    """
    hm = np.asarray(height_mm, np.float64)
    ry, rx = hm.shape
    w, h = (float(v) for v in size_mm)
    dy, dx = np.gradient(hm, h / ry, w / rx)
    n = np.stack([-dx, -dy, np.ones_like(hm)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
