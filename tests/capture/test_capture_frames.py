"""Frame sources: printf patterns, globs, video via PyAV, and their errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from synth_capture import make_capture

from pocketrefl import InputError
from pocketrefl.capture import load_capture, open_frames, sample_capture


def test_printf_source_streams_frames(tmp_path):
    make_capture(tmp_path, n_frames=4)
    src = open_frames(load_capture(tmp_path))
    assert len(src) == 4 and src.shape == (192, 256, 3)
    assert src.dtype == np.uint16 and src.max_code == 65535
    seen = []
    for i, img in src:
        assert img.shape == (192, 256, 3) and img.dtype == np.uint16
        seen.append(i)
    assert seen == [0, 1, 2, 3]
    assert [i for i, _ in src.frames([3, 1])] == [1, 3]
    bgr = cv2.imread(str(tmp_path / "frames" / "00002.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(src.read(2), bgr[:, :, ::-1])


def test_printf_starting_at_one_and_glob(tmp_path):
    make_capture(tmp_path, n_frames=3)
    for t in (2, 1, 0):
        (tmp_path / "frames" / f"{t:05d}.png").rename(tmp_path / "frames" / f"{t + 1:05d}.png")
    assert len(open_frames(load_capture(tmp_path))) == 3
    d = json.loads((tmp_path / "capture.json").read_text())
    d["frames"] = "frames/*.png"
    (tmp_path / "capture.json").write_text(json.dumps(d))
    src = open_frames(load_capture(tmp_path))
    assert [f.name for f in src.files] == ["00001.png", "00002.png", "00003.png"]


def test_missing_frame_file(tmp_path):
    make_capture(tmp_path, n_frames=4)
    (tmp_path / "frames" / "00002.png").unlink()
    with pytest.raises(InputError) as e:
        open_frames(load_capture(tmp_path))
    msg = str(e.value)
    assert "00002.png" in msg and "frames" in msg and "missing" in msg


def test_frames_of_different_sizes(tmp_path):
    make_capture(tmp_path, n_frames=3)
    cv2.imwrite(str(tmp_path / "frames" / "00001.png"), np.zeros((100, 120, 3), np.uint16))
    with pytest.raises(InputError) as e:
        sample_capture(load_capture(tmp_path), progress=False, resolution=8)
    msg = str(e.value)
    assert "00001.png" in msg and "00000.png" in msg and "120 x 100" in msg
    assert "frames[1]" in msg


def test_corrupt_png(tmp_path):
    make_capture(tmp_path, n_frames=3)
    (tmp_path / "frames" / "00002.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    src = open_frames(load_capture(tmp_path))
    with pytest.raises(InputError) as e:
        list(src)
    msg = str(e.value)
    assert "00002.png" in msg and "frames[2]" in msg and "corrupt" in msg


def test_grey_and_8bit_frames(tmp_path):
    make_capture(tmp_path, n_frames=2, bits=8)
    cv2.imwrite(str(tmp_path / "frames" / "00001.png"), np.full((192, 256), 7, np.uint8))
    src = open_frames(load_capture(tmp_path))
    assert src.max_code == 255
    np.testing.assert_array_equal(src.read(1), 7)


def _write_video(path, codec, frames):
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=10)
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "yuv420p"
        if codec == "libx264":
            s.options = {"crf": "0", "preset": "ultrafast"}
        else:
            s.bit_rate = 20_000_000
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


@pytest.mark.parametrize("codec", ["libx264", "mpeg4"])
def test_video_reads_back_frame_by_frame(tmp_path, codec):
    import av

    if codec not in av.codecs_available:
        pytest.skip(f"PyAV has no {codec} encoder")
    levels = [40, 90, 140, 200, 250]
    frames = [np.full((48, 64, 3), v, np.uint8) for v in levels]
    _write_video(tmp_path / "clip.mp4", codec, frames)
    make_capture(tmp_path, n_frames=1)
    d = json.loads((tmp_path / "capture.json").read_text())
    del d["frames"]
    d["video"] = "clip.mp4"
    (tmp_path / "capture.json").write_text(json.dumps(d))
    src = open_frames(load_capture(tmp_path))
    assert len(src) == 5 and src.shape == (48, 64, 3) and src.max_code == 255
    got = [(i, float(img.mean())) for i, img in src]
    assert [i for i, _ in got] == list(range(5))
    np.testing.assert_allclose([m for _, m in got], levels, atol=4)


def test_video_that_cannot_be_opened(tmp_path):
    make_capture(tmp_path, n_frames=1)
    (tmp_path / "clip.mp4").write_bytes(b"this is not a video" * 10)
    d = json.loads((tmp_path / "capture.json").read_text())
    del d["frames"]
    d["video"] = "clip.mp4"
    (tmp_path / "capture.json").write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        open_frames(load_capture(tmp_path))
    assert "clip.mp4" in str(e.value) and "cannot open" in str(e.value)


def test_10bit_video_reads_its_own_codes_and_early_stop(tmp_path):
    import av

    if "ffv1" not in av.codecs_available:
        pytest.skip("PyAV has no ffv1 encoder")
    from pocketrefl.capture.frames import VideoFrames

    levels = [1000, 20000, 50000]
    path = tmp_path / "v10.mkv"
    with av.open(str(path), "w") as c:
        s = c.add_stream("ffv1", rate=10)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv444p10le"
        for v in levels:
            f = av.VideoFrame.from_ndarray(np.full((48, 64, 3), v, np.uint16), format="rgb48le")
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    src = VideoFrames(path)
    # 10-bit codes as they are (0 … 1023, issue 6): rgb48le's 16-bit levels are ~64 x them
    assert len(src) == 3 and src.dtype == np.uint16 and src.max_code == 1023
    np.testing.assert_allclose([img.mean() for _, img in src], np.divide(levels, 64), rtol=0.04)
    src._n = 5  # the container promises more frames than it holds
    with pytest.raises(InputError, match="stops early: 3 frames decoded, 5 expected"):
        list(src)
