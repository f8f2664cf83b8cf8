"""The row-limited PNG reader (capture/png.py) against cv2's whole-image decoding.

The oracle is ``read_image`` (cv2.imread) on PNGs this test writes itself with a plain-Python
encoder that applies a chosen filter to every row (PNG 1.2 §6.6), so all five filter types, both
bit depths and the four colour types are exercised, and Paeth's tie rules with them.
"""

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl.capture.frames import read_image
from pocketrefl.capture.png import png_header, read_png_rows

CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def _filter_row(cur, prev, ft, bpp):
    out = []
    for x, v in enumerate(cur):
        a = cur[x - bpp] if x >= bpp else 0
        b = prev[x]
        c = prev[x - bpp] if x >= bpp else 0
        pred = [0, a, b, (a + b) // 2, _paeth(a, b, c)][ft]
        out.append((v - pred) % 256)
    return [ft, *out]


def _chunk(kind, payload):
    body = kind + payload
    return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body))


def write_png(img, depth, ctype, filters, interlace=0):
    """PNG bytes of ``img`` (h, w, channels), each row filtered with ``filters[row]``."""
    h, w, ch = img.shape
    bpp = ch * depth // 8
    raw, prev = [], [0] * (w * bpp)
    for r in range(h):
        if depth == 16:
            cur = list(img[r].astype(">u2").tobytes())
        else:
            cur = list(img[r].astype(np.uint8).tobytes())
        raw += _filter_row(cur, prev, filters[r], bpp)
        prev = cur
    ihdr = struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, interlace)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(bytes(raw), 6))
        + _chunk(b"IEND", b"")
    )


@settings(max_examples=120, deadline=None)
@given(
    data=st.data(),
    w=st.integers(1, 9),
    h=st.integers(1, 7),
    depth=st.sampled_from([8, 16]),
    ctype=st.sampled_from([0, 2, 4, 6]),
)
def test_rows_equal_cv2s_whole_image(tmp_path_factory, data, w, h, depth, ctype):
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    top = 255 if depth == 8 else 65535
    # smooth and random parts, so the filters see both ties and jumps
    img = rng.integers(0, top + 1, (h, w, CHANNELS[ctype]))
    if data.draw(st.booleans()):
        img = (img // (top // 7 + 1)) * (top // 7 + 1)
    filters = data.draw(st.lists(st.integers(0, 4), min_size=h, max_size=h))
    png = write_png(img, depth, ctype, filters)
    path = tmp_path_factory.mktemp("png") / "f.png"
    path.write_bytes(png)
    whole = read_image(path)
    rows = data.draw(st.integers(1, h + 2))
    got = read_png_rows(png, rows)
    assert got is not None and got.dtype == whole.dtype
    np.testing.assert_array_equal(got, whole[: min(rows, h)])


def test_what_it_leaves_to_cv2():
    img = np.zeros((4, 3, 3), np.uint8)
    ok = write_png(img, 8, 2, [0] * 4)
    assert png_header(ok) == (3, 4, 8, 2, 0) and read_png_rows(ok, 2).shape == (2, 3, 3)
    assert read_png_rows(write_png(img, 8, 2, [0] * 4, interlace=1), 2) is None  # Adam7
    assert read_png_rows(ok[:-30], 4) is None  # truncated stream
    assert read_png_rows(b"not a png at all, not at all", 1) is None
    bad = bytearray(write_png(img, 8, 2, [0] * 4))
    assert read_png_rows(bytes(bad[:8] + b"\x00" * 20 + bad[28:]), 1) is None  # no IHDR


def test_an_unknown_filter_type_is_left_to_cv2():
    img = np.zeros((2, 2, 3), np.uint8)
    png = bytearray(write_png(img, 8, 2, [0, 0]))
    raw = bytes([7, 0, 0, 0, 0, 0, 0]) * 2  # filter type 7 does not exist
    i = png.index(b"IDAT") - 4
    idat = _chunk(b"IDAT", zlib.compress(raw))
    n = struct.unpack(">I", png[i : i + 4])[0]
    png[i : i + 12 + n] = idat
    assert read_png_rows(bytes(png), 2) is None


def test_sampling_with_row_limited_frames_is_bit_identical(tmp_path, monkeypatch):
    """A capture whose chart and target end above the frame's last row: sample_capture decodes
    only the rows above them and gets exactly what whole frames give."""
    from pocketrefl.capture import frames as frames_mod
    from pocketrefl.capture.sample import sample_capture
    from pocketrefl.capture.spec import load_capture
    from pocketrefl.simulate import simulate_capture

    cap_dir = simulate_capture(tmp_path / "cap", width=160, height=200, frames=24, progress=False)
    cap = load_capture(cap_dir / "capture.json")
    bottom = max(cap.chart_corners_px[:, 1].max(), cap.target_corners_px[:, 1].max())
    assert bottom < 190, "the test needs rows below the chart and target"
    calls = []
    real = frames_mod.read_png_rows
    monkeypatch.setattr(frames_mod, "read_png_rows", lambda d, r: calls.append(r) or real(d, r))
    fast = sample_capture(cap, resolution=12, progress=False)
    assert calls and max(calls) < 200  # the row-limited path ran
    monkeypatch.setattr(frames_mod, "read_png_rows", lambda d, r: None)  # whole frames
    slow = sample_capture(cap, resolution=12, progress=False)
    np.testing.assert_array_equal(fast.target, slow.target)
    np.testing.assert_array_equal(fast.target_saturated, slow.target_saturated)
    np.testing.assert_array_equal(fast.tiles, slow.tiles)


@pytest.mark.parametrize("depth", [8, 16])
def test_rows_past_the_height_are_the_whole_image(tmp_path, depth):
    img = np.arange(5 * 4 * 3).reshape(5, 4, 3) * (1 if depth == 8 else 997)
    png = write_png(img, depth, 2, [1, 2, 3, 4, 0])
    (tmp_path / "a.png").write_bytes(png)
    np.testing.assert_array_equal(read_png_rows(png, 99), read_image(tmp_path / "a.png"))
