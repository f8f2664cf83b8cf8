"""Printed markers in the simulator (simulate/markers.py): cells, quiet zone, antialiasing,
and no change at all for a chart without markers."""

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.simulate.camera import default_camera
from pocketrefl.simulate.light import LinearLight
from pocketrefl.simulate.markers import (
    BLACK_ALBEDO,
    N_LEVELS,
    SUPERSAMPLE,
    WHITE_ALBEDO,
    example_layout,
    marker_cells,
)
from pocketrefl.simulate.scene import Scene, fallback_chart
from pocketrefl.simulate.simulate import Renderer
from pocketrefl.simulate.targets import default_materials, procedural_target


@pytest.fixture(scope="module")
def target():
    return procedural_target(default_materials(3, 0), 0, size_mm=(100.0, 100.0))


def test_a_chart_without_markers_changes_nothing(target):
    scene = Scene(target, fallback_chart())
    assert scene.markers is None
    assert not any(n.startswith("marker:") for n in scene.material_names)
    cam = default_camera(scene, 96, 54)
    r = Renderer(scene, cam, LinearLight(), 0.02)
    pts = cam.intersect_plane(cam.pixel_centers())[:, :2]
    np.testing.assert_array_equal(r.mat, scene.surface_at(np.nan_to_num(pts)))


def test_cells_and_quiet_zone_are_drawn_where_the_layout_says(target):
    chart = example_layout(fallback_chart(), size_mm=12.0)
    scene = Scene(target, chart)
    layer = scene.markers
    assert len(layer.markers) == 8
    m = chart.to_dict()["markers"][1]
    cells = marker_cells(m["dictionary"], m["id"])
    k = cells.shape[0]
    (x0, y0), (x1, _), _, (_, y1) = np.asarray(m["corners_mm"])
    centres = (np.arange(k) + 0.5) / k
    cx, cy = np.meshgrid(x0 + centres * (x1 - x0), y0 + centres * (y1 - y0))
    world = np.c_[cx.ravel(), cy.ravel()] + scene.chart_origin
    expect = np.where(cells.ravel(), WHITE_ALBEDO, BLACK_ALBEDO)
    np.testing.assert_array_equal(layer.albedo(world), expect)
    cell = (x1 - x0) / k
    quiet = np.array([[x0 - 0.5 * cell, y0 + 2 * cell], [x1 + 1.5 * cell, y0]]) + scene.chart_origin
    a = layer.albedo(quiet)
    assert a[0] == WHITE_ALBEDO and np.isnan(a[1])  # inside / beyond the one-cell quiet zone


def test_marker_pixels_are_the_mean_of_their_samples(target):
    chart = example_layout(fallback_chart(), size_mm=12.0)
    scene = Scene(target, chart)
    cam = default_camera(scene, 160, 90)
    r = Renderer(scene, cam, LinearLight(), 0.02)
    rows = np.flatnonzero(r.mat >= scene.marker_offset)
    assert rows.size > 100
    levels = r.mat[rows] - scene.marker_offset
    assert 0 < levels.min() and levels.max() == N_LEVELS - 1
    assert np.unique(levels).size > 10  # edges are antialiased, not only black and white
    # slow reference: each pixel's samples one by one
    rng = np.random.default_rng(0)
    s = SUPERSAMPLE
    for p in rng.choice(rows, 40, replace=False):
        row, col = divmod(int(p), cam.width)
        sub = [(col + (i + 0.5) / s, row + (j + 0.5) / s) for j in range(s) for i in range(s)]
        a = scene.markers.albedo(cam.intersect_plane(np.array(sub))[:, :2])
        mean = np.where(np.isnan(a), scene.base_albedo, a).mean()
        assert r.mat[p] - scene.marker_offset == round(mean / WHITE_ALBEDO * (N_LEVELS - 1))


def test_unknown_dictionary_and_id_are_input_errors():
    with pytest.raises(InputError, match="unknown ArUco dictionary"):
        marker_cells("DICT_9X9_1", 0)
    with pytest.raises(InputError, match="not in DICT_4X4_50"):
        marker_cells("DICT_4X4_50", 50)


def test_the_video_does_not_depend_on_the_core_count(marker_capture, tmp_path):
    """One seed gives one file on every machine and in every process. x264's output depends on
    its thread count, and its macroblock-tree rate control varied between repeated encodes in
    one process: a CI machine once encoded another video, whose passes were then inferred along
    the wrong axis. The fixture's video (encoded in this process, after whatever the session
    encoded before) must equal one encoded in a fresh process pinned to one core."""
    import hashlib
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "_conftest", Path(__file__).with_name("conftest.py")
    )
    conftest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conftest)

    code = (
        "import os, sys; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))});"
        "from pocketrefl.simulate import simulate_capture;"
        "from pocketrefl.simulate.markers import example_layout;"
        "from pocketrefl.simulate.scene import fallback_chart;"
        "simulate_capture(sys.argv[1], chart=example_layout(fallback_chart(), size_mm=18.0),"
        f" video=True, progress=False, **{conftest.MARKER_CAPTURE!r})"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "one-core")], check=True)
    digest = [
        hashlib.sha256((d / "capture.mp4").read_bytes()).hexdigest()
        for d in (marker_capture, tmp_path / "one-core")
    ]
    assert digest[0] == digest[1]
