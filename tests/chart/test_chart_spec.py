"""chart.json reading and validation: every problem names the file, the tile and the field."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.chart import chart_from_dict, load_chart, save_chart


@pytest.fixture(scope="module")
def doc():
    chart = load_chart()
    return chart.to_dict()


def _write(tmp_path, d):
    p = tmp_path / "chart.json"
    p.write_text(json.dumps(d))
    return p


def test_default_chart_is_valid():
    chart = load_chart()
    assert chart.size_mm.tolist() == [85.0, 75.0]  # 85 x 55 of tiles, two 10 mm marker strips
    assert len(chart.tiles) == 24
    assert chart.lambertian.brdf.diffuse.tolist() == [0.8, 0.8, 0.8]
    assert len(chart.specular) == 23
    assert len(set(chart.names)) == 24
    for t in chart.tiles:  # every tile inside the chart
        assert 0 <= t.rect_mm[0] < t.rect_mm[2] <= 85 and 10 <= t.rect_mm[1] < t.rect_mm[3] <= 65


def test_round_trip(tmp_path):
    chart = load_chart()
    p = save_chart(chart, tmp_path / "c.json")
    back = load_chart(p)
    assert back.names == chart.names
    np.testing.assert_array_equal(back.tiles[3].rect_mm, chart.tiles[3].rect_mm)
    assert back.extra.get("design") == chart.extra.get("design")  # unknown fields kept
    rng = np.random.default_rng(0)
    wi = rng.normal(size=(5, 3)) * [1, 1, 0.2] + [0, 0, 1]
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    np.testing.assert_allclose(
        back.tiles[5].brdf.eval(wi, wi[::-1]), chart.tiles[5].brdf.eval(wi, wi[::-1])
    )


def _bad(doc, edit):
    d = copy.deepcopy(doc)
    edit(d)
    return d


CASES = {
    "outside": (
        lambda d: d["tiles"][3].__setitem__("rect_mm", [80, 10, 95, 20]),
        ["tiles[3]", "rect_mm", "outside the chart", "[80, 10, 95, 20]"],
    ),
    "overlap": (
        lambda d: d["tiles"][2].__setitem__("rect_mm", list(d["tiles"][1]["rect_mm"])),
        ["overlap"],
    ),
    "no lambertian": (
        lambda d: d["tiles"][0].__setitem__("role", "specular"),
        ["exactly one lambertian", "tiles"],
    ),
    "two lambertian": (
        lambda d: d["tiles"][1].__setitem__("role", "lambertian"),
        ["exactly one lambertian"],
    ),
    "bad role": (lambda d: d["tiles"][1].__setitem__("role", "shiny"), ["unknown role", "shiny"]),
    "duplicate name": (
        lambda d: d["tiles"][2].__setitem__("name", d["tiles"][1]["name"]),
        ["duplicate tile name", "tiles[2]"],
    ),
    "unknown model": (
        lambda d: d["tiles"][4]["brdf"].__setitem__("model", "phong"),
        ["unknown BRDF model", "phong", "Valid models"],
    ),
    "negative albedo": (
        lambda d: d["tiles"][0]["brdf"].__setitem__("albedo", [0.8, -1, 0.8]),
        ["albedo", "non-negative"],
    ),
    "missing brdf": (lambda d: d["tiles"][5].pop("brdf"), ["missing field 'brdf'", "tiles[5]"]),
    "bad size": (lambda d: d.__setitem__("size_mm", [85, "wide"]), ["size_mm"]),
    "version": (lambda d: d.__setitem__("format", "pocketrefl-chart/2"), ["major version", "2"]),
    "wrong kind": (lambda d: d.__setitem__("format", "pocketrefl-capture/1"), ["not a"]),
    "duplicate marker": (
        lambda d: d["markers"][1].__setitem__("id", d["markers"][0]["id"]),
        ["duplicate marker id", "markers[1]", "also markers[0]"],
    ),
    "nan rect": (
        lambda d: d["tiles"][1].__setitem__("rect_mm", [1, float("nan"), 5, 9]),
        ["rect_mm", "finite"],
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_invalid_chart_names_file_field_value(tmp_path, doc, case):
    edit, expected = CASES[case]
    p = _write(tmp_path, _bad(doc, edit))
    with pytest.raises(InputError) as ei:
        load_chart(p)
    msg = str(ei.value)
    assert str(p) in msg
    for s in expected:
        assert s in msg, (s, msg)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(InputError, match="chart file not found"):
        load_chart(tmp_path / "nope.json")
    p = tmp_path / "chart.json"
    p.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_chart(p)
    with pytest.raises(InputError, match="JSON object"):
        chart_from_dict([1, 2, 3])
