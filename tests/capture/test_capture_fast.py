"""The sampling fast paths (frame thread pool, tile robust-mean and clipping kernels, block
writes) against the previous serial numpy definitions, bit for bit."""

from __future__ import annotations

import threading
import time
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from synth_capture import make_capture

from pocketrefl import InputError
from pocketrefl.capture import _kernels, load_capture, sample_capture
from pocketrefl.capture import frames as frames_mod
from pocketrefl.capture.frames import open_frames, ordered_map
from pocketrefl.capture.geometry import (
    as_resolution,
    homography_from_corners,
    native_resolution,
    rectify_maps,
    tile_pixels,
)
from pocketrefl.capture.response import linearize_lut
from pocketrefl.capture.sample import (
    TILE_INSET,
    TILE_SATURATED_FRACTION,
    LightOff,
    Samples,
    _ColumnBlock,
    _drop_columns,
    _need_corners,
    _TileSampler,
    robust_mean,
)
from pocketrefl.capture.spec import Capture
from pocketrefl.chart.spec import load_chart


# --- the previous implementation, as the reference ---------------------------------------------
def reference_sample_capture(
    capture: Capture,
    *,
    chart: Any = None,
    resolution: int | tuple[int, int] | None = None,
    progress: bool = True,
    inset: float = TILE_INSET,
) -> Samples:
    """``sample_capture`` before the thread pool and the kernels, verbatim."""
    if chart is None:
        chart = load_chart(capture.chart_spec)
    src = open_frames(capture)
    n_all = len(src)
    h_img, w_img = src.shape[:2]
    max_code = src.max_code
    sat = capture.saturation_for(max_code)
    lut = linearize_lut(capture.camera_response, max_code)
    lut_c = [np.ascontiguousarray(lut[:, c]) for c in range(3)]

    size = np.asarray(capture.target_size_mm, dtype=np.float64)
    Ht = homography_from_corners(
        _need_corners(capture.target_corners_px, capture, "target.corners_px"),
        size,
        file=capture.path,
        field="target.corners_px",
        image_shape=src.shape,
    )
    Hc = homography_from_corners(
        _need_corners(capture.chart_corners_px, capture, "chart.corners_px"),
        chart.size_mm,
        file=capture.path,
        field="chart.corners_px",
        image_shape=src.shape,
    )
    res = native_resolution(Ht, size) if resolution is None else as_resolution(resolution)
    map_x, map_y = rectify_maps(Ht, size, res)
    P = res[0] * res[1]

    # Tile pixels.
    tiles = list(chart.tiles)
    n_t = len(tiles)
    tile_rc = []
    for i, t in enumerate(tiles):
        rr, cc = tile_pixels(Hc, t.rect_mm, inset, image_shape=src.shape)
        if rr.size == 0:
            raise InputError(
                f"chart tile {t.name!r} covers no image pixel",
                file=capture.path,
                field="chart.corners_px",
                value=capture.chart_corners_px.tolist(),
                hint=f"Check the chart corners (tile {i}, rect_mm {list(t.rect_mm)})",
            )
        tile_rc.append((rr, cc))

    # Region of interest of the target: every bilinear tap, so only it is linearized; the tile
    # pixels are gathered from the frame directly.
    fx, fy = np.floor(map_x), np.floor(map_y)
    x0 = int(min(max(0, fx.min()), w_img - 1))
    y0 = int(min(max(0, fy.min()), h_img - 1))
    x1 = int(max(min(w_img, fx.max() + 2), x0 + 1))
    y1 = int(max(min(h_img, fy.max() + 2), y0 + 1))
    wc, hc = x1 - x0, y1 - y0
    ax = (map_x - fx).reshape(-1, 1)  # the texels' places between their taps
    ay = (map_y - fy).reshape(-1, 1)
    tx0 = np.clip(fx.astype(np.int64) - x0, 0, wc - 1).ravel()
    tx1 = np.clip(fx.astype(np.int64) - x0 + 1, 0, wc - 1).ravel()
    ty0 = np.clip(fy.astype(np.int64) - y0, 0, hc - 1).ravel()
    ty1 = np.clip(fy.astype(np.int64) - y0 + 1, 0, hc - 1).ravel()
    taps = [ty0 * wc + tx0, ty0 * wc + tx1, ty1 * wc + tx0, ty1 * wc + tx1]
    flat = np.concatenate([r * w_img + c for r, c in tile_rc])
    counts = np.array([r.size for r, _ in tile_rc], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lut8 = lut.reshape(1, 256, 3) if max_code == 255 else None
    chan = np.arange(3)

    # Frame selection.
    light_off = capture.light_off_frame
    passes = capture.resolve_passes(n_all, light_off)
    cols: list[tuple[int, int]] = []
    for k, p in enumerate(passes):
        cols += [(f, k) for f in range(p.first_frame, p.last_frame + 1) if f != light_off]
    if not cols:
        raise InputError(
            "the passes hold no frame besides the light-off one", file=capture.path, field="passes"
        )
    frame_cols: dict[int, list[int]] = {}
    for j, (f, _) in enumerate(cols):
        frame_cols.setdefault(f, []).append(j)
    needed = set(frame_cols)
    needed |= set(range(n_all)) if light_off is None else {light_off}
    T = len(cols)

    target = np.empty((P, T, 3), dtype=np.float32)
    target_sat = np.zeros((P, T), dtype=np.bool_)
    tvals = np.empty((n_t, T, 3), dtype=np.float32)
    tsat = np.zeros((n_t, T), dtype=np.bool_)
    lamb = chart.index(chart.lambertian.name)
    off: tuple[float, int, NDArray[np.float32], NDArray[np.float32]] | None = None
    lin = np.empty((hc, wc, 3), dtype=np.float32)
    seen = 0

    from rich.progress import Progress

    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("sampling frames", total=len(needed))
        for idx, img in src.frames(sorted(needed)):
            crop = img[y0:y1, x0:x1]
            if lut8 is not None:
                lin = cv2.LUT(crop, lut8)
            else:
                for c in range(3):
                    lin[..., c] = lut_c[c][crop[..., c]]
            v00, v01, v10, v11 = (lin.reshape(-1, 3)[t].astype(np.float64) for t in taps)
            top, bottom = v00 + ax * (v01 - v00), v10 + ax * (v11 - v10)
            rect = (top + ay * (bottom - top)).astype(np.float32)  # bilinear, edge-clamped
            top = np.maximum(np.maximum(crop[..., 0], crop[..., 1]), crop[..., 2])
            clipped = (top >= sat).ravel()
            rsat = clipped[taps[0]] | clipped[taps[1]] | clipped[taps[2]] | clipped[taps[3]]
            codes = img.reshape(-1, 3)[flat]
            tv = lut[codes, chan]
            means = np.stack(
                [robust_mean(tv[s : s + n]) for s, n in zip(starts, counts, strict=True)]
            )
            tclip = codes.max(axis=1) >= sat
            frac = np.add.reduceat(tclip.astype(np.float64), starts) / counts
            for j in frame_cols.get(idx, ()):
                target[:, j] = rect
                target_sat[:, j] = rsat
                tvals[:, j] = means
                tsat[:, j] = frac > TILE_SATURATED_FRACTION
            if light_off is None:
                level = float(means[lamb].mean())
                if off is None or level < off[0]:
                    off = (level, idx, rect.copy(), means.copy())
            elif idx == light_off:
                off = (0.0, idx, rect.copy(), means.copy())
            seen += 1
            bar.advance(task)
    if seen != len(needed) or off is None:  # pragma: no cover - sources raise first
        raise InputError(f"only {seen} of {len(needed)} frames could be read", file=src.path)

    frame_indices = np.array([f for f, _ in cols], dtype=np.int64)
    pass_ids = np.array([k for _, k in cols], dtype=np.int32)
    if light_off is None:
        keep = frame_indices != off[1]
        if not keep.any():
            raise InputError(
                "the passes hold no frame besides the (detected) light-off one",
                file=capture.path,
                field="passes",
            )
        target = _drop_columns(target, keep)
        target_sat = _drop_columns(target_sat, keep)
        tvals = _drop_columns(tvals, keep)
        tsat = _drop_columns(tsat, keep)
        frame_indices, pass_ids = frame_indices[keep], pass_ids[keep]

    return Samples(
        target=target,
        target_saturated=target_sat,
        tiles=tvals,
        tiles_saturated=tsat,
        light_off=LightOff(int(off[1]), light_off is None, off[2], off[3]),
        frame_indices=frame_indices,
        pass_ids=pass_ids,
        passes=passes,
        resolution=res,
        size_mm=size,
        target_homography=Ht,
        chart_homography=Hc,
        tile_names=[t.name for t in tiles],
        tile_roles=[t.role for t in tiles],
        lambertian_index=int(lamb),
        tile_pixel_counts=counts,
        image_shape=(int(h_img), int(w_img)),
        max_code=int(max_code),
        saturation_level=int(sat),
        extra={"capture": capture.path},
    )


# TESTS
def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _assert_samples_equal(got, want):
    for k in ("target", "target_saturated", "tiles", "tiles_saturated", "frame_indices"):
        assert _same(getattr(got, k), getattr(want, k)), k
    assert _same(got.pass_ids, want.pass_ids) and _same(
        got.tile_pixel_counts, want.tile_pixel_counts
    )
    assert got.light_off.frame_index == want.light_off.frame_index
    assert got.light_off.detected == want.light_off.detected
    assert _same(got.light_off.target, want.light_off.target)
    assert _same(got.light_off.tiles, want.light_off.tiles)


def _noisy_capture(folder, *, bits, n_frames, seed, write_light_off=True, light_off=0):
    """A synthetic capture whose frames get heavy noise, ties and clipped pixels."""
    make_capture(
        folder,
        n_frames=n_frames,
        bits=bits,
        response="srgb" if bits == 8 else "linear",
        write_light_off=write_light_off,
        light_off=light_off,
    )
    rng = np.random.default_rng(seed)
    top = 255 if bits == 8 else 65535
    for f in sorted((folder / "frames").glob("*.png")):
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED).astype(np.int64)
        img += rng.integers(-top // 12, top // 12 + 1, img.shape)
        img[rng.random(img.shape[:2]) < 0.03] = top  # clipped pixels
        img[rng.random(img.shape) < 0.02] = 0  # dead channels
        cv2.imwrite(str(f), np.clip(img, 0, top).astype(np.uint8 if bits == 8 else np.uint16))
    return load_capture(folder)


@pytest.mark.parametrize(
    ("bits", "write_light_off", "resolution"),
    [(8, True, None), (8, False, (12, 17)), (16, True, 9), (16, False, None)],
)
def test_sample_capture_equals_serial_reference(tmp_path, bits, write_light_off, resolution):
    cap = _noisy_capture(
        tmp_path, bits=bits, n_frames=9, seed=bits, write_light_off=write_light_off, light_off=4
    )
    want = reference_sample_capture(cap, resolution=resolution, progress=False)
    got = sample_capture(cap, resolution=resolution, progress=False)
    _assert_samples_equal(got, want)
    assert got.tiles_saturated.any() and got.target_saturated.any()


def test_sample_capture_one_worker_and_small_blocks(tmp_path, monkeypatch):
    """The results do not depend on the worker count or on the column-block size."""
    cap = _noisy_capture(tmp_path, bits=8, n_frames=8, seed=3)
    want = reference_sample_capture(cap, resolution=10, progress=False)
    import pocketrefl.capture.sample as sample_mod

    monkeypatch.setattr(frames_mod, "default_workers", lambda: 1)
    monkeypatch.setattr(sample_mod, "_BLOCK_FRAMES", 3)
    _assert_samples_equal(sample_capture(cap, resolution=10, progress=False), want)
    monkeypatch.setattr(frames_mod, "default_workers", lambda: 5)
    _assert_samples_equal(sample_capture(cap, resolution=10, progress=False), want)


def test_sample_capture_restores_cv2_threads(tmp_path):
    cap = _noisy_capture(tmp_path, bits=8, n_frames=3, seed=0)
    n = cv2.getNumThreads()
    sample_capture(cap, resolution=6, progress=False)
    assert cv2.getNumThreads() == n


def test_sample_capture_reports_a_bad_frame_in_order(tmp_path):
    cap = _noisy_capture(tmp_path, bits=8, n_frames=6, seed=0)
    (tmp_path / "frames" / "00003.png").write_bytes(b"not a png")
    with pytest.raises(InputError) as e:
        sample_capture(cap, resolution=6, progress=False)
    assert "00003.png" in str(e.value)


# --- kernels against the per-tile / per-texel numpy definitions ---------------------------------
def _tile_layout(rng, shape, sizes):
    rc = []
    for n in sizes:
        rr = rng.integers(0, shape[0], n)
        cc = rng.integers(0, shape[1], n)
        rc.append((rr, cc))
    return rc


def _ref_tiles(img, rc, lut, sat):
    means, flags = [], []
    for rr, cc in rc:
        codes = img[rr, cc]
        means.append(robust_mean(lut[codes, np.arange(3)]))
        frac = np.add.reduce((codes.max(axis=1) >= sat).astype(np.float64)) / rr.size
        flags.append(frac > TILE_SATURATED_FRACTION)
    return np.stack(means), np.array(flags)


SIZES = [1, 2, 3, 4, 5, 7, 8, 100, 513, 4000]


@pytest.mark.parametrize("max_code", [255, 65535, 1023])
def test_tile_sampler_equals_robust_mean(max_code):
    rng = np.random.default_rng(max_code)
    dt = np.uint8 if max_code == 255 else np.uint16
    img = rng.integers(0, max_code + 1, (60, 80, 3)).astype(dt)
    img[:10] = max_code  # all-saturated tiles where they fall there
    img[10:20, :, 1] = 0
    img[20:30] = rng.integers(0, 4, (10, 80, 3))  # many ties
    luts = [
        linearize_lut("srgb", max_code),
        # not monotonic, with ties between codes: order by value, not by code
        rng.choice([0.0, 0.25, 0.5, 1.0, 3.0], (max_code + 1, 3)).astype(np.float32),
        rng.random((max_code + 1, 3)).astype(np.float32),
    ]
    rc = _tile_layout(rng, img.shape, SIZES)
    rc.append((np.arange(5), np.arange(5)))  # a clipped tile (rows 0-4)
    rc.append((np.full(9, 15), np.arange(9)))  # a tile with a zero channel
    rc.append((np.full(50, 25), np.arange(50)))  # codes 0-3 only
    for lut in luts:
        for sat in (max_code, max_code - 1, 2):
            sampler = _TileSampler(rc, lut, sat, max_code)
            means, flags = sampler(img)
            want_m, want_f = _ref_tiles(img, rc, lut, sat)
            assert _same(means, want_m) and _same(flags, want_f)
            assert flags[len(SIZES)]  # the clipped tile


def test_tile_sampler_hist_and_sort_agree_on_8bit():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    rc = _tile_layout(rng, img.shape, SIZES[:-1])
    lut = rng.random((256, 3)).astype(np.float32)
    a = _TileSampler(rc, lut, 250, 255)
    b = _TileSampler(rc, lut, 250, 255)
    b.order = None  # the sorting kernel
    assert a.order is not None
    for x, y in zip(a(img), b(img), strict=True):
        assert _same(x, y)


@pytest.mark.parametrize("dt", [np.uint8, np.uint16])
def test_texel_clipped_equals_numpy(dt):
    rng = np.random.default_rng(1)
    top = np.iinfo(dt).max
    img = rng.integers(0, top + 1, (50, 70, 3)).astype(dt)
    crop = img[5:45, 3:60]  # a strided view, as in sample_capture
    h, w = crop.shape[:2]
    P = 999
    ty0, tx0 = rng.integers(0, h, P), rng.integers(0, w, P)
    ty1, tx1 = np.minimum(ty0 + 1, h - 1), np.minimum(tx0 + 1, w - 1)
    for sat in (top, int(top * 0.9), 0, top // 2):
        out = np.empty(P, bool)
        _kernels.texel_clipped(crop, ty0, ty1, tx0, tx1, sat, out)
        top_c = np.maximum(np.maximum(crop[..., 0], crop[..., 1]), crop[..., 2])
        clipped = (top_c >= sat).ravel()
        taps = [ty0 * w + tx0, ty0 * w + tx1, ty1 * w + tx0, ty1 * w + tx1]
        want = clipped[taps[0]] | clipped[taps[1]] | clipped[taps[2]] | clipped[taps[3]]
        assert _same(out, want)


def test_column_block_writes_like_column_assignment():
    rng = np.random.default_rng(2)
    P, T = 37, 11
    target = np.full((P, T, 3), np.nan, np.float32)
    target_sat = np.zeros((P, T), bool)
    want = target.copy()
    want_sat = target_sat.copy()
    block = _ColumnBlock(target, target_sat, 3)
    col_lists = [[0], [1, 5], [2], [3], [4, 6, 7], [8], [9], [10]]  # a frame may fill two columns
    for cols in col_lists:
        rect = rng.random((P, 3)).astype(np.float32)
        rsat = rng.random(P) < 0.5
        block.add(rect, rsat, cols)
        for j in cols:
            want[:, j] = rect
            want_sat[:, j] = rsat
    block.flush()
    assert _same(target, want) and _same(target_sat, want_sat)


# --- the ordered thread pool -------------------------------------------------------------------
def test_ordered_map_keeps_order_and_bounds_the_work_in_flight():
    lock = threading.Lock()
    state = {"now": 0, "max": 0}

    def task(i):
        def run():
            with lock:
                state["now"] += 1
                state["max"] = max(state["max"], state["now"])
            time.sleep(0.002 * ((7 * i) % 5))  # finish out of order
            with lock:
                state["now"] -= 1
            return i * i

        return run

    got = list(ordered_map(((i, task(i)) for i in range(40)), workers=4, depth=3))
    assert got == [(i, i * i) for i in range(40)]
    assert 1 <= state["max"] <= 3
    assert list(ordered_map(((i, task(i)) for i in range(5)), workers=1, depth=3)) == [
        (i, i * i) for i in range(5)
    ]


def test_ordered_map_raises_in_order_and_stops():
    started = []

    def task(i):
        def run():
            started.append(i)
            if i == 5:
                raise ValueError("frame 5")
            return i

        return run

    seen = []
    with pytest.raises(ValueError, match="frame 5"):
        for _k, v in ordered_map(((i, task(i)) for i in range(1000)), workers=2, depth=4):
            seen.append(v)
    assert seen == [0, 1, 2, 3, 4]
    assert max(started) < 5 + 4 + 2  # no more than the look-ahead was started


def test_frame_source_map_equals_frames(tmp_path):
    cap = _noisy_capture(tmp_path, bits=16, n_frames=6, seed=1)
    src = open_frames(cap)
    want = [(i, img.sum(dtype=np.int64)) for i, img in src.frames([1, 4, 5])]
    for workers in (1, 2, 3):
        got = list(src.map(lambda i, img: img.sum(dtype=np.int64), [5, 1, 4], workers=workers))
        assert got == want
    with pytest.raises(InputError):
        list(src.map(lambda i, img: 0, [99]))


def test_sample_video_capture_equals_serial_reference(tmp_path):
    """A video is decoded in the calling thread and processed in the workers."""
    import json

    av = pytest.importorskip("av")
    codec = next((c for c in ("ffv1", "libx264", "mpeg4") if c in av.codecs_available), None)
    if codec is None:
        pytest.skip("PyAV has no usable encoder")
    cap = _noisy_capture(tmp_path, bits=8, n_frames=7, seed=11)
    frames = [cv2.imread(str(f))[..., ::-1] for f in sorted((tmp_path / "frames").glob("*.png"))]
    with av.open(str(tmp_path / "clip.mkv"), "w") as c:
        s = c.add_stream(codec, rate=10)
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "yuv444p" if codec == "ffv1" else "yuv420p"
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    d = json.loads((tmp_path / "capture.json").read_text())
    del d["frames"]
    d["video"] = "clip.mkv"
    (tmp_path / "capture.json").write_text(json.dumps(d))
    cap = load_capture(tmp_path)
    want = reference_sample_capture(cap, resolution=11, progress=False)
    _assert_samples_equal(sample_capture(cap, resolution=11, progress=False), want)


@pytest.mark.parametrize("bits", [8, 16])
def test_rectifier_agrees_with_cv2_remap(bits):
    """The rectifier's bilinear blend against OpenCV's (``cv2.remap``, INTER_LINEAR, replicated
    borders) on the linearized image: the same up to float32 rounding, maps running past the
    image's edges included."""
    from pocketrefl.capture.sample import Rectifier

    rng = np.random.default_rng(bits)
    top = 2**bits - 1
    img = rng.integers(0, top + 1, size=(23, 31, 3)).astype(np.uint8 if bits == 8 else np.uint16)
    lut = np.sort(rng.random((top + 1, 3)), axis=0).astype(np.float32)
    yy, xx = np.mgrid[0:17, 0:19].astype(np.float64)
    map_x = -1.7 + xx * (33.5 / 18) + 0.3 * np.sin(yy)  # from beyond the left to the right edge
    map_y = -0.9 + yy * (24.2 / 16) + 0.2 * np.cos(xx)
    rect = Rectifier.from_maps(map_x, map_y, img.shape[:2], lut, top)
    got, _ = rect(img[rect.y0 : rect.y1, rect.x0 : rect.x1])
    lin = np.stack([lut[img[..., c], c] for c in range(3)], axis=-1)
    want = cv2.remap(
        lin, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )  # fmt: skip
    np.testing.assert_allclose(got.reshape(want.shape), want, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("bits", [8, 16])
def test_window_resample_equals_the_whole_map_rectifier(bits):
    """A window's samples and clipping flags of many frames (one fused kernel, texel-major, as
    the tile store reads them) against the whole map's per-frame rectifier and its
    ``texel_clipped``, bit for bit: frames in any order, repeated, clipping levels that flag
    none, some and every texel."""
    from pocketrefl.capture.sample import Rectifier

    rng = np.random.default_rng(40 + bits)
    top = 2**bits - 1
    F = 7
    img = rng.integers(0, top + 1, size=(F, 23, 31, 3)).astype(np.uint8 if bits == 8 else np.uint16)
    lut = np.sort(rng.random((top + 1, 3)), axis=0).astype(np.float32)
    yy, xx = np.mgrid[0:37, 0:41].astype(np.float64)  # denser than the image's pixels
    map_x = -1.2 + xx * (31.9 / 40) + 0.3 * np.sin(yy / 3)
    map_y = -0.6 + yy * (23.1 / 36) + 0.2 * np.cos(xx / 4)
    pos = np.array([3, 0, 6, 6, 1, 2], np.int64)
    for sat in (top, int(np.percentile(img, 97)), 0):
        rect = Rectifier.from_maps(map_x, map_y, img.shape[1:3], lut, sat)
        crops = img[:, rect.y0 : rect.y1, rect.x0 : rect.x1]
        r0, r1, c0, c1 = 5, 30, 2, 39
        win = rect.window(r0, r1, c0, c1)
        ya, yb, xa, xb = win.box
        box = np.ascontiguousarray(crops[:, ya:yb, xa:xb])
        n = (r1 - r0) * (c1 - c0)
        out = np.empty((n, pos.size, 3), np.float32)
        out_sat = np.empty((n, pos.size), bool)
        win.resample(box, pos, out, out_sat)
        for t, f in enumerate(pos.tolist()):
            want, want_sat = rect(crops[f])
            want = want.reshape(37, 41, 3)[r0:r1, c0:c1].reshape(n, 3)
            want_sat = want_sat.reshape(37, 41)[r0:r1, c0:c1].ravel()
            assert _same(out[:, t], want)
            assert _same(out_sat[:, t], want_sat)
        if sat == 0:
            assert out_sat.all()
