"""Spherical-cap references in the simulator (method.md §7): the chart with caps, cap shading.

:func:`caps_chart` loads the shipped chart with caps (``data/default_chart_caps.json``: the 24
tiles of the default chart at the same places on an 85 × 80 mm card, and a Lambertian and a
specular cap below them). :class:`CapRenderer` wraps a :class:`~.simulate.Renderer` and shades
the pixels over each cap's base disc with the cap's normal (a normal-mapped disc: the plane
point of the pixel, the sphere's normal above it; the cap's height is not rendered, so the
normal of a cap pixel is what the chart homography says it is, :mod:`pocketrefl.normals.geometry`).
:func:`simulate_capture` uses it whenever the chart has caps.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..brdf.split import split
from ..chart import Chart, load_chart
from ..normals.geometry import cap_normals
from . import _cap_kernels as CK

__all__ = ["CapRenderer", "caps_chart", "caps_chart_path"]


def caps_chart_path() -> Path:
    """Path of the shipped ``default_chart_caps.json``."""
    return Path(str(resources.files("pocketrefl") / "data" / "default_chart_caps.json"))


def caps_chart() -> Chart:
    """The shipped chart with a Lambertian and a specular spherical cap (method.md §7)."""
    return load_chart(caps_chart_path())


class CapRenderer:
    """A :class:`~pocketrefl.simulate.simulate.Renderer` that also shades the chart's caps.

    Parameters
    ----------
    base
        The renderer of the flat scene (its cap pixels show the card; they are overwritten).

    The ambient radiance of a cap pixel is ``(d + s) E_a / pi`` (d, s: the cap BRDF's
    Lambertian albedo and specular coefficient at normal view, conventions.md); the specular
    part's colour is split over the channels by the fractions of s (exact for the grey caps of
    the shipped chart).
    """

    def __init__(self, base: Any) -> None:
        self.base = base
        self.ambient = base.ambient
        chart = base.scene.chart
        if not chart.caps:
            raise InputError("the chart has no caps", field="chart.caps")
        pts = base.pts
        cxy = pts - base.scene.chart_origin[None, :]
        idx, cap, nrm = [], [], []
        rows, frac, amb_c = [], [], []
        for c, cp in enumerate(chart.caps):
            try:
                rows.append(np.asarray(cp.brdf.pack(), np.float64))
            except NotImplementedError:
                raise InputError(
                    f"cap {cp.name!r}: the simulator renders analytic BRDFs only",
                    field=f"caps[{c}].brdf",
                    value=cp.descriptor.get("model"),
                ) from None
            sp = split(cp.brdf)
            s = np.asarray(sp.s, np.float64)
            frac.append(s / s.sum() if s.sum() > 0 else np.full(3, 1.0 / 3.0))
            amb_c.append((np.asarray(sp.d, np.float64) + s) * self.ambient / math.pi)
            n = cap_normals(cp.center_mm, cp.base_radius_mm, cp.sphere_radius_mm, cxy)
            sel = np.flatnonzero(np.isfinite(n[:, 0]) & base.hit)
            idx.append(sel)
            cap.append(np.full(len(sel), c, np.int64))
            nrm.append(n[sel])
        P = np.stack(rows)
        self.P = np.ascontiguousarray(P)
        self.width = np.ascontiguousarray(np.maximum(P[:, 7], 1e-3))
        self.has_spec = np.ascontiguousarray((P[:, 0] != 0) & (np.abs(P[:, 4:7]).max(axis=1) > 0))
        self.frac = np.ascontiguousarray(np.stack(frac))
        self.idx = np.ascontiguousarray(np.concatenate(idx))
        self.cap = np.ascontiguousarray(np.concatenate(cap))
        self.nrm = np.ascontiguousarray(np.concatenate(nrm))
        self.amb = np.ascontiguousarray(np.stack(amb_c)[self.cap])

    @property
    def n_cap_pixels(self) -> int:
        """Number of image pixels shaded as cap pixels."""
        return int(len(self.idx))

    def render(
        self, p0: NDArray[np.float64], p1: NDArray[np.float64], on: bool = True
    ) -> NDArray[np.float32]:
        """Radiance ``(H*W, 3)`` float32 of the scene with its caps (as ``Renderer.render``)."""
        out = self.base.render(p0, p1, on)
        if len(self.idx):
            b = self.base
            p0 = np.ascontiguousarray(p0, dtype=np.float64)
            d = np.asarray(p1, dtype=np.float64) - p0
            length = float(np.linalg.norm(d))
            CK.render_cap_pixels(
                out,
                self.idx,
                self.cap,
                b.pts,
                b.wo,
                self.nrm,
                self.P,
                self.width,
                self.has_spec,
                self.frac,
                self.amb,
                p0,
                np.ascontiguousarray(d / length),
                length,
                float(b.light.intensity),
                b.glx,
                b.glw,
                float(b.light.skip_tol),
                bool(on),
            )
        return out
