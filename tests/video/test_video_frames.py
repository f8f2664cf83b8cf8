"""Video input: codecs and bit depths, display rotation, variable frame rate, bad files.

Every video is encoded here with PyAV's bundled FFmpeg; encoders it lacks are skipped.
"""

import json
import struct
from fractions import Fraction

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.capture.autodetect import MIN_FRAMES, resolve_capture
from pocketrefl.capture.frames import VideoFrames
from pocketrefl.capture.spec import load_capture

av = pytest.importorskip("av")

H, W = 48, 64


def _has(codec):
    try:
        av.codec.Codec(codec, "w")
    except Exception:
        return False
    return True


def _pattern(i, bits=8):
    """Frame i: a flat level rising with i and a bright 8 x 8 block at the top-left corner."""
    top = (1 << bits) - 1
    img = np.full((H, W, 3), (40 + 20 * i) * top // 255, np.uint16 if bits > 8 else np.uint8)
    img[:8, :8] = top
    return img


def encode(path, frames, *, codec="libx264", pix_fmt="yuv420p", pts=None, bits=8):
    """Write ``frames`` (RGB arrays) with PyAV; ``pts`` in 1/1000 s for a variable rate."""
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=30)
        s.width, s.height, s.pix_fmt = W, H, pix_fmt
        s.options = {"crf": "0"} if codec == "libx264" else {"x265-params": "log-level=none"}
        if pts is not None:
            s.codec_context.time_base = s.time_base = Fraction(1, 1000)
        for k, img in enumerate(frames):
            fmt = "rgb48le" if bits > 8 else "rgb24"
            f = av.VideoFrame.from_ndarray(img, format=fmt)
            if pts is not None:
                f.pts, f.time_base = int(pts[k]), Fraction(1, 1000)
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def test_h264_8bit_frames_and_levels(tmp_path):
    p = encode(tmp_path / "v.mp4", [_pattern(i) for i in range(6)])
    src = VideoFrames(p)
    assert (len(src), src.shape, src.dtype, src.max_code, src.rotation) == (
        6,
        (H, W, 3),
        np.uint8,
        255,
        0,
    )
    got = [(i, img) for i, img in src]
    assert [i for i, _ in got] == list(range(6))
    for i, img in got:  # lossless (crf 0) up to the RGB <-> YUV conversion
        assert abs(float(np.median(img[20:, 20:])) - (40 + 20 * i)) <= 3
        assert img[:6, :6].min() > 240


@pytest.mark.parametrize("codec", ["libx264", "libx265"])  # H.264 high10, HEVC main10
def test_10bit_video_keeps_its_codes(tmp_path, codec):
    if not _has(codec):
        pytest.skip(f"PyAV has no {codec} encoder")
    frames = [_pattern(i, bits=16) for i in range(4)]
    p = encode(tmp_path / "v10.mp4", frames, codec=codec, pix_fmt="yuv420p10le", bits=16)
    src = VideoFrames(p)
    assert src.bits == 10 and src.dtype == np.uint16 and src.max_code == 1023
    cap = load_capture(_capture_json(tmp_path, "v10.mp4"))
    assert cap.saturation_for(src.max_code) == 1022  # formats.md: the maximum minus 1
    for i, img in src:
        # the 16-bit level (40 + 20 i) * 65535 / 255 is (40 + 20 i) * 1023 / 255 in 10 bits
        assert abs(float(np.median(img[20:, 20:])) - (40 + 20 * i) * 1023 / 255) <= 8
        assert img.max() <= 1023


def _capture_json(folder, video):
    d = {
        "format": "pocketrefl-capture/1",
        "video": video,
        "chart": {"corners_px": [[1, 1], [20, 1], [20, 10], [1, 10]]},
        "target": {"corners_px": [[30, 5], [60, 5], [60, 40], [30, 40]], "size_mm": [10, 10]},
    }
    (folder / "capture.json").write_text(json.dumps(d))
    return folder


def _rotate_tkhd(path, out):
    """Copy an MP4 with its track header's matrix set to FFmpeg's 'rotate=90' (clockwise)."""
    b = bytearray(path.read_bytes())
    k = b.find(b"tkhd")
    assert k > 0 and b[k + 4] == 0  # version 0 track header
    m = k + 4 + 4 + 4 * 5 + 8 + 8  # flags, times, id, reserved, duration; reserved, layer...
    b[m : m + 36] = struct.pack(">9i", 0, 65536, 0, -65536, 0, 0, H << 16, 0, 1 << 30)
    out.write_bytes(bytes(b))
    return out


def test_display_rotation_is_applied(tmp_path):
    frames = [_pattern(i) for i in range(3)]
    p = encode(tmp_path / "v.mp4", frames)
    r = _rotate_tkhd(p, tmp_path / "rot.mp4")
    plain, rot = VideoFrames(p), VideoFrames(r)
    assert rot.rotation == 90 and rot.shape == (W, H, 3)
    for (_, a), (_, b) in zip(plain, rot, strict=True):
        np.testing.assert_array_equal(b, np.rot90(a, k=-1))  # turned clockwise, as displayed
    b = rot.read(0)
    assert b[:6, -6:].min() > 240  # the top-left block is now top-right


def test_variable_frame_rate_counts_and_orders_every_frame(tmp_path):
    pts = [0, 33, 50, 120, 121, 400, 433, 1000]  # ms: irregular gaps
    p = encode(tmp_path / "vfr.mp4", [_pattern(i) for i in range(len(pts))], pts=pts)
    with av.open(str(p)) as c:  # the file really has irregular timestamps
        times = [float(f.time) for f in c.decode(video=0)]
    np.testing.assert_allclose(times, np.divide(pts, 1000), atol=1e-3)
    src = VideoFrames(p)
    assert len(src) == len(pts)
    levels = [float(np.median(img[20:, 20:])) for _, img in src]
    assert np.all(np.diff(levels) > 10)  # decode order = the order written


def test_truncated_video_is_an_input_error(tmp_path):
    p = encode(tmp_path / "v.mp4", [_pattern(i % 10) for i in range(30)])
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(p.read_bytes()[: int(p.stat().st_size * 0.5)])
    with pytest.raises(InputError) as e:
        list(VideoFrames(cut))
    assert "cut.mp4" in str(e.value)


def test_unreadable_video_names_the_file(tmp_path):
    p = tmp_path / "junk.mp4"
    p.write_bytes(b"\x00\x01 not a video " * 50)
    with pytest.raises(InputError, match="junk.mp4.*cannot open the video"):
        resolve_capture(p)


def test_too_short_video_is_refused(tmp_path, marker_capture):
    import shutil

    shutil.copy(marker_capture / "chart.json", tmp_path / "chart.json")
    p = encode(tmp_path / "short.mp4", [_pattern(i) for i in range(5)])
    with pytest.raises(InputError) as e:
        resolve_capture(p)
    assert e.value.value == 5 and f"at least {MIN_FRAMES}" in str(e.value)
    assert e.value.file.endswith("short.mp4")
