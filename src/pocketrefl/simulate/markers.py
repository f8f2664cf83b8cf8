"""Printed ArUco markers in the simulated scene: black and white cells as Lambertian albedo.

The chart file may carry ``markers`` (on the chart card, corners in the chart's mm frame) and a
``target_card`` with its own ``markers`` (corners in the target's mm frame); see
``docs/formats.md`` ("## Chart"). Each marker is printed as OpenCV draws it
(``cv2.aruco.generateImageMarker`` with a one-cell black border), inside a white quiet zone
one cell wide (the paper of the card around it), so a detector finds its outer border.

Pixels are antialiased: every pixel that sees part of a marker's patch is supersampled
``SUPERSAMPLE`` × ``SUPERSAMPLE`` times on the plane, and its albedo (the mean of the samples;
samples beside the patch see the dark base) is rounded to one of ``N_LEVELS`` grey Lambertian
rows of the scene's material table. A marker is flat paper: only the Lambertian part of the
light's integral shades it, as any base pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..capture.markers import marker_layout
from ..chart.markers import dictionary as chart_dictionary
from ..chart.markers import marker_cells as black_cells

__all__ = [
    "MarkerLayer",
    "PrintedMarker",
    "marker_cells",
    "WHITE_ALBEDO",
    "BLACK_ALBEDO",
    "N_LEVELS",
    "SUPERSAMPLE",
]

#: Albedo of the white paper and of the black ink.
WHITE_ALBEDO = 0.85
BLACK_ALBEDO = 0.03
#: Grey levels of the material table (albedo k / (N_LEVELS - 1) * WHITE_ALBEDO).
N_LEVELS = 65
#: Samples per pixel side for the antialiased coverage.
SUPERSAMPLE = 4


def marker_cells(dictionary: str, marker_id: int) -> NDArray[np.bool_]:
    """The ``(n + 2, n + 2)`` cells of an ArUco marker with its black border (True = white).

    Parameters
    ----------
    dictionary
        Name of an OpenCV predefined dictionary, e.g. ``"DICT_4X4_50"``.
    marker_id
        The marker's id in that dictionary.
    """
    size = int(chart_dictionary(dictionary, field="markers[].dictionary").bytesList.shape[0])
    if not (isinstance(marker_id, (int, np.integer)) and 0 <= marker_id < size):
        raise InputError(
            f"marker id is not in {dictionary} (0 … {size - 1})",
            field="markers[].id",
            value=marker_id,
        )
    return ~black_cells(dictionary, int(marker_id))


@dataclass
class PrintedMarker:
    """One printed marker: its cells and the plane → unit-square homography.

    ``to_unit`` maps world XY (mm) to the marker's own square, (0, 0) at its printed top-left
    corner and (1, 1) at its bottom-right one.
    """

    marker_id: int
    cells: NDArray[np.bool_]
    corners_world: NDArray[np.float64]
    to_unit: NDArray[np.float64]

    @property
    def quiet(self) -> float:
        """Width of the white quiet zone in unit-square units (one cell)."""
        return 1.0 / self.cells.shape[0]

    def patch_world(self) -> NDArray[np.float64]:
        """(4, 2) world corners of the marker with its quiet zone."""
        q = self.quiet
        unit = np.array([[-q, -q], [1 + q, -q], [1 + q, 1 + q], [-q, 1 + q]])
        H = np.linalg.inv(self.to_unit)
        p = np.c_[unit, np.ones(4)] @ H.T
        return p[:, :2] / p[:, 2:]

    def albedo(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Albedo at world points ``(N, 2)``; NaN outside the marker and its quiet zone."""
        p = np.c_[xy, np.ones(len(xy))] @ self.to_unit.T
        u, v = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        q = self.quiet
        out = np.full(len(xy), np.nan)
        patch = (u >= -q) & (u < 1 + q) & (v >= -q) & (v < 1 + q)
        out[patch] = WHITE_ALBEDO
        k = self.cells.shape[0]
        inside = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
        col = np.clip((u[inside] * k).astype(np.int64), 0, k - 1)
        row = np.clip((v[inside] * k).astype(np.int64), 0, k - 1)
        out[inside] = np.where(self.cells[row, col], WHITE_ALBEDO, BLACK_ALBEDO)
        return out


def _printed(spec: Any, origin: NDArray[np.float64]) -> PrintedMarker:
    unit = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], np.float32)
    world = np.asarray(spec.corners_mm, np.float64) + origin[None, :]
    H = cv2.getPerspectiveTransform(world.astype(np.float32), unit).astype(np.float64)
    return PrintedMarker(spec.id, marker_cells(spec.dictionary, spec.id), world, H)


