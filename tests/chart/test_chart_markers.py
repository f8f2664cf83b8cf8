"""ArUco markers and the target card in chart.json: layout of the default chart, validation."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pocketrefl import InputError
from pocketrefl.chart import load_chart
from pocketrefl.chart.markers import convex_overlap, disk_overlaps, marker_cells


@pytest.fixture(scope="module")
def doc():
    return load_chart().to_dict()


def test_default_chart_markers_follow_the_contract(doc):
    chart = load_chart()
    assert chart.size_mm.tolist() == [85.0, 75.0]
    card = chart.target_card
    assert card["window_mm"] == [100.0, 100.0]
    ids = [m["id"] for m in chart.markers] + [m["id"] for m in card["markers"]]
    assert ids == list(range(11))  # unique across the chart and the card
    for m in chart.markers + card["markers"]:
        assert set(m) == {"id", "dictionary", "corners_mm"} and m["dictionary"] == "DICT_4X4_50"
        c = np.array(m["corners_mm"])
        # OpenCV's order, printed upright: top-left, top-right, bottom-right, bottom-left
        assert c[0, 0] < c[1, 0] and c[0, 1] == c[1, 1] and c[2, 1] > c[1, 1]
    for m in card["markers"]:  # outside the window, in the target's frame
        c = np.array(m["corners_mm"])
        assert np.all(c[:, 1] <= 0) or np.all(c[:, 1] >= 100)


@pytest.mark.parametrize("mid", [0, 7, 49])
def test_marker_cells_are_detected_as_their_id(mid):
    import cv2

    cells = marker_cells("DICT_4X4_50", mid)
    assert cells.shape == (6, 6) and cells[0].all() and cells[:, 0].all()  # black border
    img = np.kron(np.where(cells, 0, 255).astype(np.uint8), np.ones((20, 20), np.uint8))
    img = np.pad(img, 40, constant_values=255)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    _, ids, _ = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(img)
    assert ids is not None and ids.ravel().tolist() == [mid]


def _marker(mid, x, y, s=8.0, dictionary="DICT_4X4_50"):
    return {
        "id": mid,
        "dictionary": dictionary,
        "corners_mm": [[x, y], [x + s, y], [x + s, y + s], [x, y + s]],
    }


def _edit(doc, fn):
    d = copy.deepcopy(doc)
    fn(d)
    return d


def _set(path, value):
    def fn(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value

    return fn


CASES = {
    "unknown dictionary": (
        _set(["markers", 0, "dictionary"], "DICT_9X9_50"),
        ["markers[0].dictionary", "unknown ArUco dictionary", "DICT_9X9_50", "DICT_4X4_50"],
    ),
    "id beyond dictionary": (
        _set(["markers", 0, "id"], 50),
        ["markers[0].id", "ids 0..49", "50"],
    ),
    "id not integer": (_set(["markers", 0, "id"], "7"), ["markers[0].id", "integer"]),
    "three corners": (
        _set(["markers", 1, "corners_mm"], [[0, 0], [1, 0], [1, 1]]),
        ["markers[1].corners_mm", "4 finite"],
    ),
    "nan corner": (
        _set(["markers", 1, "corners_mm", 2], [float("nan"), 3]),
        ["markers[1].corners_mm", "4 finite"],
    ),
    "wrong order": (
        lambda d: d["markers"][2].__setitem__("corners_mm", d["markers"][2]["corners_mm"][::-1]),
        ["markers[2].corners_mm", "OpenCV's order", "top-left"],
    ),
    "outside the chart": (
        _set(["markers", 1], _marker(1, 80.0, 1.5)),
        ["markers[1].corners_mm", "outside the chart (85 x 75 mm)"],
    ),
    "on a tile": (
        _set(["markers", 0], _marker(0, 5.0, 5.0)),
        ["markers[0].corners_mm", "overlaps tile 'green-plastic'"],
    ),
    "on another marker": (
        _set(["markers", 4], _marker(4, 4.0, 66.0)),
        ["markers[4].corners_mm", "overlaps markers[3]"],
    ),
    "duplicate id across chart and card": (
        _set(["target_card", "markers", 0, "id"], 2),
        ["target_card.markers[0].id", "duplicate marker id (also markers[2])", "unique across"],
    ),
    "card marker in the window": (
        _set(["target_card", "markers", 1], _marker(6, 40.0, 40.0, 10.0)),
        ["target_card.markers[1].corners_mm", "overlaps the window"],
    ),
    "card marker off the card": (
        _set(["target_card", "markers", 2], _marker(7, 105.0, -11.5, 10.0)),
        ["target_card.markers[2].corners_mm", "outside the card"],
    ),
    "bad window": (_set(["target_card", "window_mm"], [100, 0]), ["window_mm", "positive"]),
    "card smaller than window": (
        _set(["target_card", "card_rect_mm"], [0, 0, 50, 50]),
        ["card_rect_mm", "hold the window"],
    ),
    "card not an object": (_set(["target_card"], [1, 2]), ["target_card", "JSON object"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_markers_name_file_field_value(tmp_path, doc, case):
    edit, expected = CASES[case]
    p = tmp_path / "chart.json"
    p.write_text(json.dumps(_edit(doc, edit)))
    with pytest.raises(InputError) as ei:
        load_chart(p)
    msg = str(ei.value)
    assert str(p) in msg
    for s in expected:
        assert s in msg, (s, msg)


def test_marker_clear_of_a_cap(tmp_path, doc):
    d = _edit(doc, lambda d: None)
    d["caps"] = [
        {
            "name": "cap-white",
            "role": "cap_lambertian",
            "center_mm": [6.0, 6.0],
            "base_radius_mm": 3.0,
            "sphere_radius_mm": 5.0,
            "brdf": {"model": "lambert", "albedo": [0.8, 0.8, 0.8]},
        }
    ]
    p = tmp_path / "chart.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match="overlaps cap 'cap-white'"):
        load_chart(p)


@given(
    st.lists(st.integers(-20, 20), min_size=4, max_size=4),
    st.lists(st.integers(1, 10), min_size=4, max_size=4),
)
def test_rectangle_overlap_is_interval_overlap(xy, wh):
    # closed form for axis-aligned rectangles: overlap iff both intervals overlap (open)
    a = [xy[0], xy[1], xy[0] + wh[0], xy[1] + wh[1]]
    b = [xy[2], xy[3], xy[2] + wh[2], xy[3] + wh[3]]
    want = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
    assert convex_overlap(a, b) == want
    assert convex_overlap(b, a) == want


def test_rotated_square_overlap_and_disk():
    diamond = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])  # |x| + |y| <= 1
    assert convex_overlap(diamond, [0.4, 0.4, 2, 2])  # corner (0.4, 0.4): 0.8 < 1
    assert not convex_overlap(diamond, [0.6, 0.6, 2, 2])  # 1.2 > 1: only the bounding boxes
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert disk_overlaps([1, 1], 0.1, square)  # centre inside
    assert disk_overlaps([3, 1], 1.01, square) and not disk_overlaps([3, 1], 0.99, square)
    assert not disk_overlaps([3, 3], 1.4, square)  # corner at distance √2
