"""The line-light model at plane points: irradiance and reference radiance for a light path."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError, ShapeError
from .._shared.line_light import gauss_legendre01
from . import _kernels

__all__ = ["render_points", "QUADRATURE_NODES", "SKIP_TOL", "MIN_WIDTH"]

QUADRATURE_NODES = 16
"""Largest Gauss–Legendre rule per side of the highlight (the simulator's default)."""
SKIP_TOL = 1e-7 / 2500.0
"""Skip threshold of the specular quadrature for I0 = 1: the simulator's ``skip_tol`` relative
to its default intensity (``LinearLight.skip_tol / DEFAULT_INTENSITY``)."""
MIN_WIDTH = 1e-3
"""Smallest angular lobe width used to place the quadrature nodes (packed roughness, index 7)."""


@lru_cache(maxsize=2)
def _rule(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return gauss_legendre01(n)


def _as_points(points: ArrayLike) -> NDArray[np.float64]:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ShapeError("points", "(n, 2)", pts.shape)
    if not np.isfinite(pts).all():
        raise InputError("points hold NaN or infinity", field="points")
    return pts


def _as_eye(eye: ArrayLike) -> NDArray[np.float64]:
    e = np.ascontiguousarray(eye, dtype=np.float64).reshape(-1)
    if e.shape != (3,):
        raise ShapeError("eye", "(3,)", np.shape(eye))
    if not (np.isfinite(e).all() and e[2] > 0):
        raise InputError(
            "the eye must be finite and above the plane Z = 0",
            field="eye",
            value=e.tolist(),
            hint="Pass Camera.eye (world mm)",
        )
    return e


def _as_ends(ends: ArrayLike) -> NDArray[np.float64]:
    e = np.ascontiguousarray(ends, dtype=np.float64)
    if e.ndim != 3 or e.shape[1:] != (2, 3):
        raise ShapeError("ends", "(T, 2, 3)", e.shape)
    if not np.isfinite(e).all():
        raise InputError("ends hold NaN or infinity", field="ends")
    if np.any(np.linalg.norm(e[:, 1] - e[:, 0], axis=1) <= 0):
        raise InputError("a tube of zero length", field="ends", hint="ends[t, 0] != ends[t, 1]")
    return e


def _as_params(brdf_params: ArrayLike) -> NDArray[np.float64]:
    p = np.ascontiguousarray(np.atleast_2d(np.asarray(brdf_params, dtype=np.float64)))
    if p.ndim != 2:
        raise ShapeError("brdf_params", "(J, PACK_SIZE)", p.shape)
    if not np.isfinite(p).all():
        raise InputError("brdf_params hold NaN or infinity", field="brdf_params")
    return p


def lobe_widths(params: NDArray[np.float64]) -> NDArray[np.float64]:
    """``max(params[:, 7], MIN_WIDTH)``: the quadrature's angular lobe width per reference."""
    if params.shape[0] == 0:
        return np.zeros(0)
    return np.ascontiguousarray(np.maximum(params[:, 7], MIN_WIDTH))


def render_points(
    points: ArrayLike,
    eye: ArrayLike,
    ends: ArrayLike,
    brdf_params: ArrayLike,
    *,
    irradiance_only: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The line-light model at points of the plane Z = 0 (normal +Z), for I0 = 1.

    ``E(x, t) = ∫ sin ψ cos θ / r² dl`` (the tube's irradiance, method.md §1) and
    ``S_j(x, t) = ∫ ρ_s,j(wi, wo) cos θ sin ψ / r² dl``, the radiance that the specular part of
    reference ``j`` sends towards the eye (the simulator's kernels and quadrature, so a model
    rendered here matches a simulated capture).

    Parameters
    ----------
    points
        ``(n, 2)`` world ``(X, Y)`` of the receivers, mm.
    eye
        ``(3,)`` world position of the camera centre, mm (:attr:`Camera.eye`).
    ends
        ``(T, 2, 3)`` tube endpoints per frame, world mm.
    brdf_params
        ``(J, PACK_SIZE)`` packed BRDFs (``brdf.pack()``) of the references; their specular
        parts are rendered (index 7, the roughness, also sets the quadrature's node spacing).
    irradiance_only
        Render ``E`` only; ``S`` is then an empty ``(n, 0, T, 3)`` array.

    Returns
    -------
    E : (n, T) float64
        Irradiance.
    S : (n, J, T, 3) float64
        Linear RGB specular radiance towards the eye. ``n * J * T * 3`` values: pass blocks of
        points for large maps.
    """
    pts = _as_points(points)
    e = _as_eye(eye)
    en = _as_ends(ends)
    P = _as_params(brdf_params)
    if irradiance_only:
        P = np.zeros((0, P.shape[1]))
    n, T, J = pts.shape[0], en.shape[0], P.shape[0]
    E = np.empty((n, T))
    S = np.empty((n, J, T, 3))
    glx, glw = _rule(QUADRATURE_NODES)
    _kernels.render_all(pts, e, P, lobe_widths(P), en, glx, glw, SKIP_TOL, irradiance_only, E, S)
    return E, S
