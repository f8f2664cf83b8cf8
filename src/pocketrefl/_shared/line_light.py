"""The line light: closed-form irradiance and the quadrature of specular radiance.

Shared by the capture simulator (:mod:`pocketrefl.simulate`) and the estimate of the light's
path from a capture (:mod:`pocketrefl.geometry`), which must use the same model. Only
contiguous float arrays and scalars go in (house style). Receivers lie in the plane Z = 0
(normal +Z unless given), lengths in mm.

The linear light is a segment ``q(l) = p0 + l a``, ``l`` in ``[0, length]``, ``a`` a unit vector,
emitting ``dI = I0 sin(psi) dl`` (a thin diffuse tube; ``psi`` is the angle between ``a`` and the
emission direction). For a receiver at ``x`` write ``d0 = p0 - x``, ``l* = -d0.a`` (foot of the
perpendicular), ``w = d0 + l* a`` (``|w| = h``), ``s = l - l*``; then ``v(s) = w + s a``,
``r^2 = h^2 + s^2``, ``sin(psi) = h / r``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pocketrefl._shared.numba import njit
from pocketrefl.brdf._kernels import PART_SPECULAR, eval_packed

__all__ = ["line_irradiance", "line_specular", "gauss_legendre01"]


def gauss_legendre01(nmax: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss–Legendre tables on ``[0, 1]``: row ``n`` holds the ``n``-point rule in ``[:n]``.

    Returns nodes and weights, each of shape ``(nmax + 1, nmax)`` (row 0 empty, zero padded).
    """
    nmax = int(nmax)
    x = np.zeros((nmax + 1, nmax))
    w = np.zeros((nmax + 1, nmax))
    for n in range(1, nmax + 1):
        xn, wn = np.polynomial.legendre.leggauss(n)
        x[n, :n] = 0.5 * (xn + 1.0)
        w[n, :n] = 0.5 * wn
    return x, w


@njit
def _primitive(s, h, c0, c1):
    """Antiderivative of ``(c0 + c1 s) / (h^2 + s^2)^2`` in ``s``."""
    r2 = h * h + s * s
    return c0 * (s / (2.0 * h * h * r2) + math.atan(s / h) / (2.0 * h * h * h)) - c1 / (2.0 * r2)


@njit
def _frame(x, y, z, p0, a, length):
    """Perpendicular decomposition: returns (wx, wy, wz, h, s1, s2)."""
    dx = p0[0] - x
    dy = p0[1] - y
    dz = p0[2] - z
    lstar = -(dx * a[0] + dy * a[1] + dz * a[2])
    wx = dx + lstar * a[0]
    wy = dy + lstar * a[1]
    wz = dz + lstar * a[2]
    h = math.sqrt(wx * wx + wy * wy + wz * wz)
    return wx, wy, wz, h, -lstar, length - lstar


@njit
def _clip_horizon(c0, c1, s1, s2):
    """Clip ``[s1, s2]`` to where ``c0 + c1 s > 0`` (light above the receiver's horizon)."""
    if c1 == 0.0:
        if c0 <= 0.0:
            return s1, s1
        return s1, s2
    s0 = -c0 / c1
    if c1 > 0.0:
        s1 = max(s1, s0)
    else:
        s2 = min(s2, s0)
    if s2 < s1:
        s2 = s1
    return s1, s2


@njit
def line_irradiance(x, y, z, nx, ny, nz, p0, a, length, i0):
    """Closed-form irradiance at ``x`` (normal ``n``) from the sin-psi segment.

    ``E = I0 ∫ sin(psi) cos(theta) / r^2 dl = I0 h ∫ (n.w + s n.a) / (h^2 + s^2)^2 ds`` over the
    part of the segment above the receiver's horizon (see the module docstring).
    """
    wx, wy, wz, h, s1, s2 = _frame(x, y, z, p0, a, length)
    if h <= 0.0:
        return 0.0
    c0 = nx * wx + ny * wy + nz * wz
    c1 = nx * a[0] + ny * a[1] + nz * a[2]
    s1, s2 = _clip_horizon(c0, c1, s1, s2)
    if s2 <= s1:
        return 0.0
    return i0 * h * (_primitive(s2, h, c0, c1) - _primitive(s1, h, c0, c1))


