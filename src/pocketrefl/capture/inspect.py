"""``pocketrefl inspect``: look at a capture before reconstructing it.

:func:`inspect_capture` writes, into a new folder (atomically):

* ``preview.png``: a well-lit frame with the chart outline, its tiles (the Lambertian one in
  yellow), the target's outline and every marker drawn over it (found: green with its id;
  expected but not found: orange, where a homography places it);
* ``sequences.png``: over the frames, the Lambertian tile's linear level and its clipped
  fraction (exposure, saturation), a few specular tiles' calibrated sequences (Eq. 5: tile over
  Lambertian tile, ambient removed) and the fraction of clipped pixels of every tile;
* ``report.json``: frames, light-off frame, passes, markers, per-tile clipping, the camera
  response estimated from the tiles (:mod:`.response_estimate`), the warnings;
* ``capture.json``: the capture as completed (corners, light-off frame, passes found).

Warnings flag captures that will reconstruct badly: too few frames; the Lambertian tile or
most of the chart clipped; part of the target clipped white (every channel) in many frames, so
its highlight peaks go unmeasured (capture at -1 EV); the camera moved (the markers shift
between frames); the light never reaches the mirror direction of parts of the target or of
the chart's tiles (their highlight peaks at the first or last frames of a pass: the sweep
stopped short); a camera response that the tiles contradict.
When the markers cannot be found, the preview and a report naming the markers found are
written all the same, then the error is raised.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_dir, atomic_path, write_json_atomic
from .markers import MarkerFit, MarkerLayout, detect_markers, fit_markers, marker_layout

__all__ = ["InspectReport", "inspect_capture", "save_preview", "draw_preview", "WARN_FRAMES"]

WARN_FRAMES = 300
"""Fewer frames than this draw a warning (the paper's captures have about 900)."""
EDGE_FRACTION = 0.03
"""A highlight peaking within this fraction of a pass's ends counts as cut off by the sweep."""


@dataclass
class InspectReport:
    """What :func:`inspect_capture` found; ``warnings`` in plain words."""

    path: Path | None
    n_frames: int
    light_off_frame: int | None
    passes: list[dict[str, Any]]
    warnings: list[str] = field(default_factory=list)
    markers: dict[str, Any] = field(default_factory=dict)
    tiles: dict[str, Any] = field(default_factory=dict)
    response: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "pocketrefl-inspect/1",
            "frames": self.n_frames,
            "light_off_frame": self.light_off_frame,
            "passes": self.passes,
            "warnings": self.warnings,
            "markers": self.markers,
            "tiles": self.tiles,
            "camera_response_estimate": self.response,
        }


def _to8(img: NDArray[Any], max_code: int) -> NDArray[np.uint8]:
    """8-bit RGB of a code-value frame, brightened so its 99th percentile is near white."""
    f = img.astype(np.float32) / float(max_code)
    top = max(float(np.percentile(f, 99.0)), 1e-6)
    return np.clip(f * (0.9 / top) * 255.0, 0, 255).astype(np.uint8)


def _poly(im: NDArray[np.uint8], pts: NDArray[Any], colour: tuple[int, int, int], s: float, w=1):
    p = np.round(np.asarray(pts, np.float64) * s).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(im, [p], True, colour, w, cv2.LINE_AA)


def _map(H: NDArray[np.float64], mm: NDArray[Any]) -> NDArray[np.float64]:
    p = np.c_[np.asarray(mm, np.float64), np.ones(len(mm))] @ H.T
    return p[:, :2] / p[:, 2:]


