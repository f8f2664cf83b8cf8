"""Numba kernels of the renderer: shade camera-ray hits of a data-driven SVBRDF (method.md Eq. 3).

Every pixel that hits the surface arrives with its point ``P`` (world mm), its local frame
``F`` (rows Tx, Ty, N: world vectors of the texture's x_mm axis, y_mm axis and the geometric
normal), its texture coordinates ``uv`` and the unit direction ``wo`` towards the camera (world).

The texel data are blended bilinearly (as :func:`pocketrefl.svbrdf._kernels.eval_svbrdf`):
the BRDF is linear in d and in s_c w_j, so the blend of the four texels' BRDFs is one BRDF with
blended coefficients, ``d = Σ β_t d_t`` and, per chart lobe j, ``c_j = Σ_t β_t s_t w_tj / norm_j``
(RGB); :func:`gather` merges the four texels' lobe lists into one. With a normal map the
shading normal is the normalized blend of the four normals (texture filtering; without one the
result equals ``SVBRDF.eval`` exactly).
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange
from pocketrefl.brdf._kernels import PART_SPECULAR, eval_packed
from pocketrefl.simulate._kernels import line_irradiance_shading, line_lobe
from pocketrefl.svbrdf._kernels import _to_frame, bilinear_taps

INV_PI = 1.0 / math.pi


@njit
def from_frame(nx, ny, nz, vx, vy, vz, out):
    """Inverse of :func:`_to_frame`: rotate ``v`` by the rotation taking z to the unit ``n``.

    The rotation about axis k by θ is the inverse of the one about −k by θ, and the axis of
    ``(-nx, -ny, nz)`` is −k with the same angle.
    """
    _to_frame(-nx, -ny, nz, vx, vy, vz, out)


@njit
def gather(
    u,
    v,
    diffuse,
    specular,
    lobe_index,
    lobe_weight,
    norm_inv,
    normal,
    has_normal,
    jbuf,
    cbuf,
    dn,
    xs,
    ys,
    ws,
):
    """Blend the four texels around ``(u, v)``: writes d (``dn[0:3]``) and the unit shading
    normal in the local frame (``dn[3:6]``); lobe ids in ``jbuf`` and RGB coefficients
    ``c_j`` (with 1/norm_j folded in) in ``cbuf``. Returns the number of lobes. The taps are
    :func:`~pocketrefl.svbrdf._kernels.bilinear_taps`' (scratch ``xs``, ``ys``, ``ws`` of 4)."""
    ny_, nx_ = diffuse.shape[0], diffuse.shape[1]
    k = lobe_index.shape[2]
    for c in range(6):
        dn[c] = 0.0
    count = 0
    for t_ in range(bilinear_taps(u, v, nx_, ny_, xs, ys, ws)):
        x, y, beta = xs[t_], ys[t_], ws[t_]
        for c in range(3):
            dn[c] += beta * diffuse[y, x, c]
            dn[3 + c] += beta * normal[y, x, c] if has_normal else 0.0
        for q in range(k):
            w = lobe_weight[y, x, q]
            if w <= 0.0:
                continue
            t = lobe_index[y, x, q]
            slot = count
            for m in range(count):
                if jbuf[m] == t:
                    slot = m
                    break
            if slot == count:
                jbuf[count] = t
                for c in range(3):
                    cbuf[count, c] = 0.0
                count += 1
            for c in range(3):
                cbuf[slot, c] += beta * w * specular[y, x, c] * norm_inv[t]
    if has_normal:
        nn = math.sqrt(dn[3] * dn[3] + dn[4] * dn[4] + dn[5] * dn[5])
        if nn > 0.0:
            for c in range(3, 6):
                dn[c] /= nn
        else:
            dn[3] = 0.0
            dn[4] = 0.0
            dn[5] = 1.0
    else:
        dn[5] = 1.0
    return count


@njit
def lobe_sum(P, jbuf, cbuf, count, li, lo, tmp, out):
    """``out[c] = Σ_j c_j,c Σ_c' ρ_s,j,c'(li, lo)``: the specular part of Eq. 3 (shading frame)."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    for m in range(count):
        eval_packed(P[jbuf[m]], li[0], li[1], li[2], lo[0], lo[1], lo[2], PART_SPECULAR, tmp)
        b = tmp[0] + tmp[1] + tmp[2]
        for c in range(3):
            out[c] += cbuf[m, c] * b


@njit
def _local(F, q, x, y, z, out):
    """World vector (x, y, z) in pixel q's local frame (rows of ``F[q]``)."""
    for r in range(3):
        out[r] = F[q, r, 0] * x + F[q, r, 1] * y + F[q, r, 2] * z


