"""Evaluation kernel of a reconstructed SVBRDF (method.md Eq. 3)."""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange
from pocketrefl.brdf._kernels import PART_SPECULAR, eval_packed


@njit
def _to_frame(nx, ny, nz, vx, vy, vz, out):
    """Express v in the frame whose z is the unit normal n (rotation taking z to n, inverted)."""
    # rotation taking z = (0, 0, 1) to n about axis z × n; apply its inverse to v
    if nz > 1.0 - 1e-12:
        out[0] = vx
        out[1] = vy
        out[2] = vz
        return
    if nz < -1.0 + 1e-12:
        out[0] = vx
        out[1] = -vy
        out[2] = -vz
        return
    # Rodrigues with axis k = (-ny, nx, 0)/s, angle θ: cos = nz, sin = s; inverse rotation: -θ
    s = math.sqrt(nx * nx + ny * ny)
    kx = -ny / s
    ky = nx / s
    c = nz
    sn = -s
    kdotv = kx * vx + ky * vy
    # k × v with k = (kx, ky, 0)
    cx = ky * vz
    cy = -kx * vz
    cz = kx * vy - ky * vx
    out[0] = vx * c + cx * sn + kx * kdotv * (1 - c)
    out[1] = vy * c + cy * sn + ky * kdotv * (1 - c)
    out[2] = vz * c + cz * sn


@njit
def bilinear_taps(u, v, nx_, ny_, xs, ys, ws):
    """The texels (edge-clamped) blended bilinearly at ``(u, v)`` and their weights.

    Fills ``xs``, ``ys``, ``ws`` (length 4) in (dy, dx) order with the taps of positive
    weight; returns how many.
    """
    fx = u * nx_ - 0.5
    fy = v * ny_ - 0.5
    x0 = int(math.floor(fx))
    y0 = int(math.floor(fy))
    ax = fx - x0
    ay = fy - y0
    n = 0
    for dy in range(2):
        for dx in range(2):
            w = (ax if dx else 1.0 - ax) * (ay if dy else 1.0 - ay)
            if w <= 0.0:
                continue
            xs[n] = min(max(x0 + dx, 0), nx_ - 1)
            ys[n] = min(max(y0 + dy, 0), ny_ - 1)
            ws[n] = w
            n += 1
    return n


@njit
def texel_directions(normal, has_normal, y, x, wi, wo, q, li, lo):
    """wi[q], wo[q] in texel (y, x)'s shading frame (its normal-map normal) -> li, lo."""
    if has_normal:
        nx, ny, nz = normal[y, x, 0], normal[y, x, 1], normal[y, x, 2]
        _to_frame(nx, ny, nz, wi[q, 0], wi[q, 1], wi[q, 2], li)
        _to_frame(nx, ny, nz, wo[q, 0], wo[q, 1], wo[q, 2], lo)
    else:
        for c in range(3):
            li[c] = wi[q, c]
            lo[c] = wo[q, c]


@pjit
def eval_svbrdf(
    diffuse, specular, lobe_index, lobe_weight, normal, has_normal, packed, lobe_norm, uv, wi, wo
):
    """Bilinearly blended per-texel BRDF: d/π + s ⊙ Σ_j w_j b_j(wi, wo) → (N, 3)."""
    ny_, nx_ = diffuse.shape[0], diffuse.shape[1]
    k = lobe_index.shape[2]
    n = uv.shape[0]
    res = np.zeros((n, 3))
    for q in prange(n):
        tmp = np.empty(3)
        li = np.empty(3)
        lo = np.empty(3)
        xs = np.empty(4, np.int64)
        ys = np.empty(4, np.int64)
        ws = np.empty(4)
        for t_ in range(bilinear_taps(uv[q, 0], uv[q, 1], nx_, ny_, xs, ys, ws)):
            x, y, w = xs[t_], ys[t_], ws[t_]
            texel_directions(normal, has_normal, y, x, wi, wo, q, li, lo)
            if li[2] <= 0.0 or lo[2] <= 0.0 or wi[q, 2] <= 0.0 or wo[q, 2] <= 0.0:
                continue
            lobe = 0.0
            for j in range(k):
                wj = lobe_weight[y, x, j]
                if wj <= 0.0:
                    continue
                t = lobe_index[y, x, j]
                eval_packed(packed[t], li[0], li[1], li[2], lo[0], lo[1], lo[2], PART_SPECULAR, tmp)
                lobe += wj * (tmp[0] + tmp[1] + tmp[2]) / lobe_norm[t]
            for c in range(3):
                res[q, c] += w * (diffuse[y, x, c] / math.pi + specular[y, x, c] * lobe)
    return res
