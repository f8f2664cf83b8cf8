"""Printable layouts of a chart and of its target card, at true scale (SVG and PDF).

Each sheet is the card plus a white page margin: the card's outline is a thin cut line, the
tiles are outlined and named (the real samples are glued over them), the diffuse standard's
area is shaded, the ArUco markers are drawn cell by cell from OpenCV's dictionaries at the
``corners_mm`` the chart file records, and a scale bar checks the printed size. Both files
come from one list of shapes in the card's millimetre frame: the SVG is written directly with
millimetre units (``width="…mm"``, a viewBox in mm), the PDF with matplotlib on a page of
exactly (W + 2 margin) × (H + 2 margin) mm (figure inches = mm / 25.4, nothing cropped).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_dir
from .layout import CHART_MARKER_MM, MARGIN_MM, STRIP_MM
from .markers import marker_cells
from .spec import Chart

__all__ = ["Sheet", "chart_sheet", "target_card_sheet", "write_svg", "write_pdf", "print_chart"]

FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"
PT_PER_MM = 72.0 / 25.4


@dataclass
class Sheet:
    """A page: its size (mm), the card's offset on it (mm) and shapes in the card's frame.

    ``polygons``: (vertices (n, 2), fill, stroke, stroke width); ``texts``: (x, y, size, text,
    anchor) with y the baseline; ``markers``: (id, list of (4, 2) black cells).
    """

    size_mm: tuple[float, float]
    offset_mm: tuple[float, float]
    polygons: list[tuple[NDArray[np.float64], str, str, float]] = field(default_factory=list)
    texts: list[tuple[float, float, float, str, str]] = field(default_factory=list)
    markers: list[tuple[int, list[NDArray[np.float64]]]] = field(default_factory=list)
    dashed: list[NDArray[np.float64]] = field(default_factory=list)

    def rect(self, r: Any, fill: str = "none", stroke: str = "none", width: float = 0.0) -> None:
        x0, y0, x1, y1 = (float(v) for v in r)
        self.polygons.append(
            (np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), fill, stroke, width)
        )

    def text(self, x: float, y: float, size: float, s: str, anchor: str = "middle") -> None:
        self.texts.append((float(x), float(y), float(size), s, anchor))


def _marker_shapes(m: dict[str, Any]) -> tuple[int, list[NDArray[np.float64]]]:
    """The black cells of a marker as quadrilaterals, mapped bilinearly onto its corners."""
    cells = marker_cells(m["dictionary"], m["id"])
    n = len(cells)
    c = np.asarray(m["corners_mm"], dtype=np.float64)

    def at(u: float, v: float) -> NDArray[np.float64]:  # u right, v down, in [0, 1]
        top = c[0] + u * (c[1] - c[0])
        bottom = c[3] + u * (c[2] - c[3])
        return top + v * (bottom - top)

    quads = []
    for r, col in zip(*np.nonzero(cells), strict=True):
        u0, u1, v0, v1 = col / n, (col + 1) / n, r / n, (r + 1) / n
        quads.append(np.array([at(u0, v0), at(u1, v0), at(u1, v1), at(u0, v1)]))
    return int(m["id"]), quads


def _scale_bar(sheet: Sheet, x0: float, y: float, length: float, step: float) -> None:
    """A bar of ``length`` mm with a tick every ``step`` mm, labels above, caption below."""
    sheet.rect([x0, y, x0 + length, y + 0.5], fill="black")
    for i in range(int(round(length / step)) + 1):
        x = x0 + i * step
        sheet.rect([x - 0.125, y - 1.2, x + 0.125, y], fill="black")
        sheet.text(x, y - 1.6, 1.3, f"{i * step:g}")
    sheet.text(x0 + length / 2, y + 2.1, 1.2, f"print at 100 %: this bar measures {length:g} mm")


def _tile_label(name: str, width: float = 11.0, size: float = 1.3) -> list[str]:
    """Split a tile name at hyphens into lines that fit the tile."""
    fit = max(4, int(width / (0.6 * size)))
    lines, line = [], ""
    for part in name.split("-"):
        piece = part if not line else f"{line}-{part}"
        if len(piece) <= fit:
            line = piece
        else:
            if line:
                lines.append(line + "-")
            line = part
    return [*lines, line]


def chart_sheet(chart: Chart, *, margin_mm: float = 10.0) -> Sheet:
    """The chart card: outline, tiles with names, diffuse-standard area, markers, scale bar."""
    w, h = (float(v) for v in chart.size_mm)
    sheet = Sheet((w + 2 * margin_mm, h + 2 * margin_mm), (margin_mm, margin_mm))
    sheet.rect([0, 0, w, h], stroke="#999999", width=0.15)
    for i, t in enumerate(chart.tiles):
        x0, y0, x1, y1 = (float(v) for v in t.rect_mm)
        cx = (x0 + x1) / 2
        if t.role == "lambertian":
            sheet.rect(t.rect_mm, fill="#dddddd", stroke="#555555", width=0.2)
            lines = ["DIFFUSE", "STANDARD", t.name]
        else:
            sheet.rect(t.rect_mm, stroke="#555555", width=0.2)
            lines = _tile_label(t.name, x1 - x0 - 1.0)
        sheet.text(x0 + 0.6, y0 + 1.6, 1.1, f"{i}", anchor="start")
        top = (y0 + y1) / 2 - 0.8 * (len(lines) - 1) + 0.45
        for k, line in enumerate(lines):
            sheet.text(cx, top + 1.6 * k, 1.3, line)
    sheet.markers = [_marker_shapes(m) for m in chart.markers]
    if chart.markers:
        bar = min(50.0, 10.0 * int((w - 2 * (MARGIN_MM + CHART_MARKER_MM) - 6.0) // 10))
        if bar >= 10 and h >= 2 * STRIP_MM:
            _scale_bar(sheet, (w - bar) / 2, 5.0, bar, 10.0)
            ids = ", ".join(str(m["id"]) for m in chart.markers)
            sheet.text(w / 4 + 3.0, h - 4.4, 1.3, f"pocketrefl chart {chart.name!r}")
            sheet.text(3 * w / 4 - 3.0, h - 4.4, 1.3, f"{w:g} x {h:g} mm, markers {ids}")
    return sheet


def target_card_sheet(chart: Chart, *, margin_mm: float = 10.0) -> Sheet:
    """The target card: outline, the window to cut out, markers, scale bar."""
    card = chart.target_card
    if not card:
        raise InputError(
            "the chart has no target_card",
            file=chart.path,
            field="target_card",
            hint="Make the chart with 'pocketrefl chart design', or add a target_card "
            "(docs/formats.md)",
        )
    ww, wh = (float(v) for v in card["window_mm"])
    corners = [np.asarray(m["corners_mm"], float) for m in card.get("markers", [])]
    pts = np.concatenate([[[0.0, 0.0], [ww, wh]], *corners]) if corners else None
    if card.get("card_rect_mm") is not None:
        x0, y0, x1, y1 = (float(v) for v in card["card_rect_mm"])
    else:
        lo, hi = pts.min(axis=0) - MARGIN_MM, pts.max(axis=0) + MARGIN_MM
        x0, y0, x1, y1 = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
    sheet = Sheet(
        (x1 - x0 + 2 * margin_mm, y1 - y0 + 2 * margin_mm), (margin_mm - x0, margin_mm - y0)
    )
    sheet.rect([x0, y0, x1, y1], stroke="#999999", width=0.15)
    win = np.array([[0.0, 0.0], [ww, 0.0], [ww, wh], [0.0, wh]])
    sheet.dashed.append(win)
    sheet.text(ww / 2, wh / 2 - 2.0, 3.0, "cut out this window")
    sheet.text(
        ww / 2, wh / 2 + 2.5, 2.2, f"{ww:g} x {wh:g} mm: the target's frame, origin top-left"
    )
    sheet.markers = [_marker_shapes(m) for m in card.get("markers", [])]
    ids = ", ".join(str(m["id"]) for m in card.get("markers", []))
    sheet.text(ww / 4 + 2.5, -5.5, 1.6, f"pocketrefl target card for chart {chart.name!r}")
    sheet.text(3 * ww / 4 - 2.5, -5.5, 1.6, f"markers {ids}")
    if y1 - wh >= 8.0 and ww >= 60.0:
        _scale_bar(sheet, ww / 4 - 12.5, wh + 6.0, 30.0, 10.0)
        sheet.text(3 * ww / 4 - 2.5, wh + 6.5, 1.6, "lay the sample under the window")
    return sheet


def _svg_points(p: NDArray[np.float64]) -> str:
    return " ".join(f"{x:.4f},{y:.4f}" for x, y in p)


def write_svg(sheet: Sheet, path: str | os.PathLike[str]) -> None:
    """Write ``sheet`` as an SVG whose user unit is 1 mm (width/height in mm)."""
    W, H = sheet.size_mm
    ox, oy = sheet.offset_mm
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{W:.4f}mm" height="{H:.4f}mm" '
        f'viewBox="0 0 {W:.4f} {H:.4f}">',
        f'<rect x="0" y="0" width="{W:.4f}" height="{H:.4f}" fill="white"/>',
        f'<g transform="translate({ox:.4f} {oy:.4f})">',
    ]
    for p, fill, stroke, width in sheet.polygons:
        out.append(
            f'<polygon points="{_svg_points(p)}" fill="{fill}" stroke="{stroke}" '
            f'stroke-width="{width:.3f}"/>'
        )
    for p in sheet.dashed:
        out.append(
            f'<polygon points="{_svg_points(p)}" fill="none" stroke="#555555" '
            'stroke-width="0.25" stroke-dasharray="2 1.5"/>'
        )
    for mid, quads in sheet.markers:
        d = " ".join(f"M{_svg_points(q).replace(' ', ' L')} Z" for q in quads)
        out.append(f'<path id="marker-{mid}" d="{d}" fill="black"/>')
    for x, y, size, s, anchor in sheet.texts:
        out.append(
            f'<text x="{x:.4f}" y="{y:.4f}" font-size="{size:.3f}" font-family="{FONT}" '
            f'text-anchor="{anchor}">{escape(s)}</text>'
        )
    out += ["</g>", "</svg>", ""]
    Path(path).write_text("\n".join(out), encoding="utf-8")


def write_pdf(sheet: Sheet, path: str | os.PathLike[str]) -> None:
    """Write ``sheet`` as a one-page PDF of exactly its size (matplotlib, no cropping)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import PathPatch, Polygon
    from matplotlib.path import Path as MPath

    W, H = sheet.size_mm
    ox, oy = sheet.offset_mm
    fig = Figure(figsize=(W / 25.4, H / 25.4))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(-ox, W - ox)
    ax.set_ylim(H - oy, -oy)
    ax.set_axis_off()
    for p, fill, stroke, width in sheet.polygons:
        ax.add_patch(
            Polygon(
                p,
                closed=True,
                facecolor=fill,
                edgecolor=stroke,
                linewidth=width * PT_PER_MM,
                joinstyle="miter",
                snap=False,
            )
        )
    for p in sheet.dashed:
        ax.add_patch(
            Polygon(
                p,
                closed=True,
                fill=False,
                edgecolor="#555555",
                linewidth=0.25 * PT_PER_MM,
                linestyle=(0, (2 / 0.25, 1.5 / 0.25)),
            )
        )
    for _, quads in sheet.markers:
        verts = np.concatenate([np.vstack([q, q[:1]]) for q in quads])
        codes = np.tile([MPath.MOVETO, *[MPath.LINETO] * 3, MPath.CLOSEPOLY], len(quads))
        ax.add_patch(
            PathPatch(
                MPath(verts, codes), facecolor="black", edgecolor="none", linewidth=0, snap=False
            )
        )
    for x, y, size, s, anchor in sheet.texts:
        ha = {"start": "left", "middle": "center", "end": "right"}[anchor]
        ax.text(x, y, s, fontsize=size * PT_PER_MM, ha=ha, va="baseline", family="DejaVu Sans")
    fig.savefig(path, format="pdf", metadata={"Creator": "pocketrefl", "CreationDate": None})


def print_chart(
    chart: Chart, out: str | os.PathLike[str], *, margin_mm: float = 10.0
) -> list[Path]:
    """Write ``chart.svg``/``.pdf`` and, if the chart has one, ``target_card.svg``/``.pdf``.

    The folder appears whole or not at all (written beside it, then renamed).
    """
    if not (np.isfinite(margin_mm) and margin_mm >= 0):
        raise InputError("the page margin must be >= 0 mm", field="margin_mm", value=margin_mm)
    sheets = {"chart": chart_sheet(chart, margin_mm=margin_mm)}
    if chart.target_card:
        sheets["target_card"] = target_card_sheet(chart, margin_mm=margin_mm)
    out = Path(out)
    with atomic_dir(out) as tmp:
        for name, sheet in sheets.items():
            write_svg(sheet, tmp / f"{name}.svg")
            write_pdf(sheet, tmp / f"{name}.pdf")
    return [out / f"{n}.{ext}" for n in sheets for ext in ("svg", "pdf")]
