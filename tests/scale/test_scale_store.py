"""The tile store holds, bit for bit, the window rows of the in-memory sampling pass."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


@pytest.mark.parametrize("codes", [False, True])
@pytest.mark.parametrize("detected", [False, True])
def test_store_tiles_equal_the_in_memory_samples(res, scale_capture, tmp_path, detected, codes):
    """Both kinds of store: the float samples of every tile's window, or the codes of the
    target's image window resampled per tile (``codes``, what ``solve_tiled`` uses)."""
    folder = _detected_light_off(scale_capture, tmp_path / "cap") if detected else scale_capture
    cap = load_capture(folder)
    whole = sample_capture(cap, resolution=res, progress=False)
    store = TileStore(tmp_path / "samples", 16, codes=codes)
    assert not store.complete
    meta = sample_capture(cap, resolution=res, progress=False, sink=store)
    store.seal(meta.light_off.target)
    assert store.complete and meta.target.shape == (0, whole.n_frames, 3)
    assert whole.light_off.detected is detected and meta.light_off.frame_index == (
        whole.light_off.frame_index
    )
    np.testing.assert_array_equal(meta.tiles, whole.tiles)
    np.testing.assert_array_equal(meta.frame_indices, whole.frame_indices)
    again = TileStore(tmp_path / "samples", 16, codes=not codes)  # reopened from its index
    assert again.wants_codes is codes  # as stored, whatever is asked for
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


def _scatter_reference(vals, flags, lengths, cols, keep, n):
    """The block-by-block slicing the store used before its kernel (the obvious version)."""
    t_all = keep.size
    target = np.empty((n, t_all, 3), np.float32)
    sat = np.zeros((n, t_all), bool)
    a = 0
    for nb, c0 in zip(lengths.tolist(), (np.cumsum(lengths) - lengths).tolist(), strict=True):
        c = cols[c0 : c0 + nb]
        target[:, c] = vals[a * n * 3 : (a + nb) * n * 3].reshape(n, nb, 3)
        sat[:, c] = flags[a * n : (a + nb) * n].reshape(n, nb).view(bool)
        a += nb
    return target[:, keep], sat[:, keep]


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 150),
    lengths=st.lists(st.integers(1, 6), min_size=1, max_size=9),
    seed=st.integers(0, 2**16),
)
def test_scatter_blocks_is_the_block_slicing(n, lengths, seed):
    """Any block lengths, columns in any order across blocks, dropped columns, > 64 texels."""
    from pocketrefl.scale._kernels import scatter_blocks

    rng = np.random.default_rng(seed)
    lengths = np.array(lengths, np.int64)
    t_all = int(lengths.sum())
    cols = rng.permutation(t_all).astype(np.int64)
    keep = rng.random(t_all) < 0.8
    vals = rng.random(n * t_all * 3, dtype=np.float32)
    flags = (rng.random(n * t_all) < 0.3).astype(np.uint8)
    dest = np.full(t_all, -1, np.int64)
    dest[keep] = np.arange(int(keep.sum()))
    target = np.empty((n, int(keep.sum()), 3), np.float32)
    sat = np.empty((n, int(keep.sum())), bool)
    scatter_blocks(vals, flags, lengths, cols, dest, target, sat)
    want_t, want_s = _scatter_reference(vals, flags, lengths, cols, keep, n)
    np.testing.assert_array_equal(target, want_t)
    np.testing.assert_array_equal(sat, want_s)


def _small_store(tmp_path):
    rng = np.random.default_rng(8)
    res, T = (10, 17), 4
    store = TileStore(tmp_path, 8)
    store.start(res, T)
    full = rng.random((res[0] * res[1], T, 3), dtype=np.float32)
    return store, full


