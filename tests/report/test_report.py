"""The HTML report on a tiny SVBRDF folder built directly (no capture)."""

from __future__ import annotations

import json
import re
import sys
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "render"))
from tiny_svbrdf import random_svbrdf  # noqa: E402

from pocketrefl.report import SECTIONS, build_report, read_diagnostics, write_diagnostics  # noqa: E402
from pocketrefl.svbrdf import save  # noqa: E402

VOID = {"meta", "img", "br", "hr", "link", "input", "col", "area", "base", "source", "wbr"}


class Checker(HTMLParser):
    """Strict nesting: every non-void element is closed, in order; collects ids and URLs."""

    def __init__(self):
        super().__init__()
        self.stack, self.ids, self.urls, self.errors, self.imgs = [], [], [], [], 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        for key in ("src", "href"):
            if key in a:
                self.urls.append(a[key])
        self.imgs += tag == "img"
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()


def _check(page: str) -> Checker:
    c = Checker()
    c.feed(page)
    c.close()
    assert page.startswith("<!DOCTYPE html>")
    assert c.errors == [] and c.stack == []
    return c


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A tiny SVBRDF folder with timings, a confidence map and a simulated ground truth."""
    tmp = tmp_path_factory.mktemp("report")
    sv = random_svbrdf(ry=8, rx=8, k=3, seed=2)
    sv.extra_maps["confidence"] = np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8)
    sv.residual[0, 0] = np.nan
    capture = tmp / "capture"
    (capture / "ground_truth").mkdir(parents=True)
    (capture / "capture.json").write_text(json.dumps({"target": {"size_mm": [100, 80]}}))
    tiles = sv.chart.specular[:2]
    mats = [{"name": t.name, "descriptor": t.brdf.to_descriptor()} for t in tiles]
    (capture / "ground_truth" / "target_materials.json").write_text(
        json.dumps({"format": "pocketrefl-simulation/1", "materials": mats})
    )
    index = np.zeros((40, 40), np.int64)
    index[:, 20:] = 1
    np.save(capture / "ground_truth" / "material_index.npy", index)
    sv.metadata = {
        "method": {"k": 3},
        "capture": str(capture),
        "timings": {"stages_s": {"sample": 1.5, "align": 2.25}, "total_s": 3.75, "rates": {}},
    }
    return save(sv, tmp / "sv"), sv


def _diagnostics(sv, T=50):
    rng = np.random.default_rng(0)
    names = [sv.chart.lambertian.name] + [t.name for t in sv.chart.specular]
    before = rng.random((len(names), T, 3)).astype(np.float32)
    cal = SimpleNamespace(
        tile_names=names,
        tile_roles=["lambertian"] + ["specular"] * (len(names) - 1),
        tiles=before,
        tiles_match=before.mean(2),
    )
    al = SimpleNamespace(warped=before[:, ::-1], positions=np.tile(np.arange(T), (len(names), 1)))
    return {
        "reference": names[3],
        "neighbourhoods": np.zeros((4, 3), int),
        "calibrated": cal,
        "tiles_aligned": al,
    }


def test_report_without_diagnostics(folder, tmp_path):
    path, _ = folder
    page = build_report(path, capture=tmp_path / "nowhere")
    c = _check(page)
    assert [s for s in SECTIONS if s in c.ids] == list(SECTIONS)
    assert "diagnostics=True" in page  # says how to get the aligned sequences
    assert "No ground truth" in page


def test_report_is_self_contained_with_every_section(folder, tmp_path):
    path, sv = folder
    write_diagnostics(_diagnostics(sv), path / "diagnostics.npz")
    try:
        page = build_report(path)
    finally:
        (path / "diagnostics.npz").unlink()
    c = _check(page)
    assert [s for s in SECTIONS if s in c.ids] == list(SECTIONS)
    assert c.urls and all(u.startswith("data:image/png;base64,") for u in c.urls)
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", page)
    assert not re.search(r"https?:|//|url\(|@import", text)  # nothing to fetch
    assert c.imgs >= 8
    assert f"<b>{sv.chart.specular[2].name}</b>" in page  # the canonical reference is named
    assert "Fig. 8" in page and sv.chart.specular[0].name in page  # ground truth compared
    assert "3.750" in page  # total time
    assert "confidence" in page


def test_diagnostics_round_trip(tmp_path):
    sv = random_svbrdf(ry=2, rx=2, k=2)
    d = _diagnostics(sv, T=7)
    write_diagnostics(d, tmp_path / "diagnostics.npz")
    back = read_diagnostics(tmp_path)
    np.testing.assert_array_equal(back["after"], d["tiles_aligned"].warped)
    assert str(back["reference"]) == d["reference"]
    assert read_diagnostics(tmp_path / "missing") is None


def test_cli_report(folder, tmp_path):
    from click.testing import CliRunner

    from pocketrefl.cli import main

    path, _ = folder
    out = tmp_path / "r.html"
    args = ["report", str(path), "-o", str(out), "--capture", str(tmp_path / "no-capture")]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    _check(out.read_text())
    res = CliRunner().invoke(main, ["report", str(tmp_path / "none"), "-o", str(out)])
    assert res.exit_code == 2 and "svbrdf.json" in res.output


def test_report_warns_of_white_clipped_highlights(tmp_path):
    """svbrdf.json's clipping report (pipeline.reconstruct) becomes a note beside its map."""
    sv = random_svbrdf(ry=8, rx=8, k=3, seed=3)
    sv.extra_maps["clipped_all"] = np.zeros((8, 8), np.float32)
    sv.extra_maps["clipped_all"][:2] = 0.25
    sv.metadata = {"clipping": {"threshold": 0.1, "texels_over": 0.25, "max_fraction": 0.25}}
    page = build_report(save(sv, tmp_path / "sv"), capture=tmp_path / "nowhere")
    _check(page)
    assert "25.0 % of the texels clip in every channel" in page
    assert "clipped_all (viridis)" in page
    sv.metadata = {"clipping": {"threshold": 0.1, "texels_over": 0.0, "max_fraction": 0.05}}
    page = build_report(save(sv, tmp_path / "sv2"), capture=tmp_path / "nowhere")
    assert "clip in every channel" not in page
