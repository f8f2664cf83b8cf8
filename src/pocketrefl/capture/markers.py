"""ArUco markers of the chart and the target card: detection over many frames, homographies.

The marker layout is the chart file's (``docs/formats.md``, "## Chart"): ``markers`` on the
chart card (corners in the chart's mm frame) and ``target_card.markers`` around the target's
window (corners in the target's mm frame), each ``{"id", "dictionary", "corners_mm"}`` with the
corners in OpenCV's order (the printed marker's top-left, top-right, bottom-right,
bottom-left). :func:`marker_layout` reads only those fields.

:func:`detect_markers` runs ``cv2.aruco.ArucoDetector`` (sub-pixel corner refinement) on many
frames of the capture spread over its length; small frames are upsampled first so that a
marker's cells span a few pixels. A marker seen through a mirror (a front camera's mirrored
video, or the simulator, whose world is the mirror image of the printed card: see
``docs/capture.md``) is found in the horizontally flipped frame; its corners still correspond
to ``corners_mm`` one to one. :func:`fit_markers` then

1. drops, per marker, the frames whose corners lie more than ``OUTLIER_PX`` (or 4 robust
   standard deviations) from the per-corner median over frames, and averages the rest;
2. fits each surface's homography (mm → px) to all its markers' corners by least squares
   (RANSAC first when it has 5 or more markers, dropping a marker that disagrees: with
   4, any one of them fits some homography exactly);
3. checks that the camera did not move: the median corner displacement of each frame from the
   average position must stay under ``MOVE_PX``.

Image positions follow conventions.md: (0, 0) is the top-left corner of the top-left pixel.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..chart.markers import dictionary

__all__ = [
    "MarkerSpec",
    "MarkerLayout",
    "Detections",
    "MarkerFit",
    "marker_layout",
    "detect_in_image",
    "detect_markers",
    "refine_corners",
    "fit_markers",
    "DETECT_FRAMES",
    "OUTLIER_PX",
    "MOVE_PX",
]

DETECT_FRAMES = 30
"""Frames examined for markers, spread evenly over the capture."""
OUTLIER_PX = 1.5
"""A frame's detection of a marker is an outlier beyond this distance from the median (px)."""
MOVE_PX = 1.5
"""The camera moved when frames' markers shift by more than this from their average (px)."""
MIN_DETECT_PX = 900
"""Frames are upsampled until their longer side has at least this many pixels for detection."""
MAX_RETRY_PIXELS = 2_500_000
"""The second, larger upsampling is tried only up to this many pixels (it is slow beyond)."""
_UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


@dataclass
class MarkerSpec:
    """One printed marker: its id, dictionary, surface (``"chart"`` / ``"target"``), corners."""

    id: int
    dictionary: str
    surface: str
    corners_mm: NDArray[np.float64]


@dataclass
class MarkerLayout:
    """The markers of a chart file and the target card's window (``None`` without a card)."""

    markers: list[MarkerSpec]
    window_mm: NDArray[np.float64] | None = None

    def on(self, surface: str) -> list[MarkerSpec]:
        return [m for m in self.markers if m.surface == surface]

    @property
    def ids(self) -> list[int]:
        return [m.id for m in self.markers]

    @property
    def dictionaries(self) -> list[str]:
        return sorted({m.dictionary for m in self.markers})


def _specs(entries: Any, surface: str) -> list[MarkerSpec]:
    return [
        MarkerSpec(int(m["id"]), str(m["dictionary"]), surface, np.asarray(m["corners_mm"], float))
        for m in entries or []
    ]


def marker_layout(chart: Any) -> MarkerLayout:
    """The marker layout of a chart (``markers``, ``target_card``); empty when it has none.

    Reads only those contract fields; :func:`pocketrefl.chart.load_chart` has validated them
    (known dictionary, four corners, unique ids, clear of the tiles and of the window).
    """
    d = chart.to_dict()
    card = d.get("target_card") or {}
    found = _specs(d.get("markers"), "chart") + _specs(card.get("markers"), "target")
    w = card.get("window_mm")
    return MarkerLayout(found, None if w is None else np.asarray(w, np.float64))


def _detector(name: str) -> Any:
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(dictionary(name), p)


def _grey(img: NDArray[Any]) -> NDArray[np.uint8]:
    """8-bit grey of an RGB code-value frame, stretched to its 99.5th percentile."""
    g = img.astype(np.float32).mean(axis=2)
    top = float(np.percentile(g, 99.5))
    if top <= 0:
        return np.zeros(g.shape, np.uint8)
    return np.clip(g * (255.0 / top), 0, 255).astype(np.uint8)


def _linear_grey(img: NDArray[Any], lut: NDArray[np.float32]) -> NDArray[np.float32]:
    """Mean linear value of the three channels, scaled to 0 … 255."""
    lin = lut[img, np.arange(3)]
    return np.ascontiguousarray(lin.mean(axis=2) * 255.0, dtype=np.float32)