def test_a_writer_error_is_raised_by_finish_and_the_store_stays_incomplete(tmp_path, monkeypatch):
    from pocketrefl.scale import store as store_mod

    store, full = _small_store(tmp_path)

    def broken(*args):
        raise OSError("disk full")

    monkeypatch.setattr(store_mod._kernels, "gather_tile", broken)
    store.write(full[:, :2].transpose(1, 0, 2), np.zeros((2, full.shape[0]), bool), np.arange(2))
    with pytest.raises(OSError, match="disk full"):
        store.finish(np.ones(4, bool))
    with pytest.raises(OSError, match="disk full"):
        store.seal(np.zeros((full.shape[0], 3), np.float32))
    assert not store.complete
    store.close()  # idempotent


def test_write_before_start_is_an_error(tmp_path):
    store = TileStore(tmp_path, 8)
    with pytest.raises(RuntimeError, match="before start"):
        store.write(np.zeros((1, 4, 3), np.float32), np.zeros((1, 4), bool), np.arange(1))


def test_a_truncated_tile_file_is_a_clear_error(tmp_path):
    from pocketrefl._shared.errors import InputError

    store, full = _small_store(tmp_path)
    store.write(full.transpose(1, 0, 2), np.zeros((4, full.shape[0]), bool), np.arange(4))
    store.finish(np.ones(4, bool))
    store.seal(np.zeros((full.shape[0], 3), np.float32))
    f32 = store.files(1)[0]
    f32.write_bytes(f32.read_bytes()[:-12])
    with pytest.raises(InputError, match="incomplete") as e:
        store.load(1)
    assert str(f32) in str(e.value)
    np.testing.assert_array_equal(store.load(0)[0], full[store.tiles[0].window_pixels(17)])


def test_warm_files_reads_and_skips_missing_files(tmp_path):
    from pocketrefl.scale.store import warm_files

    f = tmp_path / "a.bin"
    f.write_bytes(b"x" * 100_000)
    warm_files([tmp_path / "missing.bin", f], chunk=4096)  # no error
    store, _ = _small_store(tmp_path / "s")
    th = store.prefetch(0)
    th.join(5)
    assert not th.is_alive()
    store.close()


def test_an_index_that_misses_a_column_is_a_clear_error(tmp_path):
    from pocketrefl._shared.errors import InputError

    store, full = _small_store(tmp_path)
    store.write(full.transpose(1, 0, 2), np.zeros((4, full.shape[0]), bool), np.arange(4))
    store.finish(np.ones(4, bool))
    store.seal(np.zeros((full.shape[0], 3), np.float32))
    with np.load(tmp_path / "index.npz") as z:
        doc = dict(z)
    doc["cols"] = np.array([0, 1, 1, 3])  # column 2 never written
    np.savez(tmp_path / "index.npz", **doc)
    with pytest.raises(InputError, match="every column once") as e:
        store.load(0)
    assert "index.npz" in str(e.value)


def test_a_truncated_codes_file_is_a_clear_error(res, scale_capture, tmp_path):
    from pocketrefl._shared.errors import InputError

    cap = load_capture(scale_capture)
    store = TileStore(tmp_path / "samples", 16, codes=True)
    meta = sample_capture(cap, resolution=res, progress=False, sink=store)
    store.seal(meta.light_off.target)
    codes = tmp_path / "samples" / "codes.bin"
    codes.write_bytes(codes.read_bytes()[:-3])
    with pytest.raises(InputError, match="incomplete") as e:
        TileStore(tmp_path / "samples", 16).load(0)
    assert str(codes) in str(e.value)


def test_a_codes_store_is_a_fraction_of_the_float_samples(res, scale_capture, tmp_path):
    """The point of the codes store: the target's image window in codes, not the map's texels
    in float32 (and a flag), when the map is finer than the image."""
    cap = load_capture(scale_capture)
    sizes = {}
    for codes in (False, True):
        store = TileStore(tmp_path / str(codes), 16, codes=codes)
        meta = sample_capture(cap, resolution=(2 * res[0], 2 * res[1]), progress=False, sink=store)
        store.seal(meta.light_off.target)
        sizes[codes] = sum(f.stat().st_size for f in (tmp_path / str(codes)).iterdir())
    assert sizes[True] < 0.5 * sizes[False], sizes
