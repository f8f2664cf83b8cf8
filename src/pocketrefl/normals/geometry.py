"""Geometry of the spherical-cap references (method.md §7): normals and sample grids.

A cap is the part of a sphere of radius R above the chart plane whose base is a disc of radius
``r_b <= R`` centred at ``center_mm`` in the chart's millimetre frame (formats.md, ``caps``). Its
sphere centre lies ``z_c = sqrt(R^2 - r_b^2)`` below the plane, so the cap point above a plane
point at offset ``(dx, dy)`` from the centre has the unit normal

    n = (dx, dy, sqrt(R^2 - dx^2 - dy^2)) / R,

tilted by at most ``asin(r_b / R)``. The chart frame's axes are those of the target's local
shading frame (docs/conventions.md), so these normals are tangent-space normals of the target.
Cap pixels are found by mapping a grid of points of the base disc through the chart homography
(mm to image pixels); the height of the cap above the plane (parallax) is not modelled: the
normal belongs to the plane point the homography maps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError

__all__ = ["cap_normals", "cap_grid", "max_tilt_deg", "CAP_INSET"]

CAP_INSET = 0.9
"""Fraction of the base radius sampled (the rim, where the cap meets the card, is left out)."""


def cap_normals(
    center_mm: ArrayLike, base_radius_mm: float, sphere_radius_mm: float, xy_mm: ArrayLike
) -> NDArray[np.float64]:
    """Unit normals of a spherical cap above chart-plane points.

    Parameters
    ----------
    center_mm
        (2,) centre of the cap's base disc in the chart frame, mm.
    base_radius_mm, sphere_radius_mm
        r_b and R (``0 < r_b <= R``), mm.
    xy_mm
        (N, 2) chart-frame points, mm.

    Returns
    -------
    (N, 3) float64 unit normals (z >= 0); NaN outside the base disc.
    """
    rb, rs = float(base_radius_mm), float(sphere_radius_mm)
    if not (0 < rb <= rs and np.isfinite(rs)):
        raise InputError("a cap needs 0 < base_radius_mm <= sphere_radius_mm", value=[rb, rs])
    xy = np.asarray(xy_mm, np.float64).reshape(-1, 2)
    d = xy - np.asarray(center_mm, np.float64).reshape(1, 2)
    r2 = (d**2).sum(axis=1)
    inside = r2 <= rb * rb
    z = np.sqrt(np.maximum(rs * rs - r2, 0.0))
    n = np.stack([d[:, 0], d[:, 1], z], axis=1) / rs
    n[~inside] = np.nan
    return n


def cap_grid(
    center_mm: ArrayLike, base_radius_mm: float, step_mm: float, *, inset: float = CAP_INSET
) -> NDArray[np.float64]:
    """Chart-frame points of a square grid of spacing ``step_mm`` inside the cap's base disc.

    The grid is centred on the cap and keeps the points within ``inset * r_b`` of the centre.
    Returns ``(N, 2)`` float64 mm.
    """
    step = float(step_mm)
    if not (step > 0 and np.isfinite(step)):
        raise InputError("the cap sampling step must be positive", field="step_mm", value=step_mm)
    r = float(base_radius_mm) * float(inset)
    k = int(np.floor(r / step))
    g = np.arange(-k, k + 1) * step
    gx, gy = np.meshgrid(g, g)
    keep = gx**2 + gy**2 <= r * r
    c = np.asarray(center_mm, np.float64)
    return np.stack([gx[keep] + c[0], gy[keep] + c[1]], axis=1)


def max_tilt_deg(base_radius_mm: float, sphere_radius_mm: float) -> float:
    """The largest tilt of a cap's normals from the chart normal, degrees: asin(r_b / R)."""
    return float(np.degrees(np.arcsin(float(base_radius_mm) / float(sphere_radius_mm))))
