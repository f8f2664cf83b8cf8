"""Numba kernel of the spherical-cap references (method.md §7) in the capture simulator.

A cap pixel is shaded like a normal-mapped texel of an SVBRDF target: the plane point of the
pixel with the cap's normal above it (:mod:`pocketrefl.normals.geometry`), the Lambertian part in
closed form (:func:`._kernels.line_irradiance_shading`), the specular part on the quadrature of
:func:`._kernels.line_lobe`. Only contiguous arrays and scalars go in (house style).
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.numba import pjit, prange
from pocketrefl.svbrdf._kernels import _to_frame

from ._kernels import line_irradiance_shading, line_lobe


@pjit
def render_cap_pixels(
    out,
    idx,
    cap,
    pts,
    wo,
    nrm,
    P,
    width,
    has_spec,
    frac,
    amb,
    p0,
    a,
    length,
    i0,
    glx,
    glw,
    tol,
    light_on,
):
    """Radiance of the cap pixels ``idx`` (rows of ``out``, ``pts``, ``wo``) for one frame.

    Row ``j`` belongs to pixel ``idx[j]``: ``cap[j]`` its cap (row of ``P`` (C, 24) packed BRDFs,
    ``width`` (C,) lobe widths, ``has_spec`` (C,) bool, ``frac`` (C, 3) channel fractions of the
    specular part), ``nrm[j]`` its unit normal, ``amb[j]`` its ambient radiance (3,). Each pixel
    gets ``amb + albedo / pi E(n) + frac ⊙ ∫ Σ_c rho_s,c (n.wi) dI``; only ``amb`` where
    ``n.wo <= 0``.
    """
    inv_pi = 1.0 / math.pi
    for j in prange(idx.shape[0]):
        k = idx[j]
        c = cap[j]
        r0 = amb[j, 0]
        r1 = amb[j, 1]
        r2 = amb[j, 2]
        nx = nrm[j, 0]
        ny = nrm[j, 1]
        nz = nrm[j, 2]
        wox = wo[k, 0]
        woy = wo[k, 1]
        woz = wo[k, 2]
        if light_on and nx * wox + ny * woy + nz * woz > 0.0:
            x = pts[k, 0]
            y = pts[k, 1]
            e = line_irradiance_shading(x, y, nx, ny, nz, p0, a, length, i0) * inv_pi
            r0 += P[c, 1] * e
            r1 += P[c, 2] * e
            r2 += P[c, 3] * e
            if has_spec[c]:
                lo = np.empty(3)
                _to_frame(nx, ny, nz, wox, woy, woz, lo)
                acc = line_lobe(
                    P[c],
                    x,
                    y,
                    nx,
                    ny,
                    nz,
                    wox,
                    woy,
                    woz,
                    lo,
                    width[c],
                    p0,
                    a,
                    length,
                    i0,
                    glx,
                    glw,
                    tol,
                    1.0,
                )
                r0 += frac[c, 0] * acc
                r1 += frac[c, 1] * acc
                r2 += frac[c, 2] * acc
        out[k, 0] = r0
        out[k, 1] = r1
        out[k, 2] = r2
