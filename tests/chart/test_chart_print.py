"""Printable chart and target card: true scale, checked on the SVG, the PDF and rasters of both.

The markers are found again, independently of how they were drawn, by OpenCV's ArUco detector
on rasterized pages (cairosvg for the SVG, PDFium for the PDF); their corners must land within
0.5 mm of the chart file's ``corners_mm``.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.chart import load_chart
from pocketrefl.chart.printing import print_chart

MARGIN = 10.0
PX_PER_MM = 12.0
SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def printed(tmp_path_factory):
    out = tmp_path_factory.mktemp("print") / "sheets"
    chart = load_chart()
    files = print_chart(chart, out, margin_mm=MARGIN)
    return chart, out, files


def _expected(chart, which):
    """Markers {id: (4, 2) corners} and the card's top-left corner in its own frame."""
    if which == "chart":
        return {m["id"]: np.array(m["corners_mm"]) for m in chart.markers}, (0.0, 0.0)
    card = chart.target_card
    x0, y0 = card["card_rect_mm"][:2]
    return {m["id"]: np.array(m["corners_mm"]) for m in card["markers"]}, (x0, y0)


def _size(chart, which):
    if which == "chart":
        return [float(v) + 2 * MARGIN for v in chart.size_mm]
    x0, y0, x1, y1 = chart.target_card["card_rect_mm"]
    return [x1 - x0 + 2 * MARGIN, y1 - y0 + 2 * MARGIN]


def _detect(gray):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    corners, ids, _ = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(gray)
    assert ids is not None
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners, strict=True)}


def _check_detected(found, expected, origin, scale):
    assert sorted(found) == sorted(expected)
    for mid, px in found.items():
        # OpenCV's corners are in pixel-centre coordinates: the page edge is at -0.5
        mm = (px + 0.5) / scale - MARGIN + np.asarray(origin)
        err = np.max(np.linalg.norm(mm - expected[mid], axis=1))
        assert err < 0.5, (mid, err, mm, expected[mid])


def test_files(printed):
    _, out, files = printed
    assert sorted(p.name for p in files) == [
        "chart.pdf",
        "chart.svg",
        "target_card.pdf",
        "target_card.svg",
    ]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in files)


@pytest.mark.parametrize("which", ["chart", "target_card"])
def test_svg_is_true_scale(printed, which):
    chart, out, _ = printed
    root = ET.parse(out / f"{which}.svg").getroot()
    W, H = _size(chart, which)
    assert root.get("width") == f"{W:.4f}mm" and root.get("height") == f"{H:.4f}mm"
    assert [float(v) for v in root.get("viewBox").split()] == [0, 0, W, H]
    g = root.find(f"{SVG}g")
    tx, ty = (
        float(v) for v in re.match(r"translate\(([-\d.]+) ([-\d.]+)\)", g.get("transform")).groups()
    )
    expected, origin = _expected(chart, which)
    assert (tx, ty) == pytest.approx((MARGIN - origin[0], MARGIN - origin[1]))
    for mid, corners in expected.items():
        d = g.find(f"{SVG}path[@id='marker-{mid}']").get("d")
        pts = np.array(re.findall(r"([-\d.]+),([-\d.]+)", d), dtype=float)
        np.testing.assert_allclose(pts.min(axis=0), corners.min(axis=0), atol=1e-4)
        np.testing.assert_allclose(pts.max(axis=0), corners.max(axis=0), atol=1e-4)
    if which == "chart":  # every tile outlined at its rect_mm
        polys = [
            np.array(re.findall(r"([-\d.]+),([-\d.]+)", p.get("points")), dtype=float)
            for p in g.findall(f"{SVG}polygon")
        ]
        boxes = {tuple(np.round([*p.min(axis=0), *p.max(axis=0)], 3)) for p in polys}
        for t in chart.tiles:
            assert tuple(np.round(t.rect_mm, 3)) in boxes, t.name


@pytest.mark.parametrize("which", ["chart", "target_card"])
def test_svg_raster_markers_where_the_chart_says(printed, which):
    import cairosvg
    from PIL import Image

    chart, out, _ = printed
    W, H = _size(chart, which)
    png = cairosvg.svg2png(
        url=str(out / f"{which}.svg"),
        output_width=round(W * PX_PER_MM),
        output_height=round(H * PX_PER_MM),
    )
    gray = np.asarray(Image.open(io.BytesIO(png)).convert("L"))
    assert gray.shape == (round(H * PX_PER_MM), round(W * PX_PER_MM))
    expected, origin = _expected(chart, which)
    _check_detected(_detect(gray), expected, origin, PX_PER_MM)


@pytest.mark.parametrize("which", ["chart", "target_card"])
def test_pdf_page_and_raster(printed, which):
    import pypdfium2 as pdfium

    chart, out, _ = printed
    W, H = _size(chart, which)
    pdf = pdfium.PdfDocument(str(out / f"{which}.pdf"))
    assert len(pdf) == 1
    page = pdf[0]
    np.testing.assert_allclose(page.get_size(), [W * 72 / 25.4, H * 72 / 25.4], atol=0.01)
    scale = PX_PER_MM * 25.4 / 72  # pixels per point
    img = page.render(scale=scale).to_numpy()
    gray = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_BGR2GRAY)
    # PDFium rounds the page to whole pixels: the true scale in each direction
    sx, sy = gray.shape[1] / W, gray.shape[0] / H
    assert sx == pytest.approx(PX_PER_MM, rel=0.01) and sy == pytest.approx(PX_PER_MM, rel=0.01)
    expected, origin = _expected(chart, which)
    _check_detected(_detect(gray), expected, origin, PX_PER_MM)
    pdf.close()


def test_chart_without_target_card_prints_the_chart_only(tmp_path):
    chart = load_chart()
    chart.extra.pop("target_card")
    files = print_chart(chart, tmp_path / "out", margin_mm=0)
    assert sorted(p.name for p in files) == ["chart.pdf", "chart.svg"]
    with pytest.raises(InputError, match="margin"):
        print_chart(chart, tmp_path / "bad", margin_mm=-1)
    assert not (tmp_path / "bad").exists()
