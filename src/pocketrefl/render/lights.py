"""Lights of the renderer: a point light, the hand-held tube, an equirectangular environment.

Radiometric units follow the simulator (``pocketrefl.simulate.light``): a point light of
intensity I gives irradiance I cos θ / r² (mm); the tube emits ``dI = I0 sin ψ dl``; the
environment is radiance per direction. The equirectangular layout (world Z up): column
u = atan2(y, x) / 2π (mod 1) from the left edge, row v = acos(z) / π from the top (row 0 is
the zenith).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError

__all__ = [
    "PointLight",
    "TubeLight",
    "Environment",
    "sky",
    "load_environment",
    "sh_coefficients",
]


@dataclass
class PointLight:
    """Isotropic point light at ``position_mm`` (world) of intensity I."""

    position_mm: tuple[float, float, float] = (60.0, -300.0, 400.0)
    intensity: float = 1.6e5

    def __post_init__(self) -> None:
        p = np.asarray(self.position_mm, float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError("light position must be 3 finite numbers", value=self.position_mm)
        if not (np.isfinite(self.intensity) and self.intensity > 0):
            raise InputError("light intensity must be positive", value=self.intensity)


@dataclass
class TubeLight:
    """The sin-ψ tube of the capture (method.md §1): centre, axis, emitting length, I0."""

    center_mm: tuple[float, float, float] = (0.0, -300.0, 400.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    length_mm: float = 600.0
    intensity: float = 2500.0

    def __post_init__(self) -> None:
        a = np.asarray(self.axis, float)
        if a.shape != (3,) or not np.linalg.norm(a) > 0:
            raise InputError("tube axis must be a non-zero 3-vector", value=self.axis)
        if not (np.isfinite(self.length_mm) and self.length_mm > 0):
            raise InputError("tube length must be positive", value=self.length_mm)
        if not (np.isfinite(self.intensity) and self.intensity > 0):
            raise InputError("tube intensity must be positive", value=self.intensity)

    def segment(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(p0, unit axis): the segment is p0 + l axis, l in [0, length]."""
        a = np.asarray(self.axis, float)
        a = a / np.linalg.norm(a)
        return np.asarray(self.center_mm, float) - 0.5 * self.length_mm * a, a


def _directions(h: int, w: int) -> NDArray[np.float64]:
    """Unit directions of the texel centres of an (h, w) equirectangular map, (h, w, 3)."""
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(w) + 0.5) / w * 2 * np.pi
    T, P = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1)


#: Real SH constants of bands 0-2 (Ramamoorthi & Hanrahan 2001): Y00, Y1m, Y2{-2,-1,1}, Y20, Y22.
SH_C = (
    0.5 / np.sqrt(np.pi),
    np.sqrt(3 / (4 * np.pi)),
    np.sqrt(15 / (4 * np.pi)),
    np.sqrt(5 / (16 * np.pi)),
    np.sqrt(15 / (16 * np.pi)),
)


def _cell_integrals(edges: NDArray, funcs, weight=None) -> NDArray[np.float64]:
    """∫ f(t) weight(t) dt over each cell [edges[i], edges[i+1]] for each f, by 8-point
    Gauss–Legendre: (len(funcs), cells)."""
    x, w = np.polynomial.legendre.leggauss(8)
    lo, hi = edges[:-1, None], edges[1:, None]
    t = 0.5 * (hi - lo) * x[None] + 0.5 * (hi + lo)
    ww = 0.5 * (hi - lo) * w[None] * (1.0 if weight is None else weight(t))
    return np.stack([np.sum(f(t) * ww, axis=1) for f in funcs])


def sh_coefficients(radiance: NDArray) -> NDArray[np.float64]:
    """The 9 real SH coefficients (9, 3) of an equirectangular radiance map (h, w, 3).

    The radiance is taken as constant over each texel and each basis function integrated over
    the texel exactly (to rounding): every basis function is Θ(θ) Φ(φ), so the texel integral is
    ∫ Θ sin θ dθ × ∫ Φ dφ. A constant map gives exactly L_00 = L √(4π), the others 0.
    """
    h, w = radiance.shape[:2]
    c0, c1, c2, c20, c22 = SH_C
    one = lambda t: np.ones_like(t)
    A = _cell_integrals(
        np.arange(h + 1) / h * np.pi,
        [
            one,
            np.sin,
            np.cos,
            lambda t: np.sin(t) ** 2,
            lambda t: np.sin(t) * np.cos(t),
            lambda t: 3 * np.cos(t) ** 2 - 1,
        ],
        weight=np.sin,
    )
    B = _cell_integrals(
        np.arange(w + 1) / w * 2 * np.pi,
        [one, np.sin, np.cos, lambda t: np.sin(t) * np.cos(t), lambda t: np.cos(2 * t)],
    )
    # (constant, θ part, φ part) of Y00, Y1-1 (y), Y10 (z), Y11 (x), Y2-2 (xy), Y2-1 (yz),
    # Y20 (3z² - 1), Y21 (xz), Y22 (x² - y²)
    basis = [
        (c0, 0, 0),
        (c1, 1, 1),
        (c1, 2, 0),
        (c1, 1, 2),
        (c2, 3, 3),
        (c2, 4, 1),
        (c20, 5, 0),
        (c2, 4, 2),
        (c22, 3, 4),
    ]
    L = radiance.astype(np.float64)
    return np.stack([k * np.einsum("i,j,ijc->c", A[a], B[b], L) for k, a, b in basis])


