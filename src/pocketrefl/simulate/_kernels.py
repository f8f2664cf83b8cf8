"""Numba kernels of the capture simulator: line-light integration, per-frame radiance, sensor.

Only contiguous float / int arrays and scalars go in (house style). World frame = local shading
frame of every surface (all surfaces lie in the plane Z = 0, axes aligned with the world,
normal +Z), lengths in mm.

The line light's kernels (:func:`line_irradiance`, :func:`line_specular`) live in
:mod:`pocketrefl._shared.line_light` (the light path's estimate uses the same model).

The linear light is a segment ``q(l) = p0 + l a``, ``l`` in ``[0, length]``, ``a`` a unit vector,
emitting ``dI = I0 sin(psi) dl`` (a thin diffuse tube; ``psi`` is the angle between ``a`` and the
emission direction). For a receiver at ``x`` write ``d0 = p0 - x``, ``l* = -d0.a`` (foot of the
perpendicular), ``w = d0 + l* a`` (``|w| = h``), ``s = l - l*``; then ``v(s) = w + s a``,
``r^2 = h^2 + s^2``, ``sin(psi) = h / r``.
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.line_light import (  # noqa: F401 - re-exported for the simulator
    _clip_horizon,
    _frame,
    _mirror_point,
    _primitive,
    _side_rule,
    line_irradiance,
    line_specular,
)
from pocketrefl._shared.numba import njit, pjit, prange
from pocketrefl.brdf._kernels import PART_SPECULAR, eval_packed
from pocketrefl.svbrdf._kernels import _to_frame


@pjit
def render_pixels(
    out, idx, pts, wo, mat, P, width, has_spec, amb, p0, a, length, i0, glx, glw, tol, light_on
):
    """Radiance of the pixels ``idx`` (rows of ``out``, ``pts``, ``wo``, ``mat``) for one frame.

    ``out[k] = amb[mat[k]] + diffuse[mat[k]] / pi * E(k) + specular integral`` (the last only
    where ``has_spec[mat[k]]``). ``out``: (N, 3) float32; ``pts``: (N, 2) plane points (mm);
    ``wo``: (N, 3) unit vectors towards the camera; ``P``: (M, 24) packed BRDFs; ``width``: (M,)
    lobe widths (roughness); ``amb``: (M, 3) ambient radiance.
    """
    inv_pi = 1.0 / math.pi
    for j in prange(idx.shape[0]):
        k = idx[j]
        m = mat[k]
        r0 = amb[m, 0]
        r1 = amb[m, 1]
        r2 = amb[m, 2]
        if light_on:
            x = pts[k, 0]
            y = pts[k, 1]
            e = line_irradiance(x, y, 0.0, 0.0, 0.0, 1.0, p0, a, length, i0) * inv_pi
            r0 += P[m, 1] * e
            r1 += P[m, 2] * e
            r2 += P[m, 3] * e
            if has_spec[m]:
                f = np.empty(3)
                line_specular(
                    P[m],
                    x,
                    y,
                    wo[k, 0],
                    wo[k, 1],
                    wo[k, 2],
                    width[m],
                    p0,
                    a,
                    length,
                    i0,
                    glx,
                    glw,
                    tol,
                    f,
                )
                r0 += f[0]
                r1 += f[1]
                r2 += f[2]
        out[k, 0] = r0
        out[k, 1] = r1
        out[k, 2] = r2


@pjit
def sensor_encode(rad, gain, full_well, read_noise, thresholds, lut, noise, out):
    """Linear radiance -> noisy, response-encoded, quantized, clipped codes.

    ``rad``: (N, 3) float32 scene-linear radiance; ``gain``: (3,) exposure × white-balance gain
    (1.0 of the result = full scale); ``full_well``: electrons at full scale; ``read_noise``:
    electrons (sd); ``thresholds``: (C,) increasing linear values where the code steps up
    (code = number of thresholds <= value, so C = max code); ``lut``: (B + 1,) int64, the code
    at the lower edge of each of B equal bins of [0, 1] (a starting guess, corrected upwards
    against ``thresholds``, so the result is exact); ``noise``: (N, 3) float32 standard normal
    deviates; ``out``: (N, 3) uint8/uint16 codes.
    """
    n = rad.shape[0]
    nt = thresholds.shape[0]
    nb = lut.shape[0] - 1
    rn2 = read_noise * read_noise
    for k in prange(n):
        for c in range(3):
            e = rad[k, c] * gain[c] * full_well
            if e < 0.0:
                e = 0.0
            e += math.sqrt(e + rn2) * noise[k, c]
            v = e / full_well
            if v <= 0.0:
                code = 0
            elif v >= 1.0:
                code = lut[nb]
            else:
                code = lut[int(v * nb)]
            while code < nt and thresholds[code] <= v:
                code += 1
            out[k, c] = code


@njit
def line_irradiance_shading(x, y, nx, ny, nz, p0, a, length, i0):
    """Irradiance at ``(x, y, 0)`` for a shading normal ``n``: ``I0 ∫ sin(psi) (n.wi) / r^2 dl``
    over the part of the segment above both the shading horizon (n.wi > 0) and the geometric
    one (wi_z > 0), in closed form (as :func:`line_irradiance`)."""
    wx, wy, wz, h, s1, s2 = _frame(x, y, 0.0, p0, a, length)
    if h <= 0.0:
        return 0.0
    s1, s2 = _clip_horizon(wz, a[2], s1, s2)
    c0 = nx * wx + ny * wy + nz * wz
    c1 = nx * a[0] + ny * a[1] + nz * a[2]
    s1, s2 = _clip_horizon(c0, c1, s1, s2)
    if s2 <= s1:
        return 0.0
    return i0 * h * (_primitive(s2, h, c0, c1) - _primitive(s1, h, c0, c1))


@njit
def line_lobe(
    p, x, y, nx, ny, nz, wox, woy, woz, lo, width, p0, a, length, i0, glx, glw, tol, scale
):
    """``∫ Σ_c rho_s,c(T wi, T wo) (n.wi) I0 sin(psi) / r^2 dl`` for a receiver at ``(x, y, 0)``
    with shading normal ``n`` (unit, world frame = the target's local frame).

    ``T`` takes world vectors into the texel's frame (:func:`pocketrefl.svbrdf._kernels._to_frame`);
    ``lo`` = ``T wo`` (precomputed). The quadrature is that of :func:`line_specular` with the
    mirror point of ``wo`` about ``n``; the range is clipped to the light above both horizons.
    ``scale`` converts the channel sum into the pixel's radiance (``w_j max_c s_c / norm_j``)
    for the skip test against ``tol``. Returns the channel-summed integral (scalar).
    """
    wx, wy, wz, h, s1, s2 = _frame(x, y, 0.0, p0, a, length)
    if h <= 0.0:
        return 0.0
    s1, s2 = _clip_horizon(wz, a[2], s1, s2)
    s1, s2 = _clip_horizon(nx * wx + ny * wy + nz * wz, nx * a[0] + ny * a[1] + nz * a[2], s1, s2)
    if s2 <= s1:
        return 0.0
    sm, rm2, ws = _mirror_point(wx, wy, wz, h, a, nx, ny, nz, wox, woy, woz, s1, s2, width)
    f = np.empty(3)
    li = np.empty(3)
    if tol > 0.0:
        r = math.sqrt(rm2)
        vx = (wx + sm * a[0]) / r
        vy = (wy + sm * a[1]) / r
        vz = (wz + sm * a[2]) / r
        _to_frame(nx, ny, nz, vx, vy, vz, li)
        g = 0.0
        if li[2] > 0.0:
            eval_packed(p, li[0], li[1], li[2], lo[0], lo[1], lo[2], PART_SPECULAR, f)
            g = (f[0] + f[1] + f[2]) * scale * li[2] * i0 * h / (r * rm2)
        if g * (s2 - s1) < tol:
            return 0.0
    nmax = glx.shape[0] - 1
    acc = 0.0
    for side in range(2):
        n, umax, sgn = _side_rule(side, sm, s1, s2, ws, nmax)
        for k in range(n):
            u = umax * glx[n, k]
            s = sm + sgn * ws * math.sinh(u)
            jac = umax * glw[n, k] * ws * math.cosh(u)
            r2 = h * h + s * s
            r = math.sqrt(r2)
            vx = (wx + s * a[0]) / r
            vy = (wy + s * a[1]) / r
            vz = (wz + s * a[2]) / r
            if vz <= 0.0:
                continue
            _to_frame(nx, ny, nz, vx, vy, vz, li)
            if li[2] <= 0.0:
                continue
            eval_packed(p, li[0], li[1], li[2], lo[0], lo[1], lo[2], PART_SPECULAR, f)
            acc += (f[0] + f[1] + f[2]) * jac * li[2] * i0 * h / (r * r2)
    return acc


@pjit
def render_svbrdf_pixels(
    out,
    idx,
    pts,
    wo,
    dif,
    spe,
    lidx,
    lw,
    nrm,
    amb,
    P,
    inv_norm,
    width,
    p0,
    a,
    length,
    i0,
    glx,
    glw,
    tol,
    light_on,
):
    """Radiance of SVBRDF-target pixels ``idx`` (rows of ``out``, ``pts``, ``wo``) for one frame.

    Row ``j`` of the per-pixel texel data belongs to pixel ``idx[j]``: ``dif``, ``spe`` (N, 3)
    d and s; ``lidx`` (N, k) int64 lobe indices into ``P`` (J, 24) and ``lw`` (N, k) weights;
    ``nrm`` (N, 3) unit shading normals; ``amb`` (N, 3) ambient radiance. Each pixel gets
    ``amb + d / pi E(n) + s ⊙ Σ_j w_j inv_norm_j ∫ Σ_c rho_s,j,c (n.wi) dI`` (each lobe
    integrated on its own nodes, :func:`line_lobe`); nothing but ``amb`` where ``n.wo <= 0``.
    """
    inv_pi = 1.0 / math.pi
    nk = lidx.shape[1]
    for j in prange(idx.shape[0]):
        k = idx[j]
        r0 = amb[j, 0]
        r1 = amb[j, 1]
        r2 = amb[j, 2]
        nx = nrm[j, 0]
        ny = nrm[j, 1]
        nz = nrm[j, 2]
        wox = wo[k, 0]
        woy = wo[k, 1]
        woz = wo[k, 2]
        if light_on and nx * wox + ny * woy + nz * woz > 0.0 and woz > 0.0:
            x = pts[k, 0]
            y = pts[k, 1]
            e = line_irradiance_shading(x, y, nx, ny, nz, p0, a, length, i0) * inv_pi
            r0 += dif[j, 0] * e
            r1 += dif[j, 1] * e
            r2 += dif[j, 2] * e
            smax = max(spe[j, 0], spe[j, 1], spe[j, 2])
            if smax > 0.0:
                lo = np.empty(3)
                _to_frame(nx, ny, nz, wox, woy, woz, lo)
                acc = 0.0
                for q in range(nk):
                    w = lw[j, q]
                    if w <= 0.0:
                        continue
                    t = lidx[j, q]
                    sc = w * inv_norm[t]
                    if sc <= 0.0:
                        continue
                    acc += sc * line_lobe(
                        P[t],
                        x,
                        y,
                        nx,
                        ny,
                        nz,
                        wox,
                        woy,
                        woz,
                        lo,
                        width[t],
                        p0,
                        a,
                        length,
                        i0,
                        glx,
                        glw,
                        tol,
                        sc * smax,
                    )
                r0 += spe[j, 0] * acc
                r1 += spe[j, 1] * acc
                r2 += spe[j, 2] * acc
        out[k, 0] = r0
        out[k, 1] = r1
        out[k, 2] = r2


@njit
def specular_albedo(p, wox, woy, woz, width, nu, nphi, out):
    """Directional albedo of the specular part at ``wo``: ``∫ rho_s(wi, wo) (n.wi) dwi``.

    Deterministic midpoint grid over GGX-distributed half vectors of roughness ``width``
    (``tan^2 theta_h = width^2 u / (1 - u)``), weights = 1 / pdf(wi)
    (``pdf(wi) = D(h) (n.h) / (4 wo.h)``). RGB into ``out[0:3]``.
    """
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    a2 = width * width
    f = np.empty(3)
    for iu in range(nu):
        u = (iu + 0.5) / nu
        t2 = a2 * u / (1.0 - u)
        ch = 1.0 / math.sqrt(1.0 + t2)
        sh = math.sqrt(max(0.0, 1.0 - ch * ch))
        c2 = ch * ch
        den = c2 * (a2 - 1.0) + 1.0
        d = a2 / (math.pi * den * den)
        for ip in range(nphi):
            phi = 2.0 * math.pi * (ip + 0.5) / nphi
            hx = sh * math.cos(phi)
            hy = sh * math.sin(phi)
            hz = ch
            oh = wox * hx + woy * hy + woz * hz
            if oh <= 0.0:
                continue
            ix = 2.0 * oh * hx - wox
            iy = 2.0 * oh * hy - woy
            iz = 2.0 * oh * hz - woz
            if iz <= 0.0:
                continue
            eval_packed(p, ix, iy, iz, wox, woy, woz, PART_SPECULAR, f)
            pdf = d * hz / (4.0 * oh)
            wgt = iz / (pdf * nu * nphi)
            out[0] += f[0] * wgt
            out[1] += f[1] * wgt
            out[2] += f[2] * wgt