def detect_in_image(
    img: NDArray[Any],
    dictionaries: Iterable[str],
    *,
    scale: int | None = None,
    wanted: Iterable[int] | None = None,
    views: tuple[bool, ...] = (False, True),
    lut: NDArray[np.float32] | None = None,
) -> dict[int, tuple[NDArray[np.float64], bool]]:
    """Markers found in one RGB frame: ``{id: ((4, 2) corners px, mirrored)}``.

    Corners are in OpenCV's order of the printed marker, in this project's pixel convention,
    refined by :func:`refine_corners` on the frame itself; ``mirrored`` is True for a marker
    found in the horizontally flipped frame. ``scale`` is the upsampling factor (default:
    enough for a longer side of ``MIN_DETECT_PX``). The frame is searched in each of ``views``
    (False: as it is, True: mirrored), at ``scale`` and then at the next larger factor (small
    markers come and go with it; only up to ``MAX_RETRY_PIXELS``); with ``wanted`` ids the
    search stops as soon as all of them are found. ``lut`` (``(max_code + 1, 3)``, the camera
    response) linearizes the frame for the corner refinement: an edge is halfway between black
    and white in *linear* light.
    """
    g = _grey(img)
    gf = g.astype(np.float32) if lut is None else _linear_grey(img, lut)
    h, w = g.shape
    s0 = max(1, math.ceil(MIN_DETECT_PX / max(h, w))) if scale is None else int(scale)
    want = None if wanted is None else set(wanted)
    out: dict[int, tuple[NDArray[np.float64], bool]] = {}
    big = None
    for s, mirrored in [(s, m) for s in (s0, s0 + 1) for m in views]:
        if want is not None and want <= set(out):
            break
        if s > s0 and (want is None or h * w * s * s > MAX_RETRY_PIXELS):
            break
        if big is None or big.shape[0] != h * s:
            big = cv2.resize(g, (w * s, h * s), interpolation=cv2.INTER_CUBIC) if s > 1 else g
        im = cv2.flip(big, 1) if mirrored else big
        for name in dictionaries:
            det = _detector(name)
            corners, ids, _ = det.detectMarkers(im)
            if ids is None:
                continue
            cells = int(det.getDictionary().markerSize) + 2
            for c, i in zip(corners, ids.ravel(), strict=True):
                if int(i) in out:
                    continue
                p = (np.asarray(c, np.float64).reshape(4, 2) + 0.5) / s  # pixel corners
                if mirrored:
                    p[:, 0] = w - p[:, 0]
                out[int(i)] = (refine_corners(gf, p, cells), mirrored)
    return out


