"""The tile store holds, bit for bit, the window rows of the in-memory sampling pass."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pocketrefl.capture.sample import sample_capture
from pocketrefl.capture.spec import load_capture
from pocketrefl.scale.store import TileStore


def _detected_light_off(capture, folder):
    """The capture without its light_off_frame and passes: the light-off frame is detected
    (the darkest Lambertian tile) and its column dropped after the pass."""
    folder.mkdir()
    for f in capture.iterdir():
        if f.name != "capture.json":
            (folder / f.name).symlink_to(f)
    doc = json.loads((capture / "capture.json").read_text())
    del doc["light_off_frame"], doc["passes"]
    (folder / "capture.json").write_text(json.dumps(doc))
    return folder


@pytest.mark.parametrize("detected", [False, True])
def test_store_tiles_equal_the_in_memory_samples(res, scale_capture, tmp_path, detected):
    folder = _detected_light_off(scale_capture, tmp_path / "cap") if detected else scale_capture
    cap = load_capture(folder)
    whole = sample_capture(cap, resolution=res, progress=False)
    store = TileStore(tmp_path / "samples", 16)
    assert not store.complete
    meta = sample_capture(cap, resolution=res, progress=False, sink=store)
    store.seal(meta.light_off.target)
    assert store.complete and meta.target.shape == (0, whole.n_frames, 3)
    assert whole.light_off.detected is detected and meta.light_off.frame_index == (
        whole.light_off.frame_index
    )
    np.testing.assert_array_equal(meta.tiles, whole.tiles)
    np.testing.assert_array_equal(meta.frame_indices, whole.frame_indices)
    again = TileStore(tmp_path / "samples", 16)  # reopened from its index
    assert [t.window_shape for t in again.tiles] == [t.window_shape for t in store.tiles]
    for t in again.tiles:
        s = again.tile_samples(meta, t.index)
        pix = t.window_pixels(res[1])
        assert s.resolution == t.window_shape
        np.testing.assert_array_equal(s.target, whole.target[pix])
        np.testing.assert_array_equal(s.target_saturated, whole.target_saturated[pix])
        np.testing.assert_array_equal(s.light_off.target, whole.light_off.target[pix])


def test_gather_tile_is_numpy_fancy_indexing():
    from pocketrefl.scale._kernels import gather_tile

    rng = np.random.default_rng(4)
    n, P = 5, 97
    rect = rng.random((n, P, 3), dtype=np.float32)
    sat = rng.random((n, P)) < 0.3
    pix = rng.choice(P, 41, replace=False).astype(np.int64)
    vals = np.empty((41, n, 3), np.float32)
    flags = np.empty((41, n), np.uint8)
    gather_tile(rect, sat, pix, vals, flags)
    np.testing.assert_array_equal(vals, rect[:, pix].transpose(1, 0, 2))
    np.testing.assert_array_equal(flags.view(bool), sat[:, pix].T)


def test_store_reads_back_columns_in_any_block_order(tmp_path):
    """Blocks whose columns are not one run (a frame in two passes) and a dropped column."""
    rng = np.random.default_rng(6)
    res, T = (10, 17), 7
    P = res[0] * res[1]
    full = rng.random((P, T, 3), dtype=np.float32)
    full_sat = rng.random((P, T)) < 0.3
    store = TileStore(tmp_path, 8)
    store.start(res, T)
    for cols in ([0, 4], [1, 5], [2, 3], [6]):
        c = np.array(cols)
        store.write(full[:, c].transpose(1, 0, 2), full_sat[:, c].T, c)
    keep = np.ones(T, bool)
    keep[3] = False
    store.finish(keep)
    off = rng.random((P, 3), dtype=np.float32)
    store.seal(off)
    for t in store.tiles:
        pix = t.window_pixels(res[1])
        target, sat, o = store.load(t.index)
        np.testing.assert_array_equal(target, full[pix][:, keep])
        np.testing.assert_array_equal(sat, full_sat[pix][:, keep])
        np.testing.assert_array_equal(o, off[pix])