@njit
def pixel_texels(q, uv, F, wo, tex_d, tex_s, lidx, lw, norm_inv, tex_n, has_normal):
    """Pixel q's blended texel data (:func:`gather`) and its view direction in the local frame:
    returns (lobe count, lobe ids, RGB coefficients, [d, shading normal], wo local)."""
    kmax = 4 * lidx.shape[2]
    jbuf = np.empty(kmax, np.int64)
    cbuf = np.empty((kmax, 3))
    dn = np.empty(6)
    wv = np.empty(3)
    xs = np.empty(4, np.int64)
    ys = np.empty(4, np.int64)
    ws = np.empty(4)
    count = gather(
        uv[q, 0],
        uv[q, 1],
        tex_d,
        tex_s,
        lidx,
        lw,
        norm_inv,
        tex_n,
        has_normal,
        jbuf,
        cbuf,
        dn,
        xs,
        ys,
        ws,
    )
    _local(F, q, wo[q, 0], wo[q, 1], wo[q, 2], wv)
    return count, jbuf, cbuf, dn, wv


@pjit
def shade_point(
    uv, pts, F, wo, tex_d, tex_s, lidx, lw, norm_inv, tex_n, has_normal, P, light, intensity
):
    """Radiance under an isotropic point light: ``ρ(wi, wo) (n_s·wi) I / r²`` → (M, 3)."""
    m = uv.shape[0]
    res = np.zeros((m, 3))
    for q in prange(m):
        wl = np.empty(3)
        li = np.empty(3)
        lo = np.empty(3)
        tmp = np.empty(3)
        spec = np.empty(3)
        count, jbuf, cbuf, dn, wv = pixel_texels(
            q, uv, F, wo, tex_d, tex_s, lidx, lw, norm_inv, tex_n, has_normal
        )
        dx = light[0] - pts[q, 0]
        dy = light[1] - pts[q, 1]
        dz = light[2] - pts[q, 2]
        r2 = dx * dx + dy * dy + dz * dz
        r = math.sqrt(r2)
        _local(F, q, dx / r, dy / r, dz / r, wl)
        if wl[2] <= 0.0 or wv[2] <= 0.0:
            continue
        _to_frame(dn[3], dn[4], dn[5], wl[0], wl[1], wl[2], li)
        _to_frame(dn[3], dn[4], dn[5], wv[0], wv[1], wv[2], lo)
        if li[2] <= 0.0 or lo[2] <= 0.0:
            continue
        lobe_sum(P, jbuf, cbuf, count, li, lo, tmp, spec)
        g = li[2] * intensity / r2
        for c in range(3):
            res[q, c] = (dn[c] * INV_PI + spec[c]) * g
    return res


@pjit
def shade_line(
    uv,
    pts,
    F,
    wo,
    tex_d,
    tex_s,
    lidx,
    lw,
    norm_inv,
    tex_n,
    has_normal,
    P,
    width,
    p0,
    axis,
    length,
    i0,
    glx,
    glw,
):
    """Radiance under the sin-ψ tube ``p0 + l axis``, l in [0, length] (simulate/light.py):
    the diffuse part in closed form, each lobe by the mirror-point Gauss–Legendre quadrature
    (``pocketrefl.simulate._kernels.line_lobe``), in each pixel's local frame → (M, 3)."""
    m = uv.shape[0]
    res = np.zeros((m, 3))
    for q in prange(m):
        lo = np.empty(3)
        p0l = np.empty(3)
        al = np.empty(3)
        count, jbuf, cbuf, dn, wv = pixel_texels(
            q, uv, F, wo, tex_d, tex_s, lidx, lw, norm_inv, tex_n, has_normal
        )
        nx, ny, nz = dn[3], dn[4], dn[5]
        if wv[2] <= 0.0 or nx * wv[0] + ny * wv[1] + nz * wv[2] <= 0.0:
            continue
        _local(F, q, p0[0] - pts[q, 0], p0[1] - pts[q, 1], p0[2] - pts[q, 2], p0l)
        _local(F, q, axis[0], axis[1], axis[2], al)
        e = line_irradiance_shading(0.0, 0.0, nx, ny, nz, p0l, al, length, i0) * INV_PI
        _to_frame(nx, ny, nz, wv[0], wv[1], wv[2], lo)
        for c in range(3):
            res[q, c] = dn[c] * e
        for j in range(count):
            t = jbuf[j]
            b = line_lobe(
                P[t],
                0.0,
                0.0,
                nx,
                ny,
                nz,
                wv[0],
                wv[1],
                wv[2],
                lo,
                width[t],
                p0l,
                al,
                length,
                i0,
                glx,
                glw,
                0.0,
                1.0,
            )
            for c in range(3):
                res[q, c] += cbuf[j, c] * b
    return res


