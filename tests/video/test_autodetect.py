"""Light-off frame and passes from the tiles' sequences; a bare video reconstructed end to end
(simulate -> encode -> detect -> reconstruct) against the PNG-frames path; bad captures."""

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from pocketrefl import InputError
from pocketrefl.capture.autodetect import Scan, find_light_off, infer_passes, resolve_capture
from pocketrefl.capture.frames import open_frames
from pocketrefl.capture.spec import load_capture
from pocketrefl.cli import main


def _scan(n=200, rough=()):
    """Tiles on a 4 x 3 grid; pass 1 (frames 1-89) moves the highlights along y, a dark gap
    (90-99), pass 2 (100-199) along x; frame 0 is the light-off frame. The tiles in ``rough``
    have a broad, faint lobe peaking at a frame unrelated to their place (a rough material)."""
    xs, ys = np.meshgrid([10.0, 30, 50, 70], [10.0, 25, 40])
    centres = np.c_[xs.ravel(), ys.ravel()]
    t = np.arange(n, dtype=float)
    lamb = np.where((t == 0) | ((t >= 90) & (t < 100)), 0.01, 0.5)
    tiles = [np.repeat(lamb[:, None], 3, axis=1)]
    for j, (x, y) in enumerate(centres[1:], start=1):
        peak = np.exp(-0.5 * ((t - (10 + 1.5 * y)) / 3) ** 2)  # pass 1: by y
        peak += np.exp(-0.5 * ((t - (105 + 1.0 * x)) / 3) ** 2)  # pass 2: by x
        if j in rough:  # a faint broad lobe late in pass 1 and early in pass 2
            peak = 0.3 * np.exp(-0.5 * ((t - 85) / 20) ** 2)
            peak += 0.3 * np.exp(-0.5 * ((t - 100) / 20) ** 2)
        seq = lamb * (0.05 + 0.5 * peak)
        tiles.append(np.repeat(seq[:, None], 3, axis=1))
    tiles = np.array(tiles, np.float32)
    return Scan(
        tiles=tiles,
        tiles_code=tiles,
        tiles_clipped=np.zeros(tiles.shape[:2], np.float32),
        target=np.zeros((4, n), np.float32),
        lambertian=0,
        centres_mm=centres,
        roles=["lambertian"] + ["specular"] * (len(centres) - 1),
        names=[f"t{i}" for i in range(len(centres))],
    )


def test_light_off_and_two_passes_from_the_tiles():
    scan = _scan()
    off, dark = find_light_off(scan)
    assert off == 0
    assert np.flatnonzero(dark).tolist() == [0, *range(90, 100)]
    passes = infer_passes(scan, off, dark)
    got = [(p.first_frame, p.last_frame, p.light_motion) for p in passes]
    assert got == [(1, 89, "y"), (100, 199, "x")]
    assert passes[0].extra["motion_correlation"]["y"] > 0.9


def test_rough_tiles_do_not_time_the_light():
    """Broad lobes peak where their shape says, not where the light is: four of the eleven
    specular tiles rough (their peaks all late in pass 1, early in pass 2, opposite to the
    sharp tiles' trend) must not flip the axes."""
    scan = _scan(rough=(1, 2, 9, 10))
    off, dark = find_light_off(scan)
    passes = infer_passes(scan, off, dark)
    assert [p.light_motion for p in passes] == ["y", "x"]
    for p in passes:
        corr = p.extra["motion_correlation"]
        other = "x" if p.light_motion == "y" else "y"
        assert corr[p.light_motion] > abs(corr[other]) + 0.3, corr


@pytest.fixture(scope="module")
def bare_video(marker_capture, tmp_path_factory):
    """The simulated capture's video alone, with its chart beside it (no capture.json)."""
    d = tmp_path_factory.mktemp("bare")
    shutil.copy(marker_capture / "capture.mp4", d / "capture.mp4")
    shutil.copy(marker_capture / "chart.json", d / "chart.json")
    return d


KW = dict(resolution=16, progress=False, n_candidates=2000)


@pytest.fixture(scope="module")
def video_run(bare_video, tmp_path_factory):
    """``reconstruct`` of the bare video (markers, light-off frame and passes found)."""
    from pocketrefl.pipeline import reconstruct

    return reconstruct(bare_video / "capture.mp4", tmp_path_factory.mktemp("vid") / "sv", **KW)


