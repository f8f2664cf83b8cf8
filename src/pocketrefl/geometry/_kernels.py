"""Numba kernels of the geometry stage: the line-light model at plane points.

Only contiguous float / int arrays and scalars go in (house style). Every receiver lies in the
plane Z = 0 with normal +Z (world frame = the local shading frame, conventions.md); the tube of
frame ``t`` is the segment ``ends[t, 0] -> ends[t, 1]`` (mm). The line integrals are the
simulator's own (:func:`pocketrefl._shared.line_light.line_irradiance` and
:func:`~pocketrefl._shared.line_light.line_specular`), so a model rendered here matches a
simulated capture exactly; the kernels here only loop over points (``prange``), frames and
references.
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.line_light import line_irradiance, line_specular
from pocketrefl._shared.numba import njit, pjit, prange


@njit
def _view_dir(eye, x, y):
    """Unit vector from the plane point ``(x, y, 0)`` to ``eye``."""
    wx = eye[0] - x
    wy = eye[1] - y
    wz = eye[2]
    nrm = math.sqrt(wx * wx + wy * wy + wz * wz)
    return wx / nrm, wy / nrm, wz / nrm


@njit
def _tube(ends, t, a):
    """Unit axis of frame ``t``'s tube into ``a[0:3]``; returns its length."""
    d0 = ends[t, 1, 0] - ends[t, 0, 0]
    d1 = ends[t, 1, 1] - ends[t, 0, 1]
    d2 = ends[t, 1, 2] - ends[t, 0, 2]
    length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    a[0] = d0 / length
    a[1] = d1 / length
    a[2] = d2 / length
    return length


@pjit
def render_all(pts, eye, P, width, ends, glx, glw, tol, irradiance_only, E, S):
    """``E[n, t]`` irradiance at ``pts[n]`` and ``S[n, j, t, 0:3]`` specular radiance of every
    reference ``j`` (rows of ``P``, lobe widths ``width``) towards ``eye``, for I0 = 1.
    ``S`` is not touched when ``irradiance_only``."""
    for n in prange(pts.shape[0]):
        a = np.empty(3)
        f = np.empty(3)
        x = pts[n, 0]
        y = pts[n, 1]
        wx, wy, wz = _view_dir(eye, x, y)
        for t in range(ends.shape[0]):
            length = _tube(ends, t, a)
            p0 = ends[t, 0]
            E[n, t] = line_irradiance(x, y, 0.0, 0.0, 0.0, 1.0, p0, a, length, 1.0)
            if irradiance_only:
                continue
            for j in range(P.shape[0]):
                line_specular(
                    P[j], x, y, wx, wy, wz, width[j], p0, a, length, 1.0, glx, glw, tol, f
                )
                S[n, j, t, 0] = f[0]
                S[n, j, t, 1] = f[1]
                S[n, j, t, 2] = f[2]


@pjit
def render_own(pts, jid, eye, P, width, ends, glx, glw, tol, E, S):
    """``E[n, t]`` irradiance and ``S[n, t, 0:3]`` specular radiance of the one reference
    ``jid[n]`` (a row of ``P``; -1: none, S = 0) at ``pts[n]`` towards ``eye``, for I0 = 1."""
    for n in prange(pts.shape[0]):
        a = np.empty(3)
        f = np.empty(3)
        x = pts[n, 0]
        y = pts[n, 1]
        wx, wy, wz = _view_dir(eye, x, y)
        j = jid[n]
        for t in range(ends.shape[0]):
            length = _tube(ends, t, a)
            p0 = ends[t, 0]
            E[n, t] = line_irradiance(x, y, 0.0, 0.0, 0.0, 1.0, p0, a, length, 1.0)
            if j >= 0:
                line_specular(
                    P[j], x, y, wx, wy, wz, width[j], p0, a, length, 1.0, glx, glw, tol, f
                )
                S[n, t, 0] = f[0]
                S[n, t, 1] = f[1]
                S[n, t, 2] = f[2]
            else:
                S[n, t, 0] = 0.0
                S[n, t, 1] = 0.0
                S[n, t, 2] = 0.0
