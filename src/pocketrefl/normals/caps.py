"""Sequences of the spherical-cap references (method.md §7): one streaming pass over a capture.

For each cap of the chart, a grid of points of its base disc (:func:`.geometry.cap_grid`) is
mapped through the chart homography into the image; every frame of the passes is linearized
with the capture's camera response and sampled bilinearly there; the light-off frame is
subtracted (the *partially calibrated* sequences r̃ of method.md §4). A sample is flagged
clipped when one of its four bilinear taps has a channel at or above the saturation level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..capture.frames import open_frames
from ..capture.geometry import apply_homography
from ..capture.response import linearize_lut
from .geometry import cap_grid, cap_normals

__all__ = ["CapSequences", "sample_caps", "DEFAULT_CAP_STEP_MM"]

DEFAULT_CAP_STEP_MM = 0.4
"""Spacing of the sample grid on each cap's base disc (mm): about 1.2° of normal on a 20 mm
sphere, finer than the image pixels of a phone frame at half a metre."""


@dataclass
class CapSequences:
    """Partially calibrated sequences of one cap's sample points.

    Attributes
    ----------
    name, role
        The cap's name and role (``cap_lambertian`` or ``cap_specular``).
    points_mm
        ``(M, 2)`` chart-frame positions of the samples.
    normals
        ``(M, 3)`` their unit normals (tangent space of the target, :mod:`.geometry`).
    values
        ``(M, T, 3)`` float32 linear values minus the light-off frame, over the same frames
        (columns) as the target's :class:`~pocketrefl.capture.sample.Samples`.
    saturated
        ``(M, T)`` bool clipped samples.
    albedo
        ``(3,)`` the cap BRDF's Lambertian albedo d (conventions.md split).
    """

    name: str
    role: str
    points_mm: NDArray[np.float64]
    normals: NDArray[np.float64]
    values: NDArray[np.float32]
    saturated: NDArray[np.bool_]
    albedo: NDArray[np.float64]

    def luminance(self) -> NDArray[np.float32]:
        """``(M, T)`` mean of the channels."""
        return self.values.mean(axis=2, dtype=np.float32)


def _taps(px: NDArray[np.float64], shape: tuple[int, int]):
    """Bilinear taps of image positions ``px`` (N, 2) (pixel centres at +0.5)."""
    h, w = shape
    x = np.clip(px[:, 0] - 0.5, 0.0, w - 1.0)
    y = np.clip(px[:, 1] - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx = (x - x0)[:, None].astype(np.float32)
    fy = (y - y0)[:, None].astype(np.float32)
    return y0, x0, fy, fx


def sample_caps(
    capture: Any,
    chart: Any,
    samples: Any,
    *,
    step_mm: float = DEFAULT_CAP_STEP_MM,
    progress: bool = True,
) -> list[CapSequences]:
    """Sample every cap of ``chart`` in ``capture`` over the frames of ``samples``.

    Parameters
    ----------
    capture
        The loaded capture (:func:`pocketrefl.capture.spec.load_capture`).
    chart
        Its chart (with ``caps``).
    samples
        The target's :class:`~pocketrefl.capture.sample.Samples` of the same capture: its chart
        homography, frame columns, light-off frame and saturation level are used.
    step_mm
        Grid spacing on each cap's base disc (mm).
    progress
        Show a progress bar over the frames.

    Returns
    -------
    One :class:`CapSequences` per cap, chart order.
    """
    from ..brdf.split import split

    if not chart.caps:
        raise InputError(
            "the chart has no spherical caps (method.md §7 needs a cap_lambertian and a "
            "cap_specular)",
            file=getattr(chart, "path", None),
            field="caps",
        )
    src = open_frames(capture)
    shape = tuple(int(v) for v in src.shape[:2])
    lut = linearize_lut(capture.camera_response, src.max_code)
    sat = int(samples.saturation_level)
    Hc = samples.chart_homography
    grids, taps = [], []
    for cp in chart.caps:
        pts = cap_grid(cp.center_mm, cp.base_radius_mm, step_mm)
        px = apply_homography(Hc, pts)
        inside = (px[:, 0] >= 1) & (px[:, 0] < shape[1] - 1)
        inside &= (px[:, 1] >= 1) & (px[:, 1] < shape[0] - 1)
        if not inside.any():
            raise InputError(
                f"cap {cp.name!r} covers no image pixel",
                file=capture.path,
                field="chart.corners_px",
                hint="Check the chart corners and the cap's center_mm",
            )
        grids.append(pts[inside])
        taps.append(_taps(px[inside], shape))  # type: ignore[arg-type]
    cols: dict[int, list[int]] = {}
    for j, f in enumerate(samples.frame_indices.tolist()):
        cols.setdefault(int(f), []).append(j)
    off = int(samples.light_off.frame_index)
    T = int(samples.n_frames)
    vals = [np.empty((len(g), T, 3), np.float32) for g in grids]
    sats = [np.zeros((len(g), T), bool) for g in grids]
    offs: list[NDArray[np.float32]] = [np.zeros((len(g), 3), np.float32) for g in grids]

    def work(idx: int, img: NDArray[Any]):
        out = []
        for y0, x0, fy, fx in taps:
            q = [img[y0 + a, x0 + b] for a in (0, 1) for b in (0, 1)]
            clip = np.zeros(len(y0), bool)
            for t in q:
                clip |= (t >= sat).any(axis=1)
            lin = [lut[t, np.arange(3)] for t in q]
            v = (lin[0] * (1 - fx) + lin[1] * fx) * (1 - fy) + (
                lin[2] * (1 - fx) + lin[3] * fx
            ) * fy
            out.append((v.astype(np.float32), clip))
        return out

    from rich.progress import Progress

    wanted = sorted(set(cols) | {off})
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("sampling the caps", total=len(wanted))
        for idx, res in src.map(work, wanted):
            for c, (v, clip) in enumerate(res):
                if idx == off:
                    offs[c] = v
                for j in cols.get(idx, ()):
                    vals[c][:, j] = v
                    sats[c][:, j] = clip
            bar.advance(task)
    out = []
    for c, cp in enumerate(chart.caps):
        vals[c] -= offs[c][:, None, :]
        n = cap_normals(cp.center_mm, cp.base_radius_mm, cp.sphere_radius_mm, grids[c])
        out.append(
            CapSequences(
                cp.name,
                cp.role,
                grids[c],
                n,
                vals[c],
                sats[c],
                np.asarray(split(cp.brdf).d, np.float64),
            )
        )
    return out
