"""A slow, per-pixel Python renderer: the reference the numba kernels are tested against.

Eq. 3 of method.md per texel with the chart lobes from ``brdf.split`` (not the packed kernels),
the four texels blended bilinearly with the normalized blend of their normals as the shading
normal (the renderer's documented rule), lights integrated by brute force.
"""

from __future__ import annotations

import contextlib
import math

import numba
import numpy as np
from tiny_svbrdf import shipped_split


def rotate_to_frame(n, v):
    """v in the frame whose z is n (the inverse of the rotation taking z to n), by Rodrigues."""
    n = np.asarray(n, float)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(n, z)  # rotation taking n to z
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.atleast_2d(np.asarray(v, float))
    k = axis / s
    c = n @ z
    v = np.atleast_2d(v)
    return v * c + np.cross(k, v) * s + np.outer(v @ k, k) * (1 - c)


class Reference:
    """ρ(uv, wi, wo) · (n_s · wi) of the renderer's blending rule, in Python."""

    def __init__(self, sv):
        self.sv = sv
        self.lobes = [shipped_split(t) for t in sv.chart.specular]

    def texels(self, u, v):
        ry, rx = self.sv.resolution
        fx, fy = u * rx - 0.5, v * ry - 0.5
        x0, y0 = math.floor(fx), math.floor(fy)
        ax, ay = fx - x0, fy - y0
        out = []
        for dy in (0, 1):
            for dx in (0, 1):
                b = (ax if dx else 1 - ax) * (ay if dy else 1 - ay)
                if b > 0:
                    out.append((b, min(max(y0 + dy, 0), ry - 1), min(max(x0 + dx, 0), rx - 1)))
        return out

    def normal(self, u, v):
        if self.sv.normal is None:
            return np.array([0.0, 0.0, 1.0])
        n = sum(b * self.sv.normal[y, x].astype(float) for b, y, x in self.texels(u, v))
        return n / np.linalg.norm(n)

    def shade(self, u, v, wi, wo):
        """(N, 3) ρ (n_s·wi) for local-frame directions wi (N, 3) and one wo (3,)."""
        wi = np.atleast_2d(wi)
        n = self.normal(u, v)
        li = rotate_to_frame(n, wi)
        lo = rotate_to_frame(n, wo)
        lo = np.broadcast_to(lo, li.shape)
        ok = (wi[:, 2] > 0) & (li[:, 2] > 0) & (wo[2] > 0) & (lo[:, 2] > 0)
        rho = np.zeros((len(wi), 3))
        for b, y, x in self.texels(u, v):
            sv = self.sv
            lobe = np.zeros(len(wi))
            for j, w in zip(sv.lobe_index[y, x], sv.lobe_weight[y, x], strict=True):
                if w > 0:
                    lobe += w * self.lobes[j].lobe(li, lo)
            rho += b * (sv.diffuse[y, x] / np.pi + sv.specular[y, x] * lobe[:, None])
        return np.where(ok[:, None], rho * li[:, 2:3], 0.0)


@contextlib.contextmanager
def _one_thread():
    """The reference calls the BRDF models' parallel kernels on a few rows at a time: on one
    thread, a call costs microseconds instead of a thread-pool wake-up."""
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(n)


def render_naive(sv, surface, camera, light_fn):
    """Per pixel: ``light_fn(ref, u, v, point, frame, wo_local) -> RGB``; 0 where missed."""
    with _one_thread():
        return _render_naive(sv, surface, camera, light_fn)


def _render_naive(sv, surface, camera, light_fn):
    ref = Reference(sv)
    d = camera.rays()
    t = surface.intersect(camera.eye, d)
    out = np.zeros((len(d), 3))
    for q in np.flatnonzero(np.isfinite(t)):
        p = camera.eye + t[q] * d[q]
        xy, F = surface.frame(p[None])
        u, v = np.mod(xy[0] / surface.size, 1.0)
        out[q] = light_fn(ref, u, v, p, F[0], F[0] @ -d[q])
    return out.reshape(camera.height, camera.width, 3)


def point_light(position, intensity):
    def fn(ref, u, v, p, F, wo):
        w = np.asarray(position, float) - p
        r2 = w @ w
        return ref.shade(u, v, F @ (w / math.sqrt(r2)), wo)[0] * intensity / r2

    return fn


def tube_light(p0, axis, length, intensity, nodes=20000):
    """Midpoint rule along the tube: Σ ρ (n·wi) I0 sin ψ / r² dl."""
    ls = (np.arange(nodes) + 0.5) / nodes * length
    q = np.asarray(p0, float) + ls[:, None] * np.asarray(axis, float)

    def fn(ref, u, v, p, F, wo):
        w = q - p
        r = np.linalg.norm(w, axis=1)
        wn = w / r[:, None]
        sin_psi = np.linalg.norm(np.cross(wn, axis), axis=1)
        f = ref.shade(u, v, wn @ F.T, wo)
        return np.sum(f * (intensity * sin_psi / r**2)[:, None], axis=0) * (length / nodes)

    return fn


def env_light(radiance):
    """Sum over the equirect texels (exact row solid angles) of ρ (n·wi) L Ω."""
    h, w = radiance.shape[:2]
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(w) + 0.5) / w * 2 * np.pi
    T, P = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    edges = np.cos(np.arange(h + 1) / h * np.pi)
    omega = np.repeat((2 * np.pi / w) * (edges[:-1] - edges[1:]), w)
    L = radiance.reshape(-1, 3)

    def fn(ref, u, v, p, F, wo):
        f = ref.shade(u, v, dirs @ F.T, wo)
        return np.sum(f * L * omega[:, None], axis=0)

    return fn
