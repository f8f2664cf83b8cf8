"""What the renderer sees: a pinhole camera, a surface carrying the texture, lights.

World frame as the capture's (conventions.md): millimetres, right-handed, Z up. Every surface
is centred at the origin and gives each hit its texture position (x_mm, y_mm) and its local
shading frame (Tx along x_mm, Ty along y_mm, N the outward normal; formats.md).

Texture mapping (``mapping``):

* ``"true"``: the texture keeps its millimetre scale (W × H = the SVBRDF's ``size_mm``) and
  repeats beyond its edges; on the cylinder x_mm runs along the axis and y_mm along the arc
  (both lengths true), on the sphere (x_mm, y_mm) are the azimuthal-equidistant coordinates
  about the top (distances from the top along meridians are true; lengths across them
  stretch by θ / sin θ);
* ``"stretch"``: the texture spans the surface's extent once: the plane, the cylinder's length
  × its upper half circumference, or the sphere's upper hemisphere (geodesic disc of radius
  π R / 2 fitted into the texture).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError

__all__ = [
    "Camera",
    "Plane",
    "Cylinder",
    "Sphere",
    "SURFACES",
    "MAPPINGS",
    "make_surface",
    "default_camera",
]

MAPPINGS = ("true", "stretch")


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass
class Camera:
    """A pinhole camera: eye and look-at point (mm), up vector, vertical field of view (deg)."""

    eye: NDArray[np.float64]
    look_at: NDArray[np.float64]
    width: int
    height: int
    fov_deg: float = 30.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        self.eye = np.asarray(self.eye, float).reshape(3)
        self.look_at = np.asarray(self.look_at, float).reshape(3)
        if not (0.0 < self.fov_deg < 179.0):
            raise InputError("field of view must lie in (0, 179) degrees", value=self.fov_deg)
        if self.width < 1 or self.height < 1:
            raise InputError("image size must be positive", value=(self.width, self.height))
        if np.linalg.norm(self.look_at - self.eye) <= 0:
            raise InputError("the camera's eye and look-at point coincide", value=self.eye.tolist())

    def rays(self) -> NDArray[np.float64]:
        """Unit ray directions through the pixel centres, (height × width, 3), row-major."""
        f = _unit(self.look_at - self.eye)
        r = np.cross(f, np.asarray(self.up, float))
        if np.linalg.norm(r) < 1e-9:
            r = np.cross(f, [0.0, 1.0, 0.0])
        r = _unit(r)
        u = np.cross(r, f)
        t = math.tan(math.radians(self.fov_deg) / 2)
        xs = (2 * (np.arange(self.width) + 0.5) / self.width - 1) * t * self.width / self.height
        ys = (1 - 2 * (np.arange(self.height) + 0.5) / self.height) * t
        X, Y = np.meshgrid(xs, ys)
        d = f[None] + X.reshape(-1, 1) * r[None] + Y.reshape(-1, 1) * u[None]
        return _unit(d)


def _nearest_root(b: NDArray, c: NDArray) -> NDArray[np.float64]:
    """Smallest positive root t of t² + 2 b t + c = 0 (inf where none)."""
    disc = b * b - c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t0, t1 = -b - sq, -b + sq
    t = np.where(t0 > 1e-9, t0, np.where(t1 > 1e-9, t1, np.inf))
    return np.where(ok, t, np.inf)


class Plane:
    """A flat rectangle ``extent_mm`` (W, H) in Z = 0, centred at the origin (the capture's
    target plane: x_mm = X + W/2, y_mm = Y + H/2)."""

    def __init__(self, size_mm: ArrayLike, extent_mm: ArrayLike | None = None, mapping="true"):
        self.size = np.asarray(size_mm, float)
        self.extent = self.size.copy() if extent_mm is None else np.asarray(extent_mm, float)
        self.mapping = mapping

    @property
    def radius(self) -> float:
        """Radius of a bounding sphere about the origin (mm)."""
        return float(np.linalg.norm(self.extent) / 2)

    def intersect(self, o: NDArray, d: NDArray) -> NDArray[np.float64]:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        p = o[None] + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        inside = (np.abs(p[:, 0]) <= self.extent[0] / 2) & (np.abs(p[:, 1]) <= self.extent[1] / 2)
        return np.where(inside, t, np.inf)

    def frame(self, p: NDArray) -> tuple[NDArray, NDArray]:
        """Texture position (M, 2) in mm and local frames (M, 3, 3) (rows Tx, Ty, N)."""
        xy = p[:, :2] + self.extent / 2
        if self.mapping == "stretch":
            xy = xy * self.size / self.extent
        F = np.broadcast_to(np.eye(3), (len(p), 3, 3))
        return xy, F


class Cylinder:
    """A cylinder of ``radius_mm`` and ``length_mm`` with its axis along X through the origin;
    the point at angle φ from the top (towards +Y) is (X, R sin φ, R cos φ)."""

    def __init__(self, size_mm: ArrayLike, radius_mm: float, length_mm: float, mapping="true"):
        self.size = np.asarray(size_mm, float)
        self.R = float(radius_mm)
        self.length = float(length_mm)
        self.mapping = mapping

    @property
    def radius(self) -> float:
        return float(math.hypot(self.R, self.length / 2))

    def intersect(self, o: NDArray, d: NDArray) -> NDArray[np.float64]:
        a = d[:, 1] ** 2 + d[:, 2] ** 2
        a = np.where(a > 1e-15, a, 1e-15)
        b = (o[1] * d[:, 1] + o[2] * d[:, 2]) / a
        c = (o[1] ** 2 + o[2] ** 2 - self.R**2) / a
        t = _nearest_root(b, c)
        x = o[0] + np.where(np.isfinite(t), t, 0.0) * d[:, 0]
        return np.where(np.abs(x) <= self.length / 2, t, np.inf)

    def frame(self, p: NDArray) -> tuple[NDArray, NDArray]:
        phi = np.arctan2(p[:, 1], p[:, 2])
        x, y = p[:, 0] + self.length / 2, self.R * phi
        if self.mapping == "stretch":
            xy = np.stack([x * self.size[0] / self.length, (phi / np.pi + 0.5) * self.size[1]], 1)
        else:
            xy = np.stack([x - self.length / 2 + self.size[0] / 2, y + self.size[1] / 2], 1)
        s, c = np.sin(phi), np.cos(phi)
        z = np.zeros_like(phi)
        F = np.stack(
            [
                np.stack([z + 1, z, z], 1),
                np.stack([z, c, -s], 1),
                np.stack([z, s, c], 1),
            ],
            1,
        )
        return xy, F


class Sphere:
    """A sphere of ``radius_mm`` about the origin, textured about its top (0, 0, R)."""

    def __init__(self, size_mm: ArrayLike, radius_mm: float, mapping="true"):
        self.size = np.asarray(size_mm, float)
        self.R = float(radius_mm)
        self.mapping = mapping
        # mm of texture per mm of geodesic distance from the top
        self.scale = (
            self.size / (np.pi * self.R) if mapping == "stretch" else np.ones(2, dtype=float)
        )

    @property
    def radius(self) -> float:
        return self.R

    def intersect(self, o: NDArray, d: NDArray) -> NDArray[np.float64]:
        return _nearest_root(d @ o, float(o @ o) - self.R**2)

    def position(self, xy: NDArray) -> NDArray[np.float64]:
        """Surface point of texture position ``xy`` (M, 2) mm (inverse of the mapping)."""
        q = (xy - self.size / 2) / self.scale
        rho = np.linalg.norm(q, axis=1)
        sinc = np.sinc(rho / (np.pi * self.R))  # sin(ρ/R) / (ρ/R), finite at ρ = 0
        return np.column_stack([q * sinc[:, None], self.R * np.cos(rho / self.R)])

    def frame(self, p: NDArray) -> tuple[NDArray, NDArray]:
        n = _unit(p)
        theta = np.arccos(np.clip(n[:, 2], -1, 1))
        psi = np.arctan2(n[:, 1], n[:, 0])
        q = self.R * theta[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
        xy = q * self.scale + self.size / 2
        eps = 1e-3
        tx = self.position(xy + [eps, 0]) - self.position(xy - [eps, 0])
        tx = _unit(tx - np.sum(tx * n, 1, keepdims=True) * n)
        ty = np.cross(n, tx)
        return xy, np.stack([tx, ty, n], 1)


SURFACES = ("plane", "cylinder", "sphere")


def make_surface(
    kind: str, size_mm: ArrayLike, *, mapping: str = "true", radius_mm=None, extent_mm=None
):
    """A surface by name (``SURFACES``) for a texture of ``size_mm`` (W, H).

    Defaults: the plane is W × H; the cylinder is W long with R = H / π (its upper half
    circumference is H); the sphere has R = max(W, H) / π (the texture reaches the equator).
    """
    if kind not in SURFACES:
        raise InputError(f"unknown surface {kind!r}", hint=f"Valid: {', '.join(SURFACES)}")
    if mapping not in MAPPINGS:
        raise InputError(f"unknown mapping {mapping!r}", hint=f"Valid: {', '.join(MAPPINGS)}")
    W, H = (float(v) for v in np.asarray(size_mm, float))
    if radius_mm is not None and not (np.isfinite(radius_mm) and radius_mm > 0):
        raise InputError("radius must be positive", field="radius_mm", value=radius_mm)
    if kind == "plane":
        return Plane((W, H), extent_mm, mapping)
    if kind == "cylinder":
        length = W if extent_mm is None else float(np.asarray(extent_mm, float).reshape(-1)[0])
        return Cylinder((W, H), radius_mm or H / np.pi, length, mapping)
    return Sphere((W, H), radius_mm or max(W, H) / np.pi, mapping)


def default_camera(surface, width: int, height: int) -> Camera:
    """The capture's view (conventions.md: from +Y, 40° from the normal), framing the surface."""
    r = surface.radius
    fov = 30.0
    dist = 1.15 * r / math.sin(math.radians(fov / 2))
    el = math.radians(50.0)
    eye = np.array([0.0, dist * math.cos(el), dist * math.sin(el)])
    return Camera(eye, np.zeros(3), width, height, fov)
