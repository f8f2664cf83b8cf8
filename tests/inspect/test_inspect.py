"""pocketrefl inspect: the preview, plots and report of a capture, and its warnings."""

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from pocketrefl.capture.autodetect import Scan
from pocketrefl.capture.inspect import WARN_FRAMES, _warnings
from pocketrefl.capture.markers import MarkerFit
from pocketrefl.capture.spec import Pass, load_capture
from pocketrefl.cli import main


@pytest.fixture(scope="module")
def video_only(marker_capture, tmp_path_factory):
    d = tmp_path_factory.mktemp("video-only")
    shutil.copy(marker_capture / "capture.mp4", d / "capture.mp4")
    shutil.copy(marker_capture / "chart.json", d / "chart.json")
    return d / "capture.mp4"


def test_inspect_a_video(video_only, marker_capture, tmp_path):
    out = tmp_path / "insp"
    r = CliRunner().invoke(main, ["inspect", str(video_only), "-o", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert "light-off frame 0" in r.output and "1-60 along y" in r.output
    for f in ("preview.png", "sequences.png", "report.json", "capture.json"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "report.json").read_text())
    assert rep["frames"] == 61 and rep["markers"]["missing"] == []
    assert any("only 61 frames" in w for w in rep["warnings"])
    assert rep["camera_response_estimate"]["points"] >= 3
    cap = load_capture(out / "capture.json")
    truth = load_capture(marker_capture / "capture.json")
    np.testing.assert_allclose(cap.target_corners_px, truth.target_corners_px, atol=0.6)
    import cv2

    h, w = cv2.imread(str(out / "preview.png")).shape[:2]
    assert max(h, w) >= 960


def test_inspect_without_markers_found_writes_the_preview_and_fails(video_only, tmp_path):
    shutil.copy(video_only, tmp_path / "capture.mp4")
    d = json.loads((video_only.parent / "chart.json").read_text())
    for k, m in enumerate(d["markers"]):
        m["id"] = 40 + k
    (tmp_path / "chart.json").write_text(json.dumps(d))
    out = tmp_path / "insp"
    r = CliRunner().invoke(main, ["inspect", str(tmp_path / "capture.mp4"), "-o", str(out)])
    assert r.exit_code == 2
    assert "could not be located" in " ".join(r.output.split())
    rep = json.loads((out / "report.json").read_text())
    assert rep["markers"]["found"] == [4, 5, 6, 7] and rep["markers"]["missing"] == [40, 41, 42, 43]
    assert (out / "preview.png").is_file()


def _scan(n=120, *, clip_lamb=0.0, clip_spec=0.0, target_peak=60, clip_white=0.0):
    """A Lambertian tile and 6 glossy tiles peaking mid-pass; 4 target patches peaking at
    ``target_peak``, the first clipped white in a ``clip_white`` share of its pixel-frames;
    frame 0 dark."""
    t = np.arange(n, dtype=float)
    lamb = np.where(t == 0, 0.01, 0.5)
    seqs = [lamb]
    for j in range(6):
        seqs.append(lamb * (0.05 + np.exp(-0.5 * ((t - 30 - 8 * j) / 4) ** 2)))
    tiles = np.repeat(np.array(seqs, np.float32)[:, :, None], 3, axis=2)
    clipped = np.zeros(tiles.shape[:2], np.float32)
    clipped[0, 1 : 1 + int(clip_lamb * n)] = 1.0
    clipped[1:, 1 : 1 + int(clip_spec * n)] = 1.0
    target = np.array([lamb * (0.05 + np.exp(-0.5 * ((t - target_peak) / 4) ** 2))] * 4)
    white = np.zeros(target.shape, np.float32)
    white[0, 1 : 1 + int(clip_white * n)] = 1.0
    return Scan(
        tiles=tiles,
        tiles_code=tiles,
        tiles_clipped=clipped,
        target=target.astype(np.float32),
        lambertian=0,
        centres_mm=np.c_[np.arange(7.0), np.arange(7.0)],
        roles=["lambertian"] + ["specular"] * 6,
        names=[f"t{j}" for j in range(7)],
        target_clipped_white=white,
    )


class _Cap:
    light_off_frame = 0

    def __init__(self, n):
        self.passes = [Pass(1, n - 1, "y")]


def _fit(moved):
    drift = np.r_[np.full(10, 0.2), np.full(10, 3.0 if moved else 0.2)]
    return MarkerFit(None, None, None, None, {}, [], [], [], {}, list(range(20)), drift)


@pytest.mark.parametrize(
    "kw, fit, needle",
    [
        ({"clip_lamb": 0.1}, None, "the Lambertian tile is clipped"),
        ({"clip_spec": 0.2}, None, "most of the chart is saturated"),
        ({"target_peak": 398}, None, "never reaches the mirror direction"),
        ({}, True, "the camera moved"),
        ({"clip_white": 0.12}, None, "part of the target clips white"),
    ],
)
def test_warnings(kw, fit, needle):
    n = 400  # enough frames for no 'few frames' warning
    assert n >= WARN_FRAMES
    warn, _ = _warnings(_scan(n, **kw), _Cap(n), n, None if fit is None else _fit(fit))
    assert [w for w in warn if needle in w], warn
    clean, _ = _warnings(_scan(n), _Cap(n), n, _fit(False))
    assert clean == []
    # under the reconstruction's 10 % threshold: no warning (a brushed metal's 7 %)
    assert _warnings(_scan(n, clip_white=0.07), _Cap(n), n, None)[0] == []


@pytest.mark.slow
def test_inspect_warns_of_a_white_metal_clipped_and_not_at_the_guides_exposure(tmp_path):
    """End to end on simulated captures: polished silver among eight other materials clips white
    in 15-20 % of its pixel-frames at the default exposure (the warning), in under 8 % at the
    capture guide's -1 EV (none)."""
    from pocketrefl.brdf import get_material
    from pocketrefl.capture.inspect import inspect_capture
    from pocketrefl.simulate import Sensor, simulate_capture

    names = ["silver-polished", "blue-rubber", "black-fabric", "white-paint", "steel"]
    names += ["red-metallic-paint", "colonial-maple-223", "yellow-phenolic", "blue-acrylic"]
    found = {}
    for ev in (0.0, -1.0):
        cap = simulate_capture(
            tmp_path / f"cap{ev:g}",
            width=480,
            height=270,
            frames=200,
            target="grid",
            materials=[get_material(n) for n in names],
            sensor=Sensor(exposure_compensation=ev),
            progress=False,
        )
        rep = inspect_capture(cap, tmp_path / f"insp{ev:g}", progress=False)
        found[ev] = [w for w in rep.warnings if "part of the target clips white" in w]
    assert len(found[0.0]) == 1 and "-1 EV" in found[0.0][0]
    assert found[-1.0] == []