def test_a_bare_video_is_completed(marker_capture, video_run):
    truth = load_capture(marker_capture / "capture.json")
    cap = load_capture(video_run.path / "capture.json")  # what the run inferred, written out
    assert cap.light_off_frame == 0
    assert [(p.first_frame, p.last_frame, p.light_motion) for p in cap.passes] == [(1, 60, "y")]
    np.testing.assert_allclose(cap.chart_corners_px, truth.chart_corners_px, atol=0.6)
    np.testing.assert_allclose(cap.target_corners_px, truth.target_corners_px, atol=0.6)
    np.testing.assert_array_equal(cap.target_size_mm, truth.target_size_mm)
    assert cap.extra["inferred"]["corners"]["missing"] == []


def test_a_complete_capture_is_left_as_read(marker_capture):
    a = load_capture(marker_capture / "capture.json")
    b = resolve_capture(marker_capture / "capture.json")
    assert "inferred" not in b.extra
    np.testing.assert_array_equal(a.chart_corners_px, b.chart_corners_px)
    assert a.passes == b.passes and a.light_off_frame == b.light_off_frame


def test_missing_corners_come_from_the_markers(marker_capture, tmp_path):
    d = json.loads((marker_capture / "capture.json").read_text())
    del d["chart"]["corners_px"], d["target"]["corners_px"]
    d["frames"] = str(marker_capture / "frames" / "%05d.png")
    d["chart"]["spec"] = str(marker_capture / "chart.json")
    (tmp_path / "capture.json").write_text(json.dumps(d))
    cap = resolve_capture(tmp_path)
    truth = load_capture(marker_capture / "capture.json")
    np.testing.assert_allclose(cap.target_corners_px, truth.target_corners_px, atol=0.6)
    assert cap.passes == truth.passes  # given fields stay as given


def test_video_path_error_within_1_5x_of_png_frames(marker_capture, video_run, tmp_path):
    from pocketrefl.pipeline import reconstruct
    from pocketrefl.svbrdf import load
    from pocketrefl.validate import load_ground_truth, material_errors

    gt = load_ground_truth(marker_capture)
    png = reconstruct(marker_capture / "capture.json", tmp_path / "png", **KW)
    e_png = np.mean([m.mean for m in material_errors(png.svbrdf, gt)])
    e_vid = np.mean([m.mean for m in material_errors(video_run.svbrdf, gt)])
    assert e_vid <= 1.5 * e_png, (e_vid, e_png)
    # the inferred capture.json beside the maps repeats the run
    again = reconstruct(video_run.path / "capture.json", tmp_path / "again", **KW)
    np.testing.assert_array_equal(again.svbrdf.diffuse, load(video_run.path).diffuse)
    assert not (tmp_path / "png" / "capture.json").exists()


def _encode_video(path, frames):
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.height, s.width = frames[0].shape[:2]
        s.pix_fmt, s.options = "yuv420p", {"crf": "12"}
        for img in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def test_camera_motion_is_an_error_with_a_preview(marker_capture, tmp_path):
    src = open_frames(load_capture(marker_capture / "capture.json"))
    # the camera slips by 3 px after frame 30
    frames = [np.roll(img, (3, 2), axis=(0, 1)) if i > 30 else img for i, img in src]
    _encode_video(tmp_path / "moved.mp4", frames)
    shutil.copy(marker_capture / "chart.json", tmp_path / "chart.json")
    with pytest.raises(InputError, match="camera moved") as e:
        resolve_capture(tmp_path / "moved.mp4", tmp_path / "out")
    assert e.value.field == "frames" and e.value.value > 1.5
    assert (tmp_path / "out-markers.png").is_file() and not (tmp_path / "out").exists()


def test_markers_not_found_names_them_and_exits_non_zero(bare_video, tmp_path):
    shutil.copy(bare_video / "capture.mp4", tmp_path / "capture.mp4")
    d = json.loads((bare_video / "chart.json").read_text())
    for k, m in enumerate(d["target_card"]["markers"]):
        m["id"] = 30 + k  # not what was printed
    (tmp_path / "chart.json").write_text(json.dumps(d))
    out = tmp_path / "sv"
    r = CliRunner().invoke(main, ["reconstruct", str(tmp_path / "capture.mp4"), "-o", str(out)])
    assert r.exit_code == 2, r.output
    msg = " ".join(r.output.split())
    assert "markers not found on the target card" in msg and "[30, 31, 32, 33]" in msg
    assert (tmp_path / "sv-markers.png").is_file() and not out.exists()
