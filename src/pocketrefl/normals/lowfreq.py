"""Removal of the low-frequency normal error (method.md §7, step 5).

The light and the view are near the sample, so the caps (on the chart) and a target point see
them from slightly different directions: the recovered normals bend smoothly over the target.
A flat sample's true normals have no such component, so it is fitted and rotated away: a
tensor-product B-spline of degree 2 (uniform knots, ``spans`` × ``spans`` spans, least squares)
is fitted to the normal map's x and y components separately, ``n_b = (b_x, b_y,
sqrt(1 - b_x^2 - b_y^2))``, and every normal is rotated by the rotation that takes ``n_b`` to
``z = (0, 0, 1)`` (about ``n_b × z`` by ``arccos(n_b · z)``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError

__all__ = ["bspline_basis", "fit_bspline_surface", "rotate_to_z", "remove_low_frequency"]

DEGREE = 2
"""Degree of the B-spline ("second order" in the paper's words)."""


def bspline_basis(u: ArrayLike, spans: int, degree: int = DEGREE) -> NDArray[np.float64]:
    """Uniform B-spline basis on [0, 1]: ``(len(u), spans + degree)`` values (Cox–de Boor).

    Knots ``0 (×degree+1), 1/spans, ..., 1 (×degree+1)`` (clamped): the basis is a partition of
    unity and reproduces every polynomial of degree ``<= degree`` exactly.
    """
    u = np.clip(np.asarray(u, np.float64).ravel(), 0.0, 1.0)
    s = int(spans)
    if s < 1:
        raise InputError("a B-spline needs at least one span", field="spans", value=spans)
    inner = np.linspace(0.0, 1.0, s + 1)
    t = np.concatenate([np.zeros(degree), inner, np.ones(degree)])
    nb = len(t) - 1
    B = np.zeros((len(u), nb))
    for i in range(nb):  # degree 0, with the last span closed at u = 1
        last = t[i + 1] == 1.0 and t[i] < 1.0
        B[:, i] = (u >= t[i]) & ((u < t[i + 1]) | (last & (u == 1.0)))
    for k in range(1, degree + 1):
        Bk = np.zeros((len(u), nb - k))
        for i in range(nb - k):
            d1 = t[i + k] - t[i]
            d2 = t[i + k + 1] - t[i + 1]
            if d1 > 0:
                Bk[:, i] += (u - t[i]) / d1 * B[:, i]
            if d2 > 0:
                Bk[:, i] += (t[i + k + 1] - u) / d2 * B[:, i + 1]
        B = Bk
    return B


def fit_bspline_surface(
    values: ArrayLike, *, spans: int = 2, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Least-squares tensor-product B-spline (degree 2) fit of a map: the fit ``(R_y, R_x)``.

    Texel (r, c) sits at ``((c + 0.5) / R_x, (r + 0.5) / R_y)`` of the unit square; texels with
    zero weight or a non-finite value are left out of the fit.
    """
    v = np.asarray(values, np.float64)
    if v.ndim != 2:
        raise InputError("a map to fit must be 2-D", value=v.shape)
    ry, rx = v.shape
    w = np.ones_like(v) if weights is None else np.asarray(weights, np.float64)
    w = np.where(np.isfinite(v), w, 0.0)
    By = bspline_basis((np.arange(ry) + 0.5) / ry, spans)
    Bx = bspline_basis((np.arange(rx) + 0.5) / rx, spans)
    A = np.einsum("ri,cj->rcij", By, Bx).reshape(ry * rx, -1)
    sw = np.sqrt(w.ravel())
    ok = sw > 0
    if ok.sum() < A.shape[1]:
        raise InputError(
            "too few valid texels for the low-frequency fit",
            value=int(ok.sum()),
            hint=f"Need at least {A.shape[1]}",
        )
    coef, *_ = np.linalg.lstsq(
        A[ok] * sw[ok, None], np.nan_to_num(v).ravel()[ok] * sw[ok], rcond=None
    )
    return (A @ coef).reshape(ry, rx)


def rotate_to_z(n: ArrayLike, nb: ArrayLike) -> NDArray[np.float64]:
    """Rotate each vector ``n`` (..., 3) by the rotation taking ``nb`` (..., 3, unit) to z.

    Rodrigues about ``k = nb × z / |nb × z|`` by ``arccos(nb_z)``; the identity where ``nb``
    is ``z`` already.
    """
    n = np.asarray(n, np.float64)
    nb = np.asarray(nb, np.float64)
    kx, ky = nb[..., 1], -nb[..., 0]  # nb × z = (nb_y, -nb_x, 0)
    s = np.hypot(kx, ky)
    c = nb[..., 2]
    safe = s > 1e-12
    kx = np.where(safe, kx / np.where(safe, s, 1.0), 0.0)
    ky = np.where(safe, ky / np.where(safe, s, 1.0), 0.0)
    vx, vy, vz = n[..., 0], n[..., 1], n[..., 2]
    kdv = kx * vx + ky * vy
    cx, cy, cz = ky * vz, -kx * vz, kx * vy - ky * vx  # k × v
    out = np.stack(
        [
            vx * c + cx * s + kx * kdv * (1 - c),
            vy * c + cy * s + ky * kdv * (1 - c),
            vz * c + cz * s,
        ],
        axis=-1,
    )
    return np.where(safe[..., None], out, n)


def remove_low_frequency(
    normals: ArrayLike, *, spans: int = 2, weights: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Method.md §7 step 5: fit ``n_b`` to the map's x and y, rotate every normal by R(n_b → z).

    Parameters
    ----------
    normals
        ``(R_y, R_x, 3)`` unit normals (NaN where unknown: left out of the fit and kept NaN).
    spans
        B-spline spans along each axis (2: control points every half target).
    weights
        Optional ``(R_y, R_x)`` fit weights.

    Returns
    -------
    The corrected normals and the smooth field ``n_b``, both ``(R_y, R_x, 3)``.
    """
    n = np.asarray(normals, np.float64)
    if n.ndim != 3 or n.shape[2] != 3:
        raise InputError("normals must be (R_y, R_x, 3)", value=n.shape)
    bx = fit_bspline_surface(n[..., 0], spans=spans, weights=weights)
    by = fit_bspline_surface(n[..., 1], spans=spans, weights=weights)
    r2 = bx**2 + by**2
    scale = np.where(r2 > 0.99, np.sqrt(0.99 / np.maximum(r2, 1e-300)), 1.0)
    bx, by = bx * scale, by * scale
    nb = np.stack([bx, by, np.sqrt(1.0 - bx**2 - by**2)], axis=-1)
    return rotate_to_z(n, nb), nb
