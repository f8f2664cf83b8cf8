"""Render a reconstructed SVBRDF on a plane, a cylinder or a sphere through a pinhole camera.

Per pixel: the camera ray's hit, its texture position and local frame (``scene``), the
texel data blended bilinearly and Eq. 3 of method.md, ρ = d/π + s Σ_j u_j b_j over the chart's
lobes with the normal map applied, integrated against the light (``_kernels``):

* a point light: ρ (n·wi) I / r²;
* the tube: the diffuse part in closed form and each lobe by the simulator's mirror-point
  Gauss–Legendre quadrature (``pocketrefl.simulate.light``);
* an environment: 9-term SH irradiance for the diffuse part, GGX importance sampling with
  filtered (mip-mapped) lookups for the lobes; the background shows the environment.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..simulate.light import gauss_legendre01
from ..svbrdf import SVBRDF
from . import _kernels as K
from .lights import Environment, PointLight, TubeLight, sky
from .scene import Camera, default_camera, make_surface

__all__ = ["render", "write_image", "texel_inputs", "hits"]

#: Pixels shaded per kernel call (one progress step).
CHUNK = 1 << 16


def texel_inputs(sv: SVBRDF) -> dict[str, object]:
    """The SVBRDF's arrays as the kernels take them (contiguous float64 / int64)."""
    P, norms = sv._lobes()  # packed lobes and their norms, cached on the SVBRDF
    if P is None:
        raise InputError(
            "the renderer needs analytic chart references (a measured tile cannot be packed)",
            hint="Use a chart whose specular tiles have analytic BRDF models",
        )
    normal = sv.normal if sv.normal is not None else np.zeros((1, 1, 3), np.float32)
    return {
        "tex_d": np.ascontiguousarray(sv.diffuse, np.float64),
        "tex_s": np.ascontiguousarray(sv.specular, np.float64),
        "lidx": np.ascontiguousarray(sv.lobe_index, np.int64),
        "lw": np.ascontiguousarray(sv.lobe_weight, np.float64),
        "norm_inv": np.ascontiguousarray(np.where(norms > 0, 1.0 / np.maximum(norms, 1e-300), 0)),
        "tex_n": np.ascontiguousarray(normal, np.float64),
        "has_normal": sv.normal is not None,
        "P": np.ascontiguousarray(P),
        "alpha": np.ascontiguousarray(np.maximum(P[:, 7], 1e-3)),
    }


def hits(surface, camera: Camera):
    """Camera rays against the surface: (index of hit pixels, uv, points, frames, wo, rays)."""
    d = camera.rays()
    t = surface.intersect(camera.eye, d)
    idx = np.flatnonzero(np.isfinite(t))
    p = camera.eye[None] + t[idx, None] * d[idx]
    xy, F = surface.frame(p)
    size = surface.size
    uv = np.mod(xy / size, 1.0)
    return (
        idx,
        np.ascontiguousarray(uv),
        np.ascontiguousarray(p),
        np.ascontiguousarray(F, np.float64),
        np.ascontiguousarray(-d[idx]),
        d,
    )


def _shade(light, tex, uv, p, F, wo):
    base = (uv, p, F, wo, tex["tex_d"], tex["tex_s"], tex["lidx"], tex["lw"], tex["norm_inv"])
    base = (*base, tex["tex_n"], tex["has_normal"], tex["P"])
    if isinstance(light, PointLight):
        return K.shade_point(*base, np.asarray(light.position_mm, float), float(light.intensity))
    if isinstance(light, TubeLight):
        p0, a = light.segment()
        glx, glw = gauss_legendre01(16)
        return K.shade_line(
            *base, tex["alpha"], p0, a, float(light.length_mm), float(light.intensity), glx, glw
        )
    return K.shade_env(*base, tex["alpha"], light.sh, light.levels, light.sizes, int(light.samples))


def render(
    sv: SVBRDF,
    *,
    surface: str = "plane",
    mapping: str = "true",
    light: PointLight | TubeLight | Environment | None = None,
    camera: Camera | None = None,
    width: int = 512,
    height: int = 512,
    radius_mm: float | None = None,
    progress=None,
) -> NDArray[np.float64]:
    """Linear RGB radiance image (height, width, 3) of the SVBRDF on a surface.

    Parameters
    ----------
    sv
        The SVBRDF (``pocketrefl.load``); its chart references must be analytic models.
    surface
        ``"plane"``, ``"cylinder"`` or ``"sphere"`` (``scene.SURFACES``).
    mapping
        ``"true"`` (the texture's millimetre scale, repeated) or ``"stretch"`` (the texture
        spans the surface once); see ``pocketrefl.render.scene``.
    light
        A :class:`PointLight`, :class:`TubeLight` or :class:`Environment`; default: the
        procedural sky.
    camera
        A :class:`Camera`; default: the capture's view (from +Y, 40° from the normal) framing
        the surface at ``width`` × ``height``.
    radius_mm
        Cylinder or sphere radius (default from the texture size, ``scene.make_surface``).
    progress
        Optional callable ``f(n)`` told of every ``n`` pixels shaded.
    """
    surf = make_surface(surface, sv.size_mm, mapping=mapping, radius_mm=radius_mm)
    cam = camera or default_camera(surf, int(width), int(height))
    light = Environment.from_image(sky()) if light is None else light
    tex = texel_inputs(sv)
    idx, uv, p, F, wo, rays = hits(surf, cam)
    out = np.zeros((cam.height * cam.width, 3))
    if progress is not None:
        progress(len(out) - len(idx))  # the background costs nothing
    if isinstance(light, Environment):
        miss = np.ones(len(out), bool)
        miss[idx] = False
        out[miss] = K.env_background(light.levels, light.sizes, np.ascontiguousarray(rays[miss]))
    for a in range(0, len(idx), CHUNK):
        b = min(a + CHUNK, len(idx))
        out[idx[a:b]] = _shade(light, tex, uv[a:b], p[a:b], F[a:b], wo[a:b])
        if progress is not None:
            progress(b - a)
    return out.reshape(cam.height, cam.width, 3)


def write_image(
    path: str | os.PathLike[str], radiance: NDArray, *, exposure: float | None = None
) -> Path:
    """Write a render: ``.exr`` linear float32, ``.png`` 8-bit sRGB.

    ``exposure`` (stops) scales the PNG by 2^exposure; ``None`` picks the scale that maps the
    99th percentile of the image's non-zero luminance to 1.
    """
    from ..svbrdf.images import srgb_encode_8bit, write_exr, write_png

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".exr":
        write_exr(path, radiance)
        return path
    if suffix != ".png":
        raise InputError(f"unknown image type {suffix!r}", file=path, hint="Use .png or .exr")
    if exposure is None:
        lum = radiance.mean(axis=2)
        lum = lum[lum > 0]
        top = float(np.percentile(lum, 99)) if lum.size else 1.0
        scale = 1.0 / top if top > 0 else 1.0
    else:
        scale = 2.0 ** float(exposure)
    write_png(path, srgb_encode_8bit(radiance * scale))
    return path