@dataclass
class Environment:
    """An equirectangular environment with its mip pyramid and SH irradiance coefficients.

    Attributes
    ----------
    levels : (L, h, w, 3) float64
        Mip level l in ``levels[l, :h >> l, :w >> l]`` (2 × 2 box filter per level).
    sizes : (L, 2) int64
        (rows, columns) of each level.
    sh : (9, 3)
        SH coefficients of the radiance (:func:`sh_coefficients`).
    samples : int
        Directions per pixel for the specular part.
    """

    levels: NDArray[np.float64]
    sizes: NDArray[np.int64]
    sh: NDArray[np.float64]
    samples: int = 64

    @classmethod
    def from_image(cls, radiance: ArrayLike, *, samples: int = 64) -> Environment:
        """Build the pyramid of an (h, w, 3) linear radiance map (h, w even powers of 2 not
        needed: odd sizes drop their last row/column at each level)."""
        img = np.asarray(radiance, dtype=np.float64)
        if img.ndim != 3 or img.shape[2] < 3 or img.shape[0] < 2 or img.shape[1] < 2:
            raise InputError("an environment map must be an (h, w, 3) image", value=img.shape)
        img = img[..., :3]
        if not np.all(np.isfinite(img)) or np.any(img < 0):
            raise InputError("environment radiance must be finite and non-negative")
        if not (1 <= int(samples) <= 4096):
            raise InputError("samples must lie in [1, 4096]", field="samples", value=samples)
        h, w = img.shape[:2]
        pyr = [img]
        while min(pyr[-1].shape[:2]) >= 2:
            a = pyr[-1]
            a = a[: a.shape[0] // 2 * 2, : a.shape[1] // 2 * 2]
            pyr.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
        levels = np.zeros((len(pyr), h, w, 3))
        for i, a in enumerate(pyr):
            levels[i, : a.shape[0], : a.shape[1]] = a
        sizes = np.array([a.shape[:2] for a in pyr], np.int64)
        return cls(levels, sizes, sh_coefficients(img), int(samples))


def sky(
    height: int = 128,
    *,
    sun_dir: ArrayLike = (0.35, -0.55, 0.76),
    sun_radiance: float = 40.0,
    sun_width_deg: float = 4.0,
) -> NDArray[np.float32]:
    """A procedural sky (h, 2h, 3), linear: a blue zenith fading to a pale horizon, a soft sun
    (a Gaussian of ``sun_width_deg`` about ``sun_dir``) and a dim grey ground below."""
    d = _directions(height, 2 * height)
    z = d[..., 2]
    t = np.clip(z, 0, 1) ** 0.5
    zenith, horizon = np.array([0.25, 0.45, 0.95]), np.array([0.95, 0.97, 1.0])
    out = horizon * (1 - t[..., None]) + zenith * t[..., None]
    s = np.asarray(sun_dir, float)
    s = s / np.linalg.norm(s)
    ang = np.arccos(np.clip(d @ s, -1, 1))
    out = out + sun_radiance * np.exp(-0.5 * (ang / np.radians(sun_width_deg)) ** 2)[..., None] * [
        1.0,
        0.95,
        0.85,
    ]
    out = np.where((z < 0)[..., None], np.array([0.12, 0.11, 0.10]), out)
    return out.astype(np.float32)


def load_environment(path: str | os.PathLike[str], *, samples: int = 64) -> Environment:
    """Read an equirectangular EXR (OpenEXR) or Radiance HDR (OpenCV) as an environment."""
    path = Path(path)
    if not path.exists():
        raise InputError("environment map not found", file=path)
    suffix = path.suffix.lower()
    if suffix == ".exr":
        from ..svbrdf.images import read_exr

        img = read_exr(path)
    elif suffix in (".hdr", ".pic"):
        import cv2

        bgr = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError("cannot read the Radiance HDR file", file=path)
        img = bgr[..., ::-1]
    else:
        raise InputError(
            f"unknown environment format {suffix!r}", file=path, hint="Give an .exr or .hdr file"
        )
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    return Environment.from_image(img, samples=samples)