class MarkerLayer:
    """Every printed marker of a scene, and the pixels they cover in a camera's view.

    Parameters
    ----------
    markers
        The printed markers (world coordinates).
    """

    def __init__(self, markers: list[PrintedMarker]) -> None:
        self.markers = markers
        self.levels = np.linspace(0.0, WHITE_ALBEDO, N_LEVELS)

    @classmethod
    def from_chart(
        cls, chart: Any, chart_origin: NDArray[np.float64], target_origin: NDArray[np.float64]
    ) -> MarkerLayer | None:
        """The markers of ``chart.markers`` and ``target_card.markers``; ``None`` if none.

        ``chart_origin`` / ``target_origin`` are the world XY of the chart's and the target's
        (0, 0) corners (the target frame's origin is the card window's top-left corner).
        """
        origin = {
            "chart": np.asarray(chart_origin, float),
            "target": np.asarray(target_origin, float),
        }
        found = [_printed(m, origin[m.surface]) for m in marker_layout(chart).markers]
        return cls(found) if found else None

    def albedo(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Albedo at world points ``(N, 2)``; NaN outside every marker patch."""
        out = np.full(len(xy), np.nan)
        for m in self.markers:
            a = m.albedo(xy)
            hit = np.isfinite(a)
            out[hit] = a[hit]
        return out

    def overlay(
        self, mat: NDArray[np.int64], camera: Any, first_row: int, base_albedo: float
    ) -> NDArray[np.int64]:
        """``mat`` (the material row of every pixel) with the marker pixels replaced.

        A pixel is replaced when its centre sees a marker patch, or when it sees the base and
        part of a patch; its row is the grey level nearest the mean albedo of its
        ``SUPERSAMPLE²`` plane samples (base albedo where a sample misses every patch).
        """
        mat = np.array(mat, dtype=np.int64, copy=True)
        cand = self._candidates(camera)
        if cand.size == 0:
            return mat
        row, col = np.divmod(cand, camera.width)
        s = SUPERSAMPLE
        off = (np.arange(s) + 0.5) / s
        ox, oy = np.meshgrid(off, off)
        px = np.stack(
            [col[:, None] + ox.ravel()[None, :], row[:, None] + oy.ravel()[None, :]], axis=-1
        ).reshape(-1, 2)
        pts = camera.intersect_plane(px)[:, :2]
        a = self.albedo(np.nan_to_num(pts, nan=1e12)).reshape(len(cand), s * s)
        covered = np.isfinite(a)
        centre = self.albedo(
            np.nan_to_num(camera.intersect_plane(np.c_[col + 0.5, row + 0.5])[:, :2], nan=1e12)
        )
        use = np.isfinite(centre) | (covered.any(axis=1) & (mat[cand] == 0))
        alb = np.where(covered, a, base_albedo).mean(axis=1)
        level = np.rint(alb / WHITE_ALBEDO * (N_LEVELS - 1)).astype(np.int64)
        mat[cand[use]] = first_row + np.clip(level[use], 0, N_LEVELS - 1)
        return mat

    def _candidates(self, camera: Any) -> NDArray[np.int64]:
        """Flat indices of the pixels whose square may overlap a marker patch."""
        out = []
        for m in self.markers:
            w = m.patch_world()
            try:
                p = camera.project(np.c_[w, np.zeros(4)])
            except InputError:  # behind the camera: not seen
                continue
            c0 = int(max(np.floor(p[:, 0].min()) - 1, 0))
            c1 = int(min(np.ceil(p[:, 0].max()) + 1, camera.width))
            r0 = int(max(np.floor(p[:, 1].min()) - 1, 0))
            r1 = int(min(np.ceil(p[:, 1].max()) + 1, camera.height))
            if c1 <= c0 or r1 <= r0:
                continue
            rr, cc = np.mgrid[r0:r1, c0:c1]
            out.append((rr * camera.width + cc).ravel())
        if not out:
            return np.zeros(0, np.int64)
        return np.unique(np.concatenate(out))


def example_layout(
    chart: Any,
    target_size_mm: tuple[float, float] = (100.0, 100.0),
    *,
    size_mm: float = 14.0,
    margin_mm: float = 2.5,
    dictionary: str = "DICT_4X4_50",
) -> Any:
    """A copy of ``chart`` with four markers on its card and four on a target card.

    The chart's card grows by a band of ``size_mm + 2 margin_mm`` above and below its tiles
    (the tiles move down by one band), holding two markers each at the left and right ends;
    the target card's four markers lie above and below the window (target frame y < 0 and
    y > H). Ids 0–3 are on the chart, 4–7 on the target card. For simulations and tests of
    marker detection with a chart file that has no markers of its own.
    """
    from ..chart.spec import chart_from_dict

    s, m = float(size_mm), float(margin_mm)
    band = s + 2 * m

    def square(x0: float, y0: float) -> list[list[float]]:
        return [[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]]

    def four(w: float, ys: tuple[float, float], first: int) -> list[dict[str, Any]]:
        xs = (m, w - m - s)
        pos = [(xs[0], ys[0]), (xs[1], ys[0]), (xs[1], ys[1]), (xs[0], ys[1])]
        return [
            {"id": first + k, "dictionary": dictionary, "corners_mm": square(x, y)}
            for k, (x, y) in enumerate(pos)
        ]

    d = chart.to_dict()
    cw, ch = (float(v) for v in chart.size_mm)
    tw, th = (float(v) for v in target_size_mm)
    for t in d["tiles"]:
        x0, y0, x1, y1 = t["rect_mm"]
        t["rect_mm"] = [x0, y0 + band, x1, y1 + band]
    for c in d.get("caps", []):
        c["center_mm"] = [c["center_mm"][0], c["center_mm"][1] + band]
    d["size_mm"] = [cw, ch + 2 * band]
    d["markers"] = four(cw, (m, ch + band + m), 0)
    d["target_card"] = {"window_mm": [tw, th], "markers": four(tw, (-m - s, th + m), 4)}
    d["name"] = f"{d.get('name', 'chart')}+markers"
    base = None if chart.path is None else chart.path.parent
    return chart_from_dict(d, file=chart.path, base=base)