@njit
def env_lookup(levels, sizes, level, x, y, z, out):
    """Radiance of the equirectangular environment towards unit (x, y, z) (world, Z up):
    u = atan2(y, x) / 2π (mod 1), v = acos(z) / π, bilinear within a mip level (wrapping in u),
    linear between the two levels around ``level``."""
    nlev = sizes.shape[0]
    level = min(max(level, 0.0), nlev - 1.0)
    l0 = int(math.floor(level))
    l1 = min(l0 + 1, nlev - 1)
    t = level - l0
    u = math.atan2(y, x) / (2.0 * math.pi)
    u -= math.floor(u)
    v = math.acos(min(max(z, -1.0), 1.0)) / math.pi
    for c in range(3):
        out[c] = 0.0
    for li_, wl in ((l0, 1.0 - t), (l1, t)):
        if wl <= 0.0:
            continue
        h = sizes[li_, 0]
        w = sizes[li_, 1]
        fx = u * w - 0.5
        fy = min(max(v * h - 0.5, 0.0), h - 1.0)
        x0 = int(math.floor(fx))
        y0 = int(math.floor(fy))
        ax = fx - x0
        ay = fy - y0
        y1 = min(y0 + 1, h - 1)
        xa = x0 % w
        xb = (x0 + 1) % w
        for c in range(3):
            top = (1.0 - ax) * levels[li_, y0, xa, c] + ax * levels[li_, y0, xb, c]
            bot = (1.0 - ax) * levels[li_, y1, xa, c] + ax * levels[li_, y1, xb, c]
            out[c] += wl * ((1.0 - ay) * top + ay * bot)


@njit
def sh_irradiance(sh, x, y, z, out):
    """Irradiance E(n) from 9 SH coefficients of the radiance (Ramamoorthi & Hanrahan 2001):
    ``E = Σ A_l L_lm Y_lm(n)``, A_0 = π, A_1 = 2π/3, A_2 = π/4 (real SH, ``lights.SH_C``)."""
    c0 = 0.5 / math.sqrt(math.pi)
    c1 = math.sqrt(3.0 / (4.0 * math.pi))
    c2 = math.sqrt(15.0 / (4.0 * math.pi))
    c20 = math.sqrt(5.0 / (16.0 * math.pi))
    c22 = math.sqrt(15.0 / (16.0 * math.pi))
    a1 = 2.0 * math.pi / 3.0
    a2 = math.pi / 4.0
    for c in range(3):
        out[c] = (
            math.pi * c0 * sh[0, c]
            + a1 * c1 * (sh[1, c] * y + sh[2, c] * z + sh[3, c] * x)
            + a2 * c2 * (sh[4, c] * x * y + sh[5, c] * y * z + sh[7, c] * x * z)
            + a2 * c20 * sh[6, c] * (3.0 * z * z - 1.0)
            + a2 * c22 * sh[8, c] * (x * x - y * y)
        )


@njit
def _hash01(q, s):
    """A deterministic pseudo-random number in [0, 1) for pixel q, stream s (integer hash)."""
    h = (q * 747796405 + s * 2891336453 + 12345) & 0xFFFFFFFF
    h = ((h >> ((h >> 28) + 4)) ^ h) * 277803737 & 0xFFFFFFFF
    h = (h >> 22) ^ h
    return h / 4294967296.0


@njit
def _radical_inverse(i):
    """Van der Corput radical inverse of i in base 2 (the Hammersley set's second coordinate)."""
    r = 0.0
    f = 0.5
    while i > 0:
        if i & 1:
            r += f
        i >>= 1
        f *= 0.5
    return r


