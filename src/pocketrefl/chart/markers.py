"""ArUco markers of the chart and the target card: OpenCV dictionaries and marker geometry.

A marker is ``{"id", "dictionary", "corners_mm"}`` (docs/formats.md, "## Chart"): its four outer
corners in OpenCV's order (the marker's own top-left, top-right, bottom-right, bottom-left as
printed) in a millimetre frame with x to the right and y down. The helpers here validate such
entries and give the black/white cells to print.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError

__all__ = [
    "DEFAULT_DICTIONARY",
    "dictionary_names",
    "dictionary",
    "marker_cells",
    "square_marker",
    "marker_corners",
    "convex_overlap",
    "disk_overlaps",
]

DEFAULT_DICTIONARY = "DICT_4X4_50"


def dictionary_names() -> list[str]:
    """Names of OpenCV's predefined ArUco dictionaries (``cv2.aruco.DICT_*``)."""
    import cv2

    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


def dictionary(name: str, *, file: Any = None, field: str = "dictionary"):
    """OpenCV's predefined dictionary ``name``; an unknown name lists the valid ones."""
    import cv2

    if not isinstance(name, str) or not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise InputError(
            "unknown ArUco dictionary",
            file=file,
            field=field,
            value=name,
            hint=f"Use one of OpenCV's: {', '.join(dictionary_names())}",
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def marker_cells(name: str, marker_id: int) -> NDArray[np.bool_]:
    """(n + 2, n + 2) cells of marker ``marker_id`` as printed, True = black, border included."""
    import cv2

    d = dictionary(name)
    n = int(d.markerSize) + 2
    img = cv2.aruco.generateImageMarker(d, int(marker_id), n, borderBits=1)
    return img < 128


def square_marker(
    marker_id: int, x0: float, y0: float, side: float, name: str = DEFAULT_DICTIONARY
):
    """A marker entry with its top-left outer corner at (x0, y0), axis-aligned, printed upright."""
    c = [[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]
    return {
        "id": int(marker_id),
        "dictionary": name,
        "corners_mm": [[round(float(x), 6), round(float(y), 6)] for x, y in c],
    }


def _signed_area(p: NDArray[np.float64]) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def marker_corners(m: Any, *, file: Any, field: str, ids: dict[Any, str]) -> NDArray[np.float64]:
    """Validate one marker entry; return its (4, 2) corners. ``ids`` maps seen ids to fields."""
    if not isinstance(m, dict):
        raise InputError("a marker must be a JSON object", file=file, field=field, value=m)
    mid = m.get("id")
    if isinstance(mid, bool) or not isinstance(mid, int) or mid < 0:
        raise InputError(
            "a marker needs an integer 'id' >= 0", file=file, field=f"{field}.id", value=mid
        )
    if mid in ids:
        raise InputError(
            f"duplicate marker id (also {ids[mid]})",
            file=file,
            field=f"{field}.id",
            value=mid,
            hint="Marker ids must be unique across the chart and the target card",
        )
    ids[mid] = field
    name = m.get("dictionary")
    size = dictionary(name, file=file, field=f"{field}.dictionary").bytesList.shape[0]
    if mid >= size:
        raise InputError(
            f"{name} has ids 0..{size - 1} only",
            file=file,
            field=f"{field}.id",
            value=mid,
            hint="Pick a smaller id or a larger dictionary",
        )
    raw = m.get("corners_mm")
    try:
        c = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        c = np.zeros(0)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise InputError(
            "corners_mm must be 4 finite [x, y] points",
            file=file,
            field=f"{field}.corners_mm",
            value=raw,
        )
    e = np.roll(c, -1, axis=0) - c
    turns = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if not (_signed_area(c) > 0 and np.all(turns > 0)):
        raise InputError(
            "corners_mm must be a convex quadrilateral in OpenCV's order",
            file=file,
            field=f"{field}.corners_mm",
            value=raw,
            hint="Give the top-left, top-right, bottom-right, bottom-left corners as printed "
            "(x to the right, y down)",
        )
    return c


def _rect(r: NDArray[np.float64]) -> NDArray[np.float64]:
    x0, y0, x1, y1 = (float(v) for v in r)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def convex_overlap(p: Any, q: Any, *, tol: float = 1e-9) -> bool:
    """Whether two convex polygons ((n, 2) vertices, or [x0, y0, x1, y1] rectangles) overlap.

    Separating-axis test: touching edges do not count as overlap.
    """
    polys = [
        _rect(np.asarray(a, float)) if np.ndim(a) == 1 else np.asarray(a, float) for a in (p, q)
    ]
    for poly in polys:
        e = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.stack([-e[:, 1], e[:, 0]], axis=1):
            a = polys[0] @ (nx, ny)
            b = polys[1] @ (nx, ny)
            scale = tol * max(1.0, float(np.hypot(nx, ny)))
            if a.max() <= b.min() + scale or b.max() <= a.min() + scale:
                return False
    return True


def disk_overlaps(centre: Any, radius: float, poly: Any) -> bool:
    """Whether the disk (centre, radius) overlaps the convex polygon ``poly`` ((n, 2))."""
    c = np.asarray(centre, float)
    P = np.asarray(poly, float)
    e = np.roll(P, -1, axis=0) - P
    rel = c - P
    cross = e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]
    if np.all(cross >= 0) or np.all(cross <= 0):
        return True  # the centre is inside
    t = np.clip(np.sum(rel * e, axis=1) / np.sum(e * e, axis=1), 0.0, 1.0)
    dist = np.linalg.norm(rel - t[:, None] * e, axis=1)
    return bool(np.min(dist) < radius)