def _edge_points(
    g: NDArray[np.float32],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    out: NDArray[Any],
    half: float,
    n: int = 24,
) -> NDArray[np.float64]:
    """Sub-pixel points of the dark-to-bright edge near the side ``a``–``b`` of a marker.

    Intensity profiles are sampled across the side (bilinear, ``half`` px either way, along
    the outward normal ``out``) at ``n`` places away from the corners; each gives the point
    where the profile crosses halfway between its darkest and brightest samples.
    """
    u = np.linspace(-half, half, 33)
    t = np.linspace(0.2, 0.8, n)
    q = a[None, :] + t[:, None] * (b - a)[None, :]
    pts = q[:, None, :] + u[None, :, None] * out[None, None, :]  # (n, 33, 2), pixel corners
    mx = (pts[..., 0] - 0.5).astype(np.float32)
    my = (pts[..., 1] - 0.5).astype(np.float32)
    prof = cv2.remap(g, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    found = []
    for k in range(n):
        p = prof[k].astype(np.float64)
        # plateaus: the black border inside, the white quiet zone outside (one cell wide:
        # beyond it the card or the table may be dark again, so no plain mean of the side)
        lo, hi = np.sort(p[: len(p) // 2])[:3].mean(), np.sort(p[len(p) // 2 :])[-3:].mean()
        if hi - lo < 8.0:  # too little contrast to place the edge
            continue
        mid = 0.5 * (lo + hi)
        above = np.flatnonzero(p >= mid)
        if above.size == 0 or above[0] == 0:
            continue
        j = int(above[0])
        f = (mid - p[j - 1]) / (p[j] - p[j - 1]) if p[j] != p[j - 1] else 0.5
        found.append(q[k] + (u[j - 1] + f * (u[j] - u[j - 1])) * out)
    return np.array(found)


def refine_corners(
    g: NDArray[np.float32], corners: NDArray[np.float64], cells: int
) -> NDArray[np.float64]:
    """Corners of a marker's outer border from straight lines fitted to its four edges.

    A plane's straight edges stay straight in a pinhole image, so each side's sub-pixel edge
    points (:func:`_edge_points`) are fitted with a line (total least squares) and adjacent
    lines intersected. ``cells`` is the marker's width in cells, border included (the profile
    reaches 0.8 of a cell either side). Corners whose edges have too few points are kept.
    """
    c = np.asarray(corners, np.float64)
    centre = c.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        nrm = np.array([d[1], -d[0]])
        if np.dot(nrm, 0.5 * (a + b) - centre) < 0:
            nrm = -nrm
        half = 0.8 * np.linalg.norm(b - a) / cells
        pts = _edge_points(g, a, b, nrm, max(half, 1.0))
        if len(pts) < 6:
            return c
        m = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - m)
        lines.append((m, vt[0]))
    out = np.empty_like(c)
    for k in range(4):
        (p0, d0), (p1, d1) = lines[(k - 1) % 4], lines[k]
        A = np.array([d0, -d1]).T
        if abs(np.linalg.det(A)) < 1e-9:
            return c
        s = np.linalg.solve(A, p1 - p0)
        out[k] = p0 + s[0] * d0
    if np.abs(out - c).max() > 2.0:  # the lines disagree with the detection: keep it
        return c
    return out


@dataclass
class Detections:
    """Markers found in each examined frame: ``found[frame] = {id: ((4, 2) px, mirrored)}``."""

    frames: list[int]
    found: dict[int, dict[int, tuple[NDArray[np.float64], bool]]]
    image_shape: tuple[int, int]

    def seen(self) -> dict[int, int]:
        """Marker id → number of frames it was found in."""
        n: dict[int, int] = {}
        for f in self.found.values():
            for i in f:
                n[i] = n.get(i, 0) + 1
        return n


def detect_markers(
    src: Any,
    layout: MarkerLayout,
    *,
    n_frames: int = DETECT_FRAMES,
    response: Any = "srgb",
    progress: bool = False,
) -> Detections:
    """Detect the layout's markers in ``n_frames`` frames spread evenly over ``src``.

    Parameters
    ----------
    src
        A :class:`~pocketrefl.capture.frames.FrameSource`.
    layout
        The chart's marker layout (:func:`marker_layout`).
    n_frames
        Frames examined (all of them if the capture is shorter).
    response
        The camera response (a name or a capture's ``camera_response``) that linearizes the
        frames for the corner refinement.
    """
    from .response import linearize_lut

    lut = linearize_lut(response, src.max_code)
    n = len(src)
    idx = sorted({int(round(v)) for v in np.linspace(0, n - 1, min(n_frames, n))})
    dicts = layout.dictionaries
    wanted = set(layout.ids)
    found: dict[int, dict[int, tuple[NDArray[np.float64], bool]]] = {}
    # the first frame tells whether the view is mirrored; the others search that way only
    first = detect_in_image(src.read(idx[0]), dicts, wanted=wanted, lut=lut)
    votes = [v[1] for k, v in first.items() if k in wanted]
    views = (sum(votes) > len(votes) / 2,) if votes else (False, True)

    def detect(i: int, img: NDArray[Any]) -> dict[int, tuple[NDArray[np.float64], bool]]:
        if i == idx[0]:
            return first
        return detect_in_image(img, dicts, wanted=wanted, views=views, lut=lut)

    for i, det in src.map(detect, idx):
        found[i] = {k: v for k, v in det.items() if k in wanted}
    return Detections(idx, found, (int(src.shape[0]), int(src.shape[1])))


@dataclass
class MarkerFit:
    """Homographies (mm → px) of the chart and the target found from their markers.

    Attributes
    ----------
    chart_homography, target_homography
        ``(3, 3)``; ``None`` for a surface whose markers were not found.
    chart_corners_px, target_corners_px
        ``(4, 2)`` image corners (0, 0), (W, 0), (W, H), (0, H) of each surface's mm frame.
    corners
        Marker id → ``(4, 2)`` averaged image corners of the inlier frames.
    found, missing
        Ids of the layout's markers that were / were not found (in enough frames).
    rejected
        Ids found but left out of a homography (they disagreed with the others).
    residual_px
        Per surface, the RMS distance of its markers' corners from the fitted homography.
    drift_px
        ``(F,)`` median distance of each examined frame's corners from their averages.
    mirrored
        The markers were seen mirrored (see the module docstring).
    """

    chart_homography: NDArray[np.float64] | None
    target_homography: NDArray[np.float64] | None
    chart_corners_px: NDArray[np.float64] | None
    target_corners_px: NDArray[np.float64] | None
    corners: dict[int, NDArray[np.float64]]
    found: list[int]
    missing: list[int]
    rejected: list[int]
    residual_px: dict[str, float]
    frames: list[int]
    drift_px: NDArray[np.float64]
    mirrored: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def moved(self) -> bool:
        """Whether the camera moved: more than a tenth of the frames drift beyond MOVE_PX."""
        d = self.drift_px[np.isfinite(self.drift_px)]
        return bool(d.size and np.mean(d > MOVE_PX) > 0.1)


def _robust_average(stack: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Mean of the inlier frames of ``(F, 4, 2)`` corner detections, and the inlier mask."""
    med = np.median(stack, axis=0)
    dev = np.linalg.norm(stack - med, axis=2).max(axis=1)
    mad = float(np.median(np.abs(dev - np.median(dev)))) * 1.4826
    keep = dev <= max(OUTLIER_PX, 4.0 * mad) if len(stack) > 2 else np.ones(len(stack), bool)
    keep &= dev <= 4 * OUTLIER_PX
    if not keep.any():
        keep = dev == dev.min()
    return stack[keep].mean(axis=0), keep


def _fit_surface(
    specs: list[MarkerSpec], corners: dict[int, NDArray[np.float64]]
) -> tuple[NDArray[np.float64] | None, list[int], float]:
    have = [m for m in specs if m.id in corners]
    if not have:
        return None, [], math.nan
    mm = np.concatenate([m.corners_mm for m in have]).astype(np.float64)
    px = np.concatenate([corners[m.id] for m in have]).astype(np.float64)
    rejected: list[int] = []
    if len(have) >= 5:  # 4 markers fit any homography: one misplaced cannot be told apart
        _, mask = cv2.findHomography(mm, px, cv2.RANSAC, 2.0)
        if mask is not None:
            per = mask.reshape(len(have), 4).all(axis=1)
            if per.sum() >= 2 and not per.all():
                rejected = [m.id for m, ok in zip(have, per, strict=True) if not ok]
                have = [m for m, ok in zip(have, per, strict=True) if ok]
                mm = np.concatenate([m.corners_mm for m in have])
                px = np.concatenate([corners[m.id] for m in have])
    H, _ = cv2.findHomography(mm, px, 0)
    if H is None:
        return None, rejected, math.nan
    p = np.c_[mm, np.ones(len(mm))] @ H.T
    res = float(np.sqrt(np.mean(np.sum((p[:, :2] / p[:, 2:] - px) ** 2, axis=1))))
    return H / H[2, 2], rejected, res


def _frame_corners(H: NDArray[np.float64], size_mm: NDArray[np.float64]) -> NDArray[np.float64]:
    w, h = (float(v) for v in size_mm)
    c = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], dtype=np.float64) @ H.T
    return c[:, :2] / c[:, 2:]


def fit_markers(
    det: Detections,
    layout: MarkerLayout,
    chart_size_mm: Any,
    target_size_mm: Any,
    *,
    min_frames: int = 3,
) -> MarkerFit:
    """Average each marker's detections and fit the chart's and the target's homographies.

    Parameters
    ----------
    det
        :func:`detect_markers`' result.
    layout
        The marker layout.
    chart_size_mm, target_size_mm
        ``(W, H)`` of the chart and of the target (the card's window).
    min_frames
        A marker counts as found when it was detected in at least this many frames (or in
        all of them, for fewer examined frames).
    """
    need = min(min_frames, len(det.frames))
    seen = det.seen()
    corners: dict[int, NDArray[np.float64]] = {}
    inl: dict[int, dict[int, bool]] = {}
    votes = [0, 0]
    for m in layout.markers:
        if seen.get(m.id, 0) < need:
            continue
        frames = [f for f in det.frames if m.id in det.found[f]]
        stack = np.stack([det.found[f][m.id][0] for f in frames])
        for f in frames:
            votes[int(det.found[f][m.id][1])] += 1
        corners[m.id], keep = _robust_average(stack)
        inl[m.id] = dict(zip(frames, keep.tolist(), strict=True))
    Hc, rej_c, res_c = _fit_surface(layout.on("chart"), corners)
    Ht, rej_t, res_t = _fit_surface(layout.on("target"), corners)
    drift = np.full(len(det.frames), np.nan)
    for k, f in enumerate(det.frames):
        d = [
            np.linalg.norm(det.found[f][i][0] - corners[i], axis=1).mean()
            for i in det.found[f]
            if i in corners
        ]
        if d:
            drift[k] = float(np.median(d))
    found = sorted(corners)
    return MarkerFit(
        chart_homography=Hc,
        target_homography=Ht,
        chart_corners_px=None if Hc is None else _frame_corners(Hc, np.asarray(chart_size_mm)),
        target_corners_px=None if Ht is None else _frame_corners(Ht, np.asarray(target_size_mm)),
        corners=corners,
        found=found,
        missing=sorted(set(layout.ids) - set(found)),
        rejected=rej_c + rej_t,
        residual_px={"chart": res_c, "target": res_t},
        frames=list(det.frames),
        drift_px=drift,
        mirrored=votes[1] > votes[0],
    )