def draw_preview(
    img: NDArray[Any],
    max_code: int,
    *,
    chart: Any = None,
    chart_corners_px: Any = None,
    target_corners_px: Any = None,
    target_size_mm: Any = None,
    fit: MarkerFit | None = None,
    layout: MarkerLayout | None = None,
) -> NDArray[np.uint8]:
    """A BGR preview: the frame with the chart, its tiles, the target and the markers drawn."""
    from .geometry import homography_from_corners

    rgb = _to8(img, max_code)
    h, w = rgb.shape[:2]
    s = max(1.0, 960.0 / max(h, w))
    im = cv2.resize(rgb[..., ::-1], (round(w * s), round(h * s)), interpolation=cv2.INTER_CUBIC)
    im = np.ascontiguousarray(im)
    Hc = Ht = None
    if chart is not None and chart_corners_px is not None:
        Hc = homography_from_corners(chart_corners_px, chart.size_mm)
        _poly(im, chart_corners_px, (255, 128, 0), s, 2)
        for t in chart.tiles:
            x0, y0, x1, y1 = t.rect_mm
            c = _map(Hc, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
            _poly(im, c, (0, 255, 255) if t.role == "lambertian" else (255, 200, 80), s)
    if target_corners_px is not None:
        _poly(im, target_corners_px, (60, 60, 255), s, 2)
        if target_size_mm is not None:
            Ht = homography_from_corners(target_corners_px, target_size_mm)
        p = np.asarray(target_corners_px, np.float64)[0] * s
        cv2.putText(
            im,
            "target",
            (int(p[0]) + 4, int(p[1]) + 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (60, 60, 255),
            1,
            cv2.LINE_AA,
        )
    if layout is not None:
        for m in layout.markers:
            if fit is not None and m.id in fit.corners:
                c, colour = fit.corners[m.id], (0, 220, 0)
            else:
                H = Hc if m.surface == "chart" else Ht
                if H is None:
                    continue
                c, colour = _map(H, m.corners_mm), (0, 140, 255)
            _poly(im, c, colour, s, 2)
            q = c.mean(axis=0) * s
            cv2.putText(
                im,
                str(m.id),
                (int(q[0]) - 6, int(q[1]) + 5),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                colour,
                1,
                cv2.LINE_AA,
            )
    return im


def save_preview(
    path: str | os.PathLike[str],
    src: Any,
    capture: Any,
    chart: Any,
    fit: MarkerFit | None,
    layout: MarkerLayout | None,
    frame: int | None = None,
) -> Path:
    """Write :func:`draw_preview` of one frame (default: the middle one) to ``path``."""
    i = len(src) // 2 if frame is None else int(frame)
    img = src.read(i)
    cc = (
        capture.chart_corners_px
        if capture.chart_corners_px is not None
        else (None if fit is None else fit.chart_corners_px)
    )
    tc = (
        capture.target_corners_px
        if capture.target_corners_px is not None
        else (None if fit is None else fit.target_corners_px)
    )
    im = draw_preview(
        img,
        src.max_code,
        chart=chart,
        chart_corners_px=cc,
        target_corners_px=tc,
        target_size_mm=capture.target_size_mm,
        fit=fit,
        layout=layout,
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), im):
            raise OSError(f"could not write {path}")
    return path


def _ratio(scan: Any, row: NDArray[np.float64] | int, frames: NDArray[np.int64], off: int):
    """Eq. 5 on luminance: (x(t) - x(off)) / (L(t) - L(off)) over ``frames``."""
    lamb = scan.level()[frames] - scan.level()[off]
    x = scan.level(row) if isinstance(row, (int, np.integer)) else row
    with np.errstate(invalid="ignore", divide="ignore"):
        return (x[frames] - x[off]) / lamb


def _cut_off(r: NDArray[np.float64]) -> bool | None:
    """Whether a sequence's highlight peaks at the ends of the pass (None: no highlight)."""
    r = np.convolve(np.nan_to_num(r, nan=0.0), np.ones(5) / 5, mode="same")
    med = float(np.median(r))
    if med <= 0 or r.max() < 1.5 * med:
        return None
    k = int(np.argmax(r))
    edge = max(2, int(math.ceil(EDGE_FRACTION * len(r))))
    return k < edge or k >= len(r) - edge


def _clipped_white(scan: Any, lit: NDArray[np.bool_]) -> str | None:
    """A warning when part of the target clips in every channel in many frames: the
    reconstruction's own threshold (:data:`pocketrefl.pipeline.WHITE_CLIP_WARN`) on the share
    of a patch's pixel-frames clipped white."""
    from ..pipeline import WHITE_CLIP_WARN

    if scan.target_clipped_white is None:
        return None
    share = np.nanmean(scan.target_clipped_white[:, lit], axis=1)
    over = share >= WHITE_CLIP_WARN
    if not over.any():
        return None
    return (
        f"part of the target clips white: in {int(over.sum())} of {share.size} target patches "
        f"every channel clips in {100 * share.max():.0f} % of the pixel-frames at worst "
        f"(over {100 * WHITE_CLIP_WARN:g} %), so their highlight peaks are not measured and "
        "their specular scale will be uncertain; capture again with the camera's exposure "
        "compensation at -1 EV (docs/capture.md, Capture settings)"
    )


def _warnings(scan: Any, cap: Any, n: int, fit: MarkerFit | None) -> tuple[list[str], dict]:
    warn: list[str] = []
    if n < WARN_FRAMES:
        warn.append(
            f"only {n} frames: the reconstruction sees few light positions (about 900 over a "
            "30 s sweep is the paper's capture)"
        )
    clip = scan.tiles_clipped > 0.02
    lamb = scan.lambertian
    lit = np.ones(n, bool)
    lit[cap.light_off_frame] = False
    if clip[lamb, lit].mean() > 0.02:
        warn.append(
            f"the Lambertian tile is clipped in {100 * clip[lamb, lit].mean():.0f} % of the "
            "frames: calibration (Eq. 5) fails there; lower the exposure or the light"
        )
    spec = [j for j, r in enumerate(scan.roles) if r == "specular"]
    much = [scan.names[j] for j in spec if clip[j, lit].mean() > 0.1]
    if spec and len(much) > 0.5 * len(spec):
        warn.append(
            f"most of the chart is saturated: {len(much)} of {len(spec)} reference tiles are "
            "clipped in more than 10 % of the frames"
        )
    white = _clipped_white(scan, lit)
    if white is not None:
        warn.append(white)
    if fit is not None and fit.moved:
        warn.append(
            f"the camera moved: the markers shift by up to {np.nanmax(fit.drift_px):.1f} px "
            "between frames (it must stay fixed)"
        )
    cut_tiles, cut_target, spec_target = [], 0, 0
    for p in cap.passes:
        fr = np.array(
            [f for f in range(p.first_frame, p.last_frame + 1) if f != cap.light_off_frame]
        )
        for j in spec:
            if _cut_off(_ratio(scan, j, fr, cap.light_off_frame)):
                cut_tiles.append(scan.names[j])
        for g in range(scan.target.shape[0]):
            c = _cut_off(_ratio(scan, scan.target[g].astype(np.float64), fr, cap.light_off_frame))
            spec_target += c is not None
            cut_target += bool(c)
    if spec_target and cut_target > 0.1 * spec_target:
        warn.append(
            f"the light never reaches the mirror direction of part of the target: "
            f"{cut_target} of {spec_target} glossy target patches peak at a pass's first or "
            "last frames (start the sweep further out, or carry it further)"
        )
    if cut_tiles:
        warn.append(
            "the highlight of some chart tiles is cut off by the sweep's ends: "
            + ", ".join(sorted(set(cut_tiles)))
        )
    tiles = {
        scan.names[j]: {"clipped_frames": int(clip[j, lit].sum())} for j in range(len(scan.names))
    }
    return warn, tiles


def _response_check(scan: Any, chart: Any, cap: Any, warn: list[str]) -> dict[str, Any]:
    """The response estimated from the tiles; a warning when it contradicts the declared one."""
    from .response_estimate import estimate_response

    lit = np.array([f for f in range(scan.n_frames) if f != cap.light_off_frame])
    try:
        est = estimate_response(scan, chart, frames=lit)
    except InputError as e:
        return {"error": e.problem}
    r = cap.camera_response
    if r.type == "gamma" and abs(est.gamma / r.gamma - 1) > 0.1:
        warn.append(
            f"the frames fit a gamma of {est.gamma:.2f}, the capture declares {r.gamma:g} "
            "(camera_response): check the camera's response"
        )
    elif r.type == "srgb" and est.rms_srgb > 1.5 * est.rms_gamma:
        warn.append(
            f"the frames fit a pure gamma of {est.gamma:.2f} better than sRGB: consider "
            f'"camera_response": {{"type": "gamma", "gamma": {est.gamma:.2f}}}'
        )
    return est.to_dict()


def _plot(path: Path, scan: Any, cap: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    off = cap.light_off_frame
    n = scan.n_frames
    t = np.arange(n)
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    lv = scan.level()
    ax[0].plot(t, lv, color="k", lw=1, label=f"{scan.names[scan.lambertian]} (linear level)")
    ax[0].plot(t, scan.tiles_clipped[scan.lambertian], color="r", lw=1, label="clipped fraction")
    ax[0].axvline(off, color="b", ls=":", lw=1, label="light-off frame")
    ax[0].set_ylabel("Lambertian tile")
    ax[0].legend(fontsize=7, loc="upper right")
    fr = np.array([f for f in range(n) if f != off])
    spec = [j for j, r in enumerate(scan.roles) if r == "specular"]
    peaks = [float(np.nanmax(_ratio(scan, j, fr, off))) for j in spec]
    for j in [spec[k] for k in np.argsort(peaks)[::-1][:5]]:
        ax[1].plot(fr, _ratio(scan, j, fr, off), lw=1, label=scan.names[j])
    ax[1].set_ylabel("tile / Lambertian (Eq. 5)")
    ax[1].legend(fontsize=7, loc="upper right")
    im = ax[2].imshow(
        scan.tiles_clipped,
        aspect="auto",
        interpolation="nearest",
        cmap="magma",
        vmin=0,
        vmax=1,
        extent=(-0.5, n - 0.5, len(scan.names), 0),
    )
    ax[2].set_ylabel("tile (chart order)")
    ax[2].set_xlabel("frame")
    fig.colorbar(im, ax=ax[2], label="clipped fraction")
    for p in cap.passes:
        for a in ax[:2]:
            a.axvspan(p.first_frame, p.last_frame, color="0.9", zorder=-1)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def inspect_capture(
    capture: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    progress: bool = False,
) -> InspectReport:
    """Write a capture's preview, sequence plots and warnings to the folder ``out``.

    Parameters
    ----------
    capture
        Capture folder, ``capture.json`` or video file.
    out
        Folder to write (atomically).

    Raises
    ------
    InputError
        The capture cannot be read, or its markers were not found (after writing the preview
        and the report).
    """
    from ..chart.spec import load_chart
    from .autodetect import (
        _finite,
        _is_video,
        capture_from_video,
        find_light_off,
        infer_passes,
        scan_capture,
    )
    from .frames import open_frames
    from .spec import capture_to_dict, load_capture

    p = Path(capture)
    if _is_video(p):
        cap, chart = capture_from_video(p)
    else:
        cap = load_capture(p)
        chart = load_chart(cap.chart_spec)
    src = open_frames(cap)
    n = len(src)
    layout = marker_layout(chart)
    fit = None
    if layout.markers:
        det = detect_markers(src, layout, response=cap.camera_response)
        fit = fit_markers(det, layout, chart.size_mm, cap.target_size_mm)
    if cap.chart_corners_px is None and fit is not None:
        cap.chart_corners_px = fit.chart_corners_px
    if cap.target_corners_px is None and fit is not None:
        cap.target_corners_px = fit.target_corners_px
    markers = (
        {}
        if fit is None
        else {
            "found": fit.found,
            "missing": fit.missing,
            "rejected": fit.rejected,
            "residual_px": _finite(fit.residual_px),
            "max_drift_px": float(np.nanmax(fit.drift_px))
            if np.isfinite(fit.drift_px).any()
            else None,
        }
    )
    out = Path(out)
    if cap.chart_corners_px is None or cap.target_corners_px is None:
        err = InputError(
            f"the chart or the target could not be located: markers found {markers.get('found')}"
            f", missing {markers.get('missing')}",
            file=cap.path,
            field="chart.corners_px" if cap.chart_corners_px is None else "target.corners_px",
            hint=f"See {out / 'preview.png'}; give corners_px in capture.json or check the chart",
        )
        report = InspectReport(None, n, cap.light_off_frame, [], [str(err)], markers)
        with atomic_dir(out) as tmp:
            save_preview(tmp / "preview.png", src, cap, chart, fit, layout)
            write_json_atomic(tmp / "report.json", report.to_dict())
        raise err
    scan = scan_capture(cap, chart, src=src, progress=progress)
    off, dark = find_light_off(scan)
    if cap.light_off_frame is None:
        cap.light_off_frame = off
    if cap.passes is None:
        cap.passes = infer_passes(scan, cap.light_off_frame, dark)
    if not cap.passes:
        raise InputError(
            "no light pass found (no run of lit frames)", file=cap.path, field="passes"
        )
    warn, tiles = _warnings(scan, cap, n, fit)
    response = _response_check(scan, chart, cap, warn)
    report = InspectReport(
        out,
        n,
        cap.light_off_frame,
        [q.to_dict() for q in cap.passes],
        warn,
        markers,
        tiles,
        response,
    )
    best = int(
        np.nanargmax(np.where(scan.tiles_clipped[scan.lambertian] > 0.02, -np.inf, scan.level()))
    )
    with atomic_dir(out) as tmp:
        save_preview(tmp / "preview.png", src, cap, chart, fit, layout, frame=best)
        _plot(tmp / "sequences.png", scan, cap)
        write_json_atomic(tmp / "report.json", report.to_dict())
        write_json_atomic(tmp / "capture.json", capture_to_dict(cap, tmp))
    return report
