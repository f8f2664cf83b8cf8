"""Where things go on the printed chart and on the target card (millimetres, x right, y down).

The chart: a grid of square tiles (the default chart's: 6 columns, pitch 85/6 × 13.75 mm, 12 mm
tiles), between two marker strips of :data:`STRIP_MM` along its top and bottom edges. Markers
sit in the strips' corners (and the middle of the bottom one), :data:`MARGIN_MM` from the card's
edges; the top strip carries the scale bar. With 24 tiles this is the default chart: 85 × 75 mm.

The target card: a frame around a W × H window (the target's own frame: the window's top-left
corner is its origin), with marker strips above and below the window and a thin border along
the sides (the chart lies beside the target along x, so the sides are kept narrow).
"""

from __future__ import annotations

import math
from typing import Any

from .markers import DEFAULT_DICTIONARY, square_marker

__all__ = [
    "COLUMNS",
    "PITCH_MM",
    "TILE_MM",
    "STRIP_MM",
    "MARGIN_MM",
    "CHART_MARKER_MM",
    "CARD_MARKER_MM",
    "grid_cells",
    "chart_size",
    "lambertian_cell",
    "chart_markers",
    "target_card",
]

COLUMNS = 6
PITCH_MM = (85.0 / 6.0, 13.75)
TILE_MM = 12.0
#: Height of the marker strips above and below the tile grid.
STRIP_MM = 10.0
#: White margin between a marker and the card's edge (and the window's).
MARGIN_MM = 1.5
CHART_MARKER_MM = 8.0
CARD_MARKER_MM = 10.0
#: Width of the target card's border along the window's sides (no markers there).
CARD_SIDE_MM = 3.0


def _rows(n_tiles: int, columns: int) -> int:
    return max(1, math.ceil(n_tiles / columns))


def chart_size(n_tiles: int, columns: int = COLUMNS) -> tuple[float, float]:
    """Card size (W, H) in mm of a chart of ``n_tiles`` tiles."""
    cols = min(columns, n_tiles)
    return (
        round(cols * PITCH_MM[0], 3),
        round(_rows(n_tiles, columns) * PITCH_MM[1] + 2 * STRIP_MM, 3),
    )


def grid_cells(n_tiles: int, columns: int = COLUMNS) -> list[list[float]]:
    """Tile rectangles [x0, y0, x1, y1], row by row, each centred in its grid cell."""
    px, py = PITCH_MM
    cells = []
    for i in range(n_tiles):
        r, c = divmod(i, columns)
        x0 = c * px + (px - TILE_MM) / 2
        y0 = STRIP_MM + r * py + (py - TILE_MM) / 2
        cells.append([round(x0, 3), round(y0, 3), round(x0 + TILE_MM, 3), round(y0 + TILE_MM, 3)])
    return cells


def lambertian_cell(n_tiles: int, columns: int = COLUMNS) -> int:
    """The diffuse standard's cell: first column (nearest the target), second row if any."""
    return columns if n_tiles > columns else 0


def chart_markers(size_mm: Any, *, first_id: int = 0, dictionary: str = DEFAULT_DICTIONARY):
    """Markers in the chart's strips: four corners, then the middle of the bottom strip."""
    w, h = (float(v) for v in size_mm)
    s, m = CHART_MARKER_MM, MARGIN_MM
    spots = [
        (m, m),
        (w - m - s, m),
        (w - m - s, h - m - s),
        (m, h - m - s),
        ((w - s) / 2, h - m - s),
    ]
    return [square_marker(first_id + i, x, y, s, dictionary) for i, (x, y) in enumerate(spots)]


def target_card(
    window_mm: Any = (100.0, 100.0), *, first_id: int = 5, dictionary: str = DEFAULT_DICTIONARY
) -> dict[str, Any]:
    """A ``target_card`` entry: window, outline and six markers (three above, three below)."""
    w, h = (float(v) for v in window_mm)
    s, m = CARD_MARKER_MM, MARGIN_MM
    top, bottom = -m - s, h + m
    xs = (0.0, (w - s) / 2, w - s)
    spots = [(x, top) for x in xs] + [(x, bottom) for x in xs]
    strip = 2 * m + s
    return {
        "window_mm": [w, h],
        "card_rect_mm": [-CARD_SIDE_MM, -strip, w + CARD_SIDE_MM, h + strip],
        "markers": [
            square_marker(first_id + i, x, y, s, dictionary) for i, (x, y) in enumerate(spots)
        ],
    }