@njit
def _mirror_point(wx, wy, wz, h, a, nx, ny, nz, wox, woy, woz, s1, s2, width):
    """The point ``s_m`` of the line nearest in angle to the mirror direction of ``wo`` about
    ``n`` (``d/ds (v.m / r) = 0``, clipped to [s1, s2]), ``r_m^2`` there, and the node scale
    ``w = 2 width r_m^2 / h`` (the extent along the line of an angular lobe width ``2 width``)."""
    on = nx * wox + ny * woy + nz * woz
    mx = 2.0 * on * nx - wox
    my = 2.0 * on * ny - woy
    mz = 2.0 * on * nz - woz
    am = a[0] * mx + a[1] * my + a[2] * mz
    wm = wx * mx + wy * my + wz * mz
    if wm > 0.0:
        sm = am * h * h / wm
    elif am >= 0.0:
        sm = s2
    else:
        sm = s1
    sm = min(max(sm, s1), s2)
    rm2 = h * h + sm * sm
    ws = 2.0 * width * rm2 / h
    if ws <= 0.0:
        ws = 1e-3
    return sm, rm2, ws


@njit
def _side_rule(side, sm, s1, s2, ws, nmax):
    """Nodes on one side of the mirror point ``sm`` (0: towards ``s1``, 1: towards ``s2``):
    ``(n, umax, sign)`` of the map ``s = sm + sign ws sinh(u)``, ``u`` in [0, umax], with
    ``n = clip(ceil(4 + 4 umax), 4, nmax)`` Gauss–Legendre nodes (0 nodes if the side is empty)."""
    if side == 0:
        span = sm - s1
        sgn = -1.0
    else:
        span = s2 - sm
        sgn = 1.0
    if span <= 0.0:
        return 0, 0.0, sgn
    umax = math.asinh(span / ws)
    return min(max(int(math.ceil(4.0 + 4.0 * umax)), 4), nmax), umax, sgn


@njit
def line_specular(p, x, y, wox, woy, woz, width, p0, a, length, i0, glx, glw, tol, out):
    """``∫ rho_s(wi, wo) (n.wi) I0 sin(psi) / r^2 dl`` for a receiver in Z = 0 (normal +Z).

    Gauss–Legendre on the two sides of ``s_m``, the point of the line whose direction is
    closest to the mirror direction of ``wo``, each side mapped by ``s = s_m ± w sinh(u)`` with
    ``w = 2 width r_m^2 / h`` (the extent along the line of an angular lobe width ``2 width``),
    so nodes crowd around the highlight and thin out geometrically away from it.
    ``glx[n, :n]``, ``glw[n, :n]``: ``n``-point Gauss–Legendre nodes and weights on ``[0, 1]``
    for ``n = 1 .. nmax``; each side takes ``n = clip(ceil(4 + 4 umax), 4, nmax)`` nodes, where
    ``umax = asinh(span / w)`` (broad lobes or short spans need few). If the integrand at
    ``s_m`` times the segment length is below ``tol`` the result is 0 (no highlight near).
    RGB written into ``out[0:3]``.
    """
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    wx, wy, wz, h, s1, s2 = _frame(x, y, 0.0, p0, a, length)
    if h <= 0.0:
        return
    s1, s2 = _clip_horizon(wz, a[2], s1, s2)
    if s2 <= s1:
        return
    sm, rm2, ws = _mirror_point(wx, wy, wz, h, a, 0.0, 0.0, 1.0, wox, woy, woz, s1, s2, width)
    f = np.empty(3)
    # the integrand at the peak; skip the whole quadrature if no highlight can matter
    if tol > 0.0:
        r = math.sqrt(rm2)
        vx = (wx + sm * a[0]) / r
        vy = (wy + sm * a[1]) / r
        vz = (wz + sm * a[2]) / r
        eval_packed(p, vx, vy, vz, wox, woy, woz, PART_SPECULAR, f)
        g = max(f[0], f[1], f[2]) * vz * i0 * h / (r * rm2)
        if g * (s2 - s1) < tol:
            return
    nmax = glx.shape[0] - 1
    acc0 = 0.0
    acc1 = 0.0
    acc2 = 0.0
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
            eval_packed(p, vx, vy, vz, wox, woy, woz, PART_SPECULAR, f)
            g = jac * vz * i0 * h / (r * r2)  # cos(theta) I0 sin(psi) / r^2
            acc0 += f[0] * g
            acc1 += f[1] * g
            acc2 += f[2] * g
    out[0] = acc0
    out[1] = acc1
    out[2] = acc2
