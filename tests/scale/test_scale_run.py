"""Tiled, resumed and Dask runs give, bit for bit, the in-memory reconstruction's maps."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pocketrefl.scale.run as run
from pocketrefl.pipeline import reconstruct
from pocketrefl.scale.store import TileStore

MAPS = ("diffuse", "specular", "lobe_index", "lobe_weight", "residual", "extra_maps")


def assert_same_maps(a, b):
    for name in MAPS:
        x, y = getattr(a.svbrdf, name), getattr(b.svbrdf, name)
        if name == "extra_maps":
            assert x.keys() == y.keys()
            for k in x:
                np.testing.assert_array_equal(x[k], y[k], err_msg=k)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.reference == b.reference
    np.testing.assert_array_equal(a.neighbourhoods, b.neighbourhoods)


def _method(path: Path) -> dict:
    return json.loads((path / "svbrdf.json").read_text())["method"]


@pytest.fixture(scope="module")
def tiled(res, scale_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiled") / "svbrdf"
    return reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)


def test_tiled_equals_in_memory(in_memory, tiled):
    assert tiled.diagnostics["tiles"] == 6  # rows 0-16-33 (lone halo row merged) x cols 0-16-32-42
    assert_same_maps(in_memory, tiled)
    assert not run.work_folder(tiled.path).exists(), "the work folder goes once the result is in"
    assert _method(tiled.path)["frames"] == in_memory.diagnostics["frames"]


def test_full_search_tiles_too(scale_capture):
    small = (17, 21)  # per-texel paths: any cut will do, a small map is enough
    a = reconstruct(scale_capture, None, resolution=small, search="full", progress=False)
    b = reconstruct(
        scale_capture, None, resolution=small, search="full", tile_size=8, progress=False
    )
    assert_same_maps(a, b)


def test_bounded_fit_tiles_too(clipped_capture, tmp_path):
    small = (17, 21)
    drop = reconstruct(clipped_capture, None, resolution=small, progress=False)
    a = reconstruct(clipped_capture, None, resolution=small, clipped="bound", progress=False)
    out = tmp_path / "svbrdf"
    b = reconstruct(
        clipped_capture, out, resolution=small, clipped="bound", tile_size=8, progress=False
    )
    assert_same_maps(a, b)
    assert _method(out)["clipped"] == "bound"
    # the bounds change the texels with clipped samples, and only those
    clipped = drop.svbrdf.extra_maps["dropped"] > 0
    changed = np.any(drop.svbrdf.specular != a.svbrdf.specular, axis=-1)
    assert clipped.sum() >= 20
    assert changed.sum() >= clipped.sum() // 2
    assert not changed[~clipped].any()


def test_dask_local_cluster_equals_local(res, scale_capture, in_memory, tmp_path, monkeypatch):
    monkeypatch.setattr(run, "LOCAL_PROCESSES", False)  # 2 in-process workers: quick to start
    r = reconstruct(
        scale_capture, tmp_path / "dask", resolution=res, tile_size=16, workers=2, progress=False
    )
    assert r.diagnostics["tiles_run"] == 6
    assert_same_maps(in_memory, r)


class Boom(Exception):
    """Stands for the run being killed."""


def _fail_on_call(monkeypatch, target, name, n):
    real = getattr(target, name)
    calls = []

    def wrapped(*args, **kwargs):
        calls.append(1)
        if len(calls) == n:
            raise Boom
        return real(*args, **kwargs)

    monkeypatch.setattr(target, name, wrapped)
    return calls


def test_resume_after_a_failed_tile(res, scale_capture, in_memory, tmp_path, monkeypatch):
    out = tmp_path / "svbrdf"
    _fail_on_call(monkeypatch, run, "run_tile", 4)
    with pytest.raises(Boom):
        reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    assert not out.exists(), "no output folder before the run is complete"
    work = run.work_folder(out)
    assert sorted(p.name for p in (work / "tiles").iterdir()) == [f"{k:05d}.npz" for k in range(3)]
    monkeypatch.undo()
    again = reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    assert again.diagnostics["tiles_run"] == 3 and not again.diagnostics["resampled"]
    assert_same_maps(in_memory, again)


def test_resume_after_a_failed_sampling_pass(res, scale_capture, in_memory, tmp_path, monkeypatch):
    import pocketrefl.capture.sample as sample_mod

    out = tmp_path / "svbrdf"
    monkeypatch.setattr(sample_mod, "_BLOCK_BYTES", 1)  # one frame per block: many writes
    _fail_on_call(monkeypatch, TileStore, "write_codes", 2)
    with pytest.raises(Boom):
        reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    assert not TileStore(run.work_folder(out) / "samples", 16).complete
    monkeypatch.undo()
    again = reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    assert again.diagnostics["resampled"] and again.diagnostics["tiles_run"] == 6
    assert_same_maps(in_memory, again)


def test_other_arguments_or_no_resume_start_afresh(res, scale_capture, tmp_path, monkeypatch):
    out = tmp_path / "svbrdf"
    _fail_on_call(monkeypatch, run, "run_tile", 2)
    with pytest.raises(Boom):
        reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    monkeypatch.undo()
    r = reconstruct(scale_capture, out, resolution=res, tile_size=16, seed=1, progress=False)
    assert r.diagnostics["resampled"] and r.diagnostics["tiles_run"] == 6
    assert _method(out)["n_neighbourhoods"] == r.diagnostics["n_neighbourhoods"]
    _fail_on_call(monkeypatch, run, "run_tile", 2)
    with pytest.raises(Boom):
        reconstruct(scale_capture, out, resolution=res, tile_size=16, progress=False)
    monkeypatch.undo()
    r = reconstruct(scale_capture, out, resolution=res, tile_size=16, resume=False, progress=False)
    assert r.diagnostics["resampled"] and r.diagnostics["tiles_run"] == 6


_CHILD = """
import sys
from pocketrefl.pipeline import reconstruct
res = (int(sys.argv[3]), int(sys.argv[4]))
reconstruct(sys.argv[1], sys.argv[2], resolution=res, tile_size=8, progress=False)
"""


@pytest.mark.slow
def test_killed_process_resumes_to_the_same_result(res, scale_capture, in_memory, tmp_path):
    """SIGKILL (no clean-up at all) in the middle of the tiles, then the same command again."""
    out = tmp_path / "svbrdf"
    tiles = run.work_folder(out) / "tiles"
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(scale_capture), str(out), *map(str, res)]
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and child.poll() is None:
            if tiles.is_dir() and len(list(tiles.glob("[0-9]*.npz"))) >= 3:
                break
            time.sleep(0.01)
        assert child.poll() is None, "the child finished before it could be killed"
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert not out.exists()
    done = len(list(tiles.glob("[0-9]*.npz")))
    again = reconstruct(scale_capture, out, resolution=res, tile_size=8, progress=False)
    assert again.diagnostics["tiles_run"] == again.diagnostics["tiles"] - done
    assert_same_maps(in_memory, again)


def test_default_tiling_follows_the_sample_size(scale_capture):
    from pocketrefl.capture.spec import load_capture

    cap = load_capture(scale_capture)
    frames = 121  # 120 pass frames and the light-off frame
    assert run.choose_tile_size(cap, (33, 42), None) is None  # 2 MB of samples: in memory
    side = int(np.ceil(np.sqrt(run.IN_MEMORY_BYTES / (13 * frames)))) + 1
    assert run.choose_tile_size(cap, (side, side), None) == 128
    assert run.choose_tile_size(cap, (side - 2, side - 2), None) is None
    assert run.choose_tile_size(cap, (33, 42), None, workers=2) == 128
    assert run.choose_tile_size(cap, (33, 42), 64) == 64
