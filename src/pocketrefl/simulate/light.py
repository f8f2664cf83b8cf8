"""The hand-held linear light (method.md §1): a thin diffuse tube carried over the sample.

The tube is a segment of length ``L`` (mm) whose radiant intensity per unit length is
``dI = I0 sin(psi) dl`` (``psi``: angle between the tube axis and the emission direction).
Irradiance and reflected radiance are integrals along it (:mod:`pocketrefl._shared.line_light`):

* irradiance of a receiver (closed form, derived in :func:`segment_irradiance`);
* reflected radiance of a BRDF: the Lambertian part through the closed form, the specular part by
  Gauss–Legendre quadrature crowded around the mirror point (:func:`segment_radiance`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError
from .._shared.line_light import gauss_legendre01
from .._shared.validation import as_vectors
from . import _kernels as K

__all__ = [
    "LinearLight",
    "LightPath",
    "hand_path",
    "segment_irradiance",
    "segment_radiance",
    "smooth_noise",
    "gauss_legendre01",
    "DEFAULT_INTENSITY",
]

#: Default I0 (relative units per mm): irradiance ≈ 0.975 one metre below a 400 mm tube's centre.
DEFAULT_INTENSITY = 2500.0


def smooth_noise(rng: np.random.Generator, n: int, *, modes: int = 6, cycles: float = 4.0):
    """A smooth random curve of ``n`` samples in ``[-1, 1]`` (max |value| = 1).

    A sum of ``modes`` sinusoids of random frequency (0.3 to ``cycles`` cycles over the span),
    phase and 1/f amplitude, scaled to unit peak.
    """
    t = np.linspace(0.0, 1.0, max(int(n), 1))
    f = rng.uniform(0.3, cycles, modes)
    ph = rng.uniform(0.0, 2 * np.pi, modes)
    amp = 1.0 / f
    y = (amp[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :])).sum(axis=1)
    y -= y.mean()
    peak = np.abs(y).max()
    return y / peak if peak > 0 else y


@dataclass
class LinearLight:
    """The tube: emitting length (mm), intensity I0 and quadrature settings.

    Parameters
    ----------
    length_mm
        Emitting length L of the tube, mm (default 400).
    intensity
        I0 of ``dI = I0 sin(psi) dl`` (relative radiometric units per mm). With the default
        2500 the irradiance one metre below the centre of a 400 mm tube is ≈ 0.975.
    nodes
        Most Gauss–Legendre nodes on each side of the mirror point (specular integral); each
        side uses ``clip(ceil(4 + 4 asinh(span / w)), 4, nodes)``.
    skip_tol
        Absolute radiance below which a pixel's specular integral is skipped (0: never skip),
        judged from the integrand at the mirror point times the segment length.
    """

    length_mm: float = 600.0
    intensity: float = DEFAULT_INTENSITY
    nodes: int = 16
    skip_tol: float = 1e-7

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length_mm) and 1.0 <= self.length_mm <= 5000.0):
            raise InputError(
                "light length must lie in [1, 5000] mm", field="length_mm", value=self.length_mm
            )
        if not (np.isfinite(self.intensity) and self.intensity > 0):
            raise InputError(
                "light intensity must be positive", field="intensity", value=self.intensity
            )
        if not (2 <= int(self.nodes) <= 256):
            raise InputError("nodes must lie in [2, 256]", field="nodes", value=self.nodes)
        if not (self.skip_tol >= 0):
            raise InputError("skip_tol must be >= 0", field="skip_tol", value=self.skip_tol)

    def to_dict(self) -> dict[str, Any]:
        return {
            "length_mm": float(self.length_mm),
            "intensity": float(self.intensity),
            "emission": "I0 sin(psi) per unit length",
            "nodes_per_side": int(self.nodes),
            "skip_tol": float(self.skip_tol),
        }


@dataclass
class LightPath:
    """Per-frame pose of the tube: centres and unit axes, shapes ``(F, 3)``; frame 0 is off.

    ``on[f]`` is False for the light-off frame(s).
    """

    centers: NDArray[np.float64]
    axes: NDArray[np.float64]
    length_mm: float
    on: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))

    def __post_init__(self) -> None:
        self.centers = np.ascontiguousarray(self.centers, dtype=np.float64)
        ax = np.asarray(self.axes, dtype=np.float64)
        self.axes = np.ascontiguousarray(ax / np.linalg.norm(ax, axis=1, keepdims=True))
        if self.on.size == 0:
            self.on = np.ones(len(self.centers), bool)

    def __len__(self) -> int:
        return len(self.centers)

    def endpoints(self) -> NDArray[np.float64]:
        """Segment endpoints, shape ``(F, 2, 3)`` (mm, world frame)."""
        half = 0.5 * self.length_mm * self.axes
        return np.stack([self.centers - half, self.centers + half], axis=1)

    def to_dict(self) -> dict[str, Any]:
        ep = self.endpoints()
        return {
            "units": "mm",
            "frame": "world (docs/conventions.md)",
            "length_mm": float(self.length_mm),
            "frames": [
                {
                    "frame": i,
                    "on": bool(self.on[i]),
                    "p0": [round(float(v), 6) for v in ep[i, 0]],
                    "p1": [round(float(v), 6) for v in ep[i, 1]],
                }
                for i in range(len(self))
            ],
        }


def hand_path(
    frames: int,
    *,
    x_center: float = 0.0,
    seed: int = 0,
    length_mm: float = 600.0,
    height_mm: float = 1000.0,
    y_start_mm: float = -1150.0,
    y_end_mm: float = 200.0,
    speed_variation: float = 0.4,
    height_wobble_mm: float = 15.0,
    yaw_wobble_deg: float = 3.0,
) -> LightPath:
    """A hand-carried sweep along Y (method.md §1), with a light-off frame 0.

    Parameters
    ----------
    frames
        Number of lit frames F; the path has F + 1 entries, entry 0 (light off) repeats the
        pose of entry 1.
    x_center
        X of the tube's centre (mm), the centre of the target + chart group.
    seed
        Seeds the speed profile and the wobbles.
    length_mm, height_mm
        Tube length and mean height above the plane (mm).
    y_start_mm, y_end_mm
        Y of the tube's centre at the first and last lit frames (mm).
    speed_variation
        Relative speed wander: speed = 1 + variation × smooth noise in [-1, 1].
    height_wobble_mm, yaw_wobble_deg
        Peak height wobble (mm) and yaw of the axis about Z away from X (degrees).
    """
    if frames < 1:
        raise InputError("a light path needs at least one lit frame", field="frames", value=frames)
    if not (0 <= speed_variation < 1):
        raise InputError(
            "speed_variation must lie in [0, 1)", field="speed_variation", value=speed_variation
        )
    rng = np.random.default_rng([int(seed), 0x11647])
    speed = 1.0 + speed_variation * smooth_noise(rng, frames, modes=5, cycles=3.0)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]))])
    prog = cum / cum[-1] if cum[-1] > 0 else np.zeros(frames)
    y = y_start_mm + (y_end_mm - y_start_mm) * prog
    z = height_mm + height_wobble_mm * smooth_noise(rng, frames, modes=6, cycles=6.0)
    yaw = np.deg2rad(yaw_wobble_deg) * smooth_noise(rng, frames, modes=6, cycles=5.0)
    centers = np.stack([np.full(frames, float(x_center)), y, z], axis=1)
    axes = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(frames)], axis=1)
    centers = np.concatenate([centers[:1], centers])
    axes = np.concatenate([axes[:1], axes])
    on = np.ones(frames + 1, bool)
    on[0] = False
    return LightPath(centers, axes, float(length_mm), on)


def _segment(
    p0: ArrayLike, p1: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    p0 = np.ascontiguousarray(p0, dtype=np.float64).reshape(3)
    p1 = np.ascontiguousarray(p1, dtype=np.float64).reshape(3)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    if not length > 0:
        raise InputError("the light segment has zero length", field="p1", value=p1.tolist())
    return p0, np.ascontiguousarray(d / length), length


def segment_irradiance(
    points: ArrayLike,
    normals: ArrayLike,
    p0: ArrayLike,
    p1: ArrayLike,
    intensity: float = DEFAULT_INTENSITY,
) -> NDArray[np.float64]:
    """Irradiance at receivers from the sin-psi segment ``p0``–``p1``, in closed form.

    With ``q(l) = p0 + l a`` (unit ``a``), ``w`` the perpendicular from the receiver ``x`` to
    the line (length ``h``) and ``s`` the position along the line from the foot of that
    perpendicular, ``r^2 = h^2 + s^2``, ``sin(psi) = h/r`` and ``n.wi = (n.w + s n.a)/r``, so

    ``E = I0 ∫ sin(psi) (n.wi) / r^2 ds = I0 h ∫ (n.w + s n.a) / (h^2 + s^2)^2 ds``

    ``= I0 h [ n.w (s / (2 h^2 r^2) + atan(s/h) / (2 h^3)) - n.a / (2 r^2) ]``, between the
    ends of the segment clipped to the receiver's horizon (``n.w + s n.a > 0``).

    Parameters
    ----------
    points, normals
        Receivers and their unit normals, shape ``(N, 3)`` (mm).
    p0, p1
        Segment endpoints, shape ``(3,)`` (mm).
    intensity
        I0 (per mm).

    Returns
    -------
    (N,) irradiance, I0 units / mm^2 × mm.
    """
    x = as_vectors(points, "points")
    n = as_vectors(normals, "normals")
    if n.shape != x.shape:
        n = np.broadcast_to(n, x.shape)
    p0, a, length = _segment(p0, p1)
    out = np.empty(len(x))
    for k in range(len(x)):
        out[k] = K.line_irradiance(
            x[k, 0], x[k, 1], x[k, 2], n[k, 0], n[k, 1], n[k, 2], p0, a, length, float(intensity)
        )
    return out


def segment_radiance(
    packed: ArrayLike,
    points: ArrayLike,
    wo: ArrayLike,
    p0: ArrayLike,
    p1: ArrayLike,
    intensity: float = DEFAULT_INTENSITY,
    *,
    nodes: int = 16,
    skip_tol: float = 0.0,
) -> NDArray[np.float64]:
    """Radiance reflected by a flat receiver in Z = 0 (normal +Z) lit by the segment.

    ``L_o = ∫ rho(wi, wo) (n.wi) I0 sin(psi) / r^2 dl``: the Lambertian part of ``rho`` via
    :func:`segment_irradiance`, the specular part by the mirror-point Gauss–Legendre scheme of
    ``_kernels.line_specular`` (``nodes`` per side).

    Parameters
    ----------
    packed
        A packed BRDF, shape ``(24,)`` (``BRDF.pack()``).
    points
        Receiver points, shape ``(N, 2)`` or ``(N, 3)`` (Z ignored: taken as 0), mm.
    wo
        Unit directions towards the viewer, shape ``(N, 3)``.
    p0, p1, intensity
        The segment and its I0.

    Returns
    -------
    (N, 3) RGB radiance, linear.
    """
    P = np.ascontiguousarray(packed, dtype=np.float64).reshape(-1)
    pts = np.asarray(points, dtype=np.float64)
    pts = np.ascontiguousarray(pts.reshape(-1, pts.shape[-1])[:, :2])
    w = as_vectors(wo, "wo")
    p0, a, length = _segment(p0, p1)
    glx, glw = gauss_legendre01(nodes)
    width = max(float(P[7]), 1e-3)
    out = np.zeros((len(pts), 3))
    f = np.empty(3)
    for k in range(len(pts)):
        e = K.line_irradiance(pts[k, 0], pts[k, 1], 0.0, 0.0, 0.0, 1.0, p0, a, length, intensity)
        out[k] = P[1:4] * e / math.pi
        if P[0] != 0:
            K.line_specular(
                P,
                pts[k, 0],
                pts[k, 1],
                w[k, 0],
                w[k, 1],
                w[k, 2],
                width,
                p0,
                a,
                length,
                float(intensity),
                glx,
                glw,
                float(skip_tol),
                f,
            )
            out[k] += f
    return out