@pjit
def shade_env(
    uv,
    pts,
    F,
    wo,
    tex_d,
    tex_s,
    lidx,
    lw,
    norm_inv,
    tex_n,
    has_normal,
    P,
    alpha,
    sh,
    levels,
    sizes,
    n_samples,
):
    """Radiance under an environment map → (M, 3).

    Diffuse: ``d/π E(n_s)`` with the SH irradiance. Specular: ``n_samples`` directions from
    GGX half-vector sampling about the shading normal (roughness: the lobes' coefficient-weighted
    mean of their packed roughness, clamped to [0.02, 1]), a Hammersley set rotated per pixel
    (Cranley–Patterson), each sample's radiance read from the mip level that matches its solid
    angle ``1 / (N pdf)`` (filtered importance sampling, Křivánek & Colbert 2008).
    """
    m = uv.shape[0]
    res = np.zeros((m, 3))
    omega_texel = 4.0 * math.pi / (sizes[0, 0] * sizes[0, 1])
    for q in prange(m):
        lo = np.empty(3)
        li = np.empty(3)
        wg = np.empty(3)
        tmp = np.empty(3)
        spec = np.empty(3)
        rad = np.empty(3)
        count, jbuf, cbuf, dn, wv = pixel_texels(
            q, uv, F, wo, tex_d, tex_s, lidx, lw, norm_inv, tex_n, has_normal
        )
        nx, ny, nz = dn[3], dn[4], dn[5]
        if wv[2] <= 0.0 or nx * wv[0] + ny * wv[1] + nz * wv[2] <= 0.0:
            continue
        # shading normal in the world: local (x, y, z) → x Tx + y Ty + z N
        wnx = nx * F[q, 0, 0] + ny * F[q, 1, 0] + nz * F[q, 2, 0]
        wny = nx * F[q, 0, 1] + ny * F[q, 1, 1] + nz * F[q, 2, 1]
        wnz = nx * F[q, 0, 2] + ny * F[q, 1, 2] + nz * F[q, 2, 2]
        sh_irradiance(sh, wnx, wny, wnz, rad)
        for c in range(3):
            res[q, c] = dn[c] * INV_PI * rad[c]
        if count == 0:
            continue
        _to_frame(nx, ny, nz, wv[0], wv[1], wv[2], lo)
        wsum = 0.0
        asum = 0.0
        for j in range(count):
            cj = abs(cbuf[j, 0]) + abs(cbuf[j, 1]) + abs(cbuf[j, 2])
            wsum += cj
            asum += cj * alpha[jbuf[j]]
        a = min(max(asum / wsum if wsum > 0.0 else 0.3, 0.02), 1.0)
        a2 = a * a
        r1 = _hash01(q, 1)
        r2 = _hash01(q, 2)
        for s in range(n_samples):
            x1 = (s + 0.5) / n_samples + r1
            x1 -= math.floor(x1)
            x2 = _radical_inverse(s) + r2
            x2 -= math.floor(x2)
            cos_h = math.sqrt((1.0 - x1) / (1.0 + (a2 - 1.0) * x1))
            sin_h = math.sqrt(max(0.0, 1.0 - cos_h * cos_h))
            ph = 2.0 * math.pi * x2
            hx = sin_h * math.cos(ph)
            hy = sin_h * math.sin(ph)
            hz = cos_h
            oh = lo[0] * hx + lo[1] * hy + lo[2] * hz
            if oh <= 0.0:
                continue
            li[0] = 2.0 * oh * hx - lo[0]
            li[1] = 2.0 * oh * hy - lo[1]
            li[2] = 2.0 * oh * hz - lo[2]
            if li[2] <= 0.0:
                continue
            from_frame(nx, ny, nz, li[0], li[1], li[2], wg)
            if wg[2] <= 0.0:
                continue
            dd = cos_h * cos_h * (a2 - 1.0) + 1.0
            pdf = a2 / (math.pi * dd * dd) * cos_h / (4.0 * oh)
            lobe_sum(P, jbuf, cbuf, count, li, lo, tmp, spec)
            wx = wg[0] * F[q, 0, 0] + wg[1] * F[q, 1, 0] + wg[2] * F[q, 2, 0]
            wy = wg[0] * F[q, 0, 1] + wg[1] * F[q, 1, 1] + wg[2] * F[q, 2, 1]
            wz = wg[0] * F[q, 0, 2] + wg[1] * F[q, 1, 2] + wg[2] * F[q, 2, 2]
            level = 0.5 * math.log2(max(1.0 / (n_samples * pdf * omega_texel), 1e-12)) + 1.0
            env_lookup(levels, sizes, level, wx, wy, wz, rad)
            g = li[2] / (pdf * n_samples)
            for c in range(3):
                res[q, c] += spec[c] * rad[c] * g
    return res


@pjit
def env_background(levels, sizes, dirs):
    """Environment radiance seen along unit world directions ``dirs`` (M, 3), mip level 0."""
    m = dirs.shape[0]
    res = np.zeros((m, 3))
    for q in prange(m):
        out = np.empty(3)
        env_lookup(levels, sizes, 0.0, dirs[q, 0], dirs[q, 1], dirs[q, 2], out)
        for c in range(3):
            res[q, c] = out[c]
    return res
