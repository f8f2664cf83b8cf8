"""What a capture leaves out, found from its frames: corners, the light-off frame, the passes.

:func:`resolve_capture` is the entry of :func:`pocketrefl.pipeline.reconstruct`: it takes a
capture folder, a ``capture.json`` or a bare video file and returns a complete
:class:`~pocketrefl.capture.spec.Capture`:

* a **video file** (no ``capture.json``): the chart is the ``chart.json`` beside the video, or
  the shipped default chart; the target's size is the chart's ``target_card.window_mm``; the
  camera response sRGB; corners, light-off frame and passes are all found as below;
* **corners** missing (``chart.corners_px`` / ``target.corners_px``) and the chart carries
  markers: detected (:mod:`pocketrefl.capture.markers`);
* then, for such captures only, a missing ``light_off_frame`` and missing ``passes`` are found
  from one streaming pass over the frames (:func:`scan_capture`): the chart tiles' linear means
  per frame.

  - **light-off frames**: the frame whose Lambertian tile is darkest is *the* light-off frame;
    every frame within ``OFF_FACTOR`` of its level (and under half the median level) is dark
    too and belongs to no pass;
  - **passes**: the runs of lit frames between dark ones (at least ``MIN_PASS_FRAMES`` long);
    a run's ``light_motion`` is the chart axis along which its specular tiles' highlights move:
    the correlation of each tile's peak frame (of its sequence divided by the Lambertian tile's,
    Eq. 5) with the tile's centre x and y in the chart frame; the larger one wins.

A capture whose ``capture.json`` gives everything is returned exactly as
:func:`~pocketrefl.capture.spec.load_capture` reads it (nothing is scanned). What was found is
recorded in ``capture.extra["inferred"]``; :func:`capture_files` writes the completed
``capture.json`` into the output folder, so the run can be repeated and edited.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .frames import open_frames
from .geometry import homography_from_corners, tile_pixels
from .markers import MarkerFit, detect_markers, fit_markers, marker_layout
from .response import linearize_lut
from .spec import (
    VIDEO_SUFFIXES,
    CameraResponse,
    Capture,
    Pass,
    capture_to_dict,
    load_capture,
)

__all__ = [
    "Scan",
    "scan_capture",
    "find_light_off",
    "infer_passes",
    "light_motion",
    "resolve_capture",
    "capture_files",
    "capture_from_video",
    "MIN_FRAMES",
    "MIN_PASS_FRAMES",
    "OFF_FACTOR",
    "HIGHLIGHT_RATIO",
]

MIN_FRAMES = 20
"""Fewest frames a capture may have (light-off frame included)."""
MIN_PASS_FRAMES = 10
"""A run of lit frames shorter than this is no pass (the light switching on or off)."""
OFF_FACTOR = 1.5
"""Frames whose Lambertian tile is within this factor of the darkest are dark (light off)."""
HIGHLIGHT_RATIO = 2.0
"""A specular tile times the light only if its (Eq. 5) peak is this many times its median."""
TARGET_GRID = 8
"""Patches per side of the coarse target grid :func:`scan_capture` keeps."""
PATCH_PIXELS = 256
"""About this many pixels of each target patch are averaged (every k-th of its pixels)."""


@dataclass
class Scan:
    """Per-frame means of the chart tiles and of a coarse grid of target patches.

    Attributes
    ----------
    tiles
        ``(n_tiles, N, 3)`` float32 mean linear value of each tile (chart order) per frame.
    tiles_code
        ``(n_tiles, N, 3)`` float32 mean code value of each tile over ``max_code`` (before
        linearization; for :func:`~pocketrefl.capture.response_estimate.estimate_response`).
    tiles_clipped
        ``(n_tiles, N)`` float32 fraction of the tile's pixels with a channel at or above the
        saturation level.
    target
        ``(G * G, N)`` float32 mean linear luminance (channel mean) of the target patches,
        row-major over a ``G × G`` grid of the target (about ``PATCH_PIXELS`` pixels each).
    lambertian
        Row of the Lambertian tile in :attr:`tiles`.
    centres_mm
        ``(n_tiles, 2)`` tile centres in the chart frame.
    target_clipped_white
        ``(G * G, N)`` float32 fraction of each target patch's pixels with every channel at or
        above the saturation level (a highlight clipped white); ``None`` where not scanned.
    """

    tiles: NDArray[np.float32]
    tiles_code: NDArray[np.float32]
    tiles_clipped: NDArray[np.float32]
    target: NDArray[np.float32]
    lambertian: int
    centres_mm: NDArray[np.float64]
    roles: list[str]
    names: list[str]
    target_clipped_white: NDArray[np.float32] | None = None

    @property
    def n_frames(self) -> int:
        return int(self.tiles.shape[1])

    def level(self, row: int | None = None) -> NDArray[np.float64]:
        """``(N,)`` luminance (channel mean) of tile ``row`` (default: the Lambertian one)."""
        return self.tiles[self.lambertian if row is None else row].mean(axis=1).astype(np.float64)


def scan_capture(
    capture: Capture,
    chart: Any,
    *,
    src: Any = None,
    grid: int = TARGET_GRID,
    progress: bool = False,
) -> Scan:
    """One streaming pass over the frames: tile means, clipping and a coarse target grid.

    Needs the capture's corners (given or detected). Plain means over the tile pixels of
    :func:`~pocketrefl.capture.geometry.tile_pixels` (20 % inset), linearized with the capture's
    camera response.
    """
    src = open_frames(capture) if src is None else src
    max_code = src.max_code
    sat = capture.saturation_for(max_code)
    lut = linearize_lut(capture.camera_response, max_code)
    Hc = homography_from_corners(
        capture.chart_corners_px, chart.size_mm, file=capture.path, field="chart.corners_px"
    )
    Ht = homography_from_corners(
        capture.target_corners_px,
        capture.target_size_mm,
        file=capture.path,
        field="target.corners_px",
    )
    groups: list[tuple[NDArray[np.intp], NDArray[np.intp]]] = []
    for t in chart.tiles:
        groups.append(tile_pixels(Hc, t.rect_mm, 0.2, image_shape=src.shape))
    w, h = (float(v) for v in capture.target_size_mm)
    for r in range(grid):
        for c in range(grid):
            rect = [c * w / grid, r * h / grid, (c + 1) * w / grid, (r + 1) * h / grid]
            rr, cc = tile_pixels(Ht, rect, 0.1, image_shape=src.shape)
            step = max(1, rr.size // PATCH_PIXELS)  # a coarse view: a few hundred pixels
            groups.append((rr[::step], cc[::step]))
    counts = np.array([g[0].size for g in groups])
    rows = np.concatenate([g[0] for g in groups])
    cols = np.concatenate([g[1] for g in groups])
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    nonempty = counts > 0
    n_t = len(chart.tiles)

    def work(_: int, img: NDArray[Any]) -> tuple[NDArray[np.float32], ...]:
        codes = img[rows, cols]
        lin = lut[codes, np.arange(3)]
        sums = np.zeros((len(groups), 3))
        csum = np.zeros((n_t, 3))
        clip = np.zeros(len(groups))
        white = np.zeros(len(groups))
        if rows.size:
            at = starts[nonempty]
            sums[nonempty] = np.add.reduceat(lin.astype(np.float64), at, axis=0)
            cs = np.add.reduceat(codes.astype(np.float64), at, axis=0)
            csum[nonempty[:n_t]] = cs[: int(nonempty[:n_t].sum())]
            over = codes >= sat
            clip[nonempty] = np.add.reduceat(over.any(axis=1).astype(np.float64), at)
            white[nonempty] = np.add.reduceat(over.all(axis=1).astype(np.float64), at)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (
                (sums / counts[:, None]).astype(np.float32),
                (csum / (counts[:n_t, None] * max_code)).astype(np.float32),
                (clip / counts).astype(np.float32),
                (white[n_t:] / counts[n_t:]).astype(np.float32),
            )

    n = len(src)
    tiles = np.full((n_t, n, 3), np.nan, np.float32)
    tcode = np.full((n_t, n, 3), np.nan, np.float32)
    clipped = np.zeros((n_t, n), np.float32)
    target = np.full((grid * grid, n), np.nan, np.float32)
    white = np.full((grid * grid, n), np.nan, np.float32)
    from rich.progress import Progress

    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("scanning frames", total=n)
        for i, (m, code, c, cw) in src.map(work):
            tiles[:, i] = m[:n_t]
            tcode[:, i] = code
            clipped[:, i] = c[:n_t]
            target[:, i] = m[n_t:].mean(axis=1)
            white[:, i] = cw
            bar.advance(task)
    centres = np.array(
        [
            [(t.rect_mm[0] + t.rect_mm[2]) / 2, (t.rect_mm[1] + t.rect_mm[3]) / 2]
            for t in chart.tiles
        ]
    )
    return Scan(
        tiles=tiles,
        tiles_code=tcode,
        tiles_clipped=clipped,
        target=target,
        lambertian=chart.index(chart.lambertian.name),
        centres_mm=centres,
        roles=[t.role for t in chart.tiles],
        names=[t.name for t in chart.tiles],
        target_clipped_white=white,
    )


def find_light_off(scan: Scan) -> tuple[int, NDArray[np.bool_]]:
    """The light-off frame (darkest Lambertian tile) and the mask of every dark frame."""
    lv = np.nan_to_num(scan.level(), nan=np.inf)
    off = int(np.argmin(lv))
    lo, med = float(lv[off]), float(np.median(lv[np.isfinite(lv)]))
    dark = (lv <= OFF_FACTOR * lo + 1e-6) & (lv < 0.5 * med)
    dark[off] = True
    return off, dark


def light_motion(scan: Scan, frames: NDArray[np.int64], off: int) -> tuple[str, dict[str, float]]:
    """``"x"`` or ``"y"``: the chart axis along which the highlights move in these frames.

    Each specular tile with a clear highlight (peak over median >= ``HIGHLIGHT_RATIO`` of its
    sequence divided by the Lambertian tile's, ambient removed: Eq. 5) gives its highlight
    time: the centroid of the contiguous frames around the peak that rise above half-way
    between median and peak (sub-frame, and a clipped flat top counts by its middle). Rough
    tiles, whose broad lobes peak anywhere, are left out; the others weigh by how far their
    highlight stands out (the log of peak over median) over how long it lasts (the frames
    above half-way: a broad highlight times the light loosely). The axis whose tile-centre
    coordinate correlates best (weighted Pearson) with the highlight times wins (``"y"`` on a
    tie or with fewer than 3 such tiles). Returns the axis and the two correlations.
    """
    lamb = scan.level()[frames] - scan.level()[off]
    times, weights, xy = [], [], []
    for j, role in enumerate(scan.roles):
        if role != "specular":
            continue
        with np.errstate(invalid="ignore", divide="ignore"):
            r = (scan.level(j)[frames] - scan.level(j)[off]) / lamb
        r = np.convolve(np.nan_to_num(r, nan=0.0), np.ones(5) / 5, mode="same")
        med, top = float(np.median(r)), float(r.max())
        if med <= 0 or top < HIGHLIGHT_RATIO * med:
            continue
        k = int(np.argmax(r))
        above = r >= 0.5 * (med + top)
        a, b = k, k
        while a > 0 and above[a - 1]:
            a -= 1
        while b < r.size - 1 and above[b + 1]:
            b += 1
        w = r[a : b + 1] - 0.5 * (med + top)  # > 0 at the peak: top >= 2 med > med
        times.append(float(np.sum(w * np.arange(a, b + 1)) / np.sum(w)))
        weights.append(np.log(top / med) / (b - a + 1))
        xy.append(scan.centres_mm[j])
    corr = {"x": 0.0, "y": 0.0}
    if len(times) >= 3:
        p, wt, c = np.asarray(times), np.asarray(weights), np.asarray(xy)
        for k, axis in enumerate("xy"):
            corr[axis] = _weighted_correlation(p, c[:, k], wt)
    return ("x" if abs(corr["x"]) > abs(corr["y"]) else "y"), corr


def _weighted_correlation(
    a: NDArray[np.float64], b: NDArray[np.float64], w: NDArray[np.float64]
) -> float:
    """Pearson's correlation of ``a`` and ``b`` with weights ``w`` (0 where either is constant)."""
    w = w / w.sum()
    da, db = a - w @ a, b - w @ b
    va, vb = w @ (da * da), w @ (db * db)
    return float(w @ (da * db) / np.sqrt(va * vb)) if va > 0 and vb > 0 else 0.0


def infer_passes(scan: Scan, off: int, dark: NDArray[np.bool_]) -> list[Pass]:
    """The light passes: runs of lit frames of at least ``MIN_PASS_FRAMES``, with their motion."""
    lit = ~dark
    runs, start = [], None
    for i, v in enumerate(np.r_[lit, False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start >= MIN_PASS_FRAMES:
                runs.append((start, i - 1))
            start = None
    passes = []
    for a, b in runs:
        axis, corr = light_motion(scan, np.arange(a, b + 1), off)
        passes.append(
            Pass(a, b, axis, {"motion_correlation": {k: round(v, 3) for k, v in corr.items()}})
        )
    return passes


def capture_from_video(video: str | os.PathLike[str], chart: Any = None) -> tuple[Capture, Any]:
    """A :class:`Capture` of a bare video: the chart beside it (``chart.json``) or the default.

    Returns the capture (no corners, light-off frame or passes yet) and the loaded chart.
    """
    from ..chart.spec import load_chart

    p = Path(video).resolve()
    beside = p.parent / "chart.json"
    spec = beside if chart is None and beside.is_file() else None
    ch = chart if chart is not None else load_chart(spec)
    layout = marker_layout(ch)
    if not layout.markers or layout.window_mm is None:
        raise InputError(
            "a video without capture.json needs a chart with markers on the chart and on the "
            "target card (target_card.window_mm and markers)",
            file=p,
            field="chart.markers",
            hint="Put the chart.json of the printed chart beside the video, or write a "
            "capture.json with corners_px (docs/capture.md)",
        )
    cap = Capture(
        path=p,
        video=p,
        frames=None,
        light_off_frame=None,
        camera_response=CameraResponse(),
        saturation_level=None,
        chart_spec=None if chart is None and spec is None else _chart_path(ch),
        chart_corners_px=None,
        target_corners_px=None,
        target_size_mm=np.asarray(layout.window_mm, np.float64),
    )
    return cap, ch


def _finite(d: dict[str, float]) -> dict[str, float | None]:
    """Values rounded to 3 decimals, NaN as None (JSON has no NaN)."""
    return {k: round(v, 3) if np.isfinite(v) else None for k, v in d.items()}


def _chart_path(chart: Any) -> Path | None:
    return None if getattr(chart, "path", None) is None else Path(chart.path).resolve()


def _is_video(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES


def _preview_path(out: Any, capture: Capture) -> Path:
    if out is not None:
        o = Path(out)
        return o.with_name(f"{o.name}-markers.png")
    return capture.folder / "markers-preview.png"


def _apply_markers(capture: Capture, chart: Any, src: Any, out: Any, progress: bool) -> MarkerFit:
    layout = marker_layout(chart)
    if not layout.markers:
        raise InputError(
            "no corners given, and the chart has no markers to find them",
            file=capture.path,
            field="chart.corners_px" if capture.chart_corners_px is None else "target.corners_px",
            hint="Give the four image corners (0, 0), (W, 0), (W, H), (0, H) in pixels, or use a "
            "chart file with markers (docs/formats.md)",
        )
    det = detect_markers(src, layout, response=capture.camera_response, progress=progress)
    fit = fit_markers(det, layout, chart.size_mm, capture.target_size_mm)
    need_c = capture.chart_corners_px is None
    need_t = capture.target_corners_px is None
    lost = [
        s
        for s, need, H in (
            ("chart", need_c, fit.chart_homography),
            ("target card", need_t, fit.target_homography),
        )
        if need and H is None
    ]
    if lost or fit.moved:
        from .inspect import save_preview

        preview = _preview_path(out, capture)
        save_preview(preview, src, capture, chart, fit, layout)
        if lost:
            raise InputError(
                f"markers not found on the {' and the '.join(lost)}: found ids {fit.found}, "
                f"missing {fit.missing} (in {len(det.frames)} frames examined)",
                file=capture.path,
                field="chart.markers",
                value=fit.missing,
                hint=f"See {preview}; check the chart file matches the printed chart, or give "
                "corners_px in capture.json",
            )
        worst = int(np.nanargmax(fit.drift_px))
        raise InputError(
            f"the camera moved during the capture: the markers shift by up to "
            f"{np.nanmax(fit.drift_px):.1f} px from their mean position (frame "
            f"{fit.frames[worst]})",
            file=capture.path,
            field="frames",
            value=round(float(np.nanmax(fit.drift_px)), 2),
            hint=f"The camera must stay fixed (a tripod); see {preview}",
        )
    if need_c:
        capture.chart_corners_px = fit.chart_corners_px
    if need_t:
        capture.target_corners_px = fit.target_corners_px
    return fit


def resolve_capture(
    capture: str | os.PathLike[str] | Capture,
    out: str | os.PathLike[str] | None = None,
    *,
    chart: Any = None,
    progress: bool = False,
) -> Capture:
    """A complete capture from a folder, a ``capture.json`` or a bare video (module docstring).

    Parameters
    ----------
    capture
        Capture folder, its ``capture.json``, a video file, or a loaded :class:`Capture`.
    out
        The output folder of the run (only to place a marker preview beside it on failure).
    chart
        The chart of a bare video (default: ``chart.json`` beside it, or the shipped chart).
    progress
        Show progress bars.

    Raises
    ------
    InputError
        Markers not found (the preview names what was found), the camera moved, an unreadable
        or too short video.
    """
    from ..chart.spec import load_chart

    if isinstance(capture, Capture):
        cap, ch = capture, None
    elif _is_video(Path(capture)):
        cap, ch = capture_from_video(capture, chart)
        cap.extra["inferred"] = {}
    else:
        cap, ch = load_capture(capture), None
    if cap.chart_corners_px is not None and cap.target_corners_px is not None:
        return cap
    ch = ch if ch is not None else load_chart(cap.chart_spec)
    src = open_frames(cap)
    if len(src) < MIN_FRAMES:
        raise InputError(
            f"the capture is too short: {len(src)} frames, at least {MIN_FRAMES} are needed",
            file=cap.video or cap.frames,
            field="video" if cap.video is not None else "frames",
            value=len(src),
            hint="Record the whole sweep of the light (about 30 s, ~900 frames)",
        )
    inferred: dict[str, Any] = {}
    fit = _apply_markers(cap, ch, src, out, progress)
    inferred["corners"] = {
        "method": "aruco markers",
        "found": fit.found,
        "missing": fit.missing,
        "rejected": fit.rejected,
        "residual_px": _finite(fit.residual_px),
        "frames_examined": len(fit.frames),
        "mirrored": fit.mirrored,
    }
    if cap.light_off_frame is None or cap.passes is None:
        scan = scan_capture(cap, ch, src=src, progress=progress)
        off, dark = find_light_off(scan)
        if cap.light_off_frame is None:
            cap.light_off_frame = off
            inferred["light_off_frame"] = {
                "method": "darkest Lambertian tile",
                "dark_frames": np.flatnonzero(dark).tolist(),
            }
        if cap.passes is None:
            passes = infer_passes(scan, cap.light_off_frame, dark)
            if not passes:
                raise InputError(
                    f"no light pass found: no run of {MIN_PASS_FRAMES} or more lit frames",
                    file=cap.path,
                    field="passes",
                    hint="Check that the light was on during the sweep, or give passes",
                )
            cap.passes = passes
            inferred["passes"] = {"method": "tile peak times vs tile positions"}
    cap.extra = {**cap.extra, "inferred": inferred}
    return cap


def capture_files(
    capture: Capture, extra_files: Callable[[Path], None] | None = None
) -> Callable[[Path], None] | None:
    """An ``extra_files`` writer (``svbrdf.save``) adding the completed ``capture.json``.

    Only for captures :func:`resolve_capture` completed (``extra["inferred"]``); otherwise
    ``extra_files`` itself. Paths in the file are relative to the output folder.
    """
    if "inferred" not in capture.extra:
        return extra_files

    def write(tmp: Path) -> None:
        from .._shared.io import write_json_atomic

        write_json_atomic(tmp / "capture.json", capture_to_dict(capture, Path(tmp)))
        if extra_files is not None:
            extra_files(tmp)

    return write
