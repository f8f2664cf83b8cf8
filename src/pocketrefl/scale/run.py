"""A capture reconstructed tile by tile: bounded memory, resumable, locally or on Dask.

:func:`solve_tiled` is what :func:`pocketrefl.pipeline.reconstruct` runs when it tiles
(docs/scale.md):

1. **Sample once**: one streaming pass over the frames (:func:`~pocketrefl.capture.sample.
   sample_capture` with a :class:`~.store.TileStore` sink of codes) writes the codes of the
   target's image window to the work folder; only a few blocks of frames are in memory.
2. **Tiles**: each tile's window is resampled from them and run through exactly the untiled chain
   (:func:`pocketrefl.pipeline.reconstruct_samples`: calibrate, align, reconstruct); the
   owned texels' results are written to ``tiles/NNNNN.npz`` as the tile finishes. The layout
   (:mod:`.tiles`) makes each texel's result that of the untiled run, bit for bit, whatever
   the tile size, order or machine.
3. **Assemble** the owned parts into one :class:`~pocketrefl.reconstruct.solve.SolveResult`.

The work folder is ``.<out name>.work`` beside the output folder. ``manifest.json`` there
records the run's arguments; a run started again with the same arguments reuses the stored
samples (if their pass finished) and the finished tiles, so a run killed at any moment and
restarted gives the uninterrupted result. Different arguments start the work afresh. The
pipeline removes the work folder once the SVBRDF folder is written (atomically).

With ``workers`` or ``scheduler`` the tile tasks run on a ``dask.distributed`` cluster (a
``LocalCluster`` of ``workers`` processes, or the scheduler at ``scheduler``); the workers read
the capture and the work folder from the same paths (a shared file system on a real cluster).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import pickle
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_path, write_json_atomic
from .._shared.progress import Timings, console, progress_bar
from ..reconstruct.solve import SolveResult
from .store import TileStore

__all__ = ["TileParams", "solve_tiled", "work_folder", "run_tile"]

#: SolveResult fields, stored per tile.
_FIELDS = tuple(f.name for f in fields(SolveResult))
#: Chart-side results, the same for every tile (taken from the first tile).
_CHART = ("neighbourhoods", "a", "B", "B_sat")

#: numba's parallel kernels must not be entered from two threads of one process at once (the
#: workqueue threading layer aborts): tile tasks of one process (an in-process Dask cluster,
#: several worker threads) take turns; separate processes do not share it.
_TASK_LOCK = threading.Lock()
#: Version of the sample store's contents (2: codes resampled by the project's own bilinear
#: kernel, ``capture._kernels.rectify_frames``; 1 had cv2.remap). Part of the manifest.
SAMPLES_SCHEME = 2
#: The chart side of the tiles run in this process (``reconstruct_samples(chart_cache=)``):
#: the same for every tile of a map; a few maps' worth kept.
_CHART_CACHE: dict[Any, Any] = {}


@dataclass(frozen=True)
class TileParams:
    """The reconstruction options a tile task needs (those of :func:`reconstruct_samples`)."""

    k: int = 8
    n_candidates: int = 10_000
    align: bool = True
    repair: bool = True
    seed: int = 0
    band: int | None = None
    search: str = "grid"
    references: str = "chart"
    clipped: str = "drop"
    device: str = "cpu"
    neighbourhoods: str = "drawn"


def work_folder(out: str | Path) -> Path:
    """The work folder of a run writing ``out``: ``.<name>.work`` beside it."""
    out = Path(out)
    return out.parent / f".{out.name}.work"


def _manifest(capture_json: Path, resolution: Any, tile_size: int, params: TileParams) -> dict:
    from .. import __version__

    return {
        "capture": str(capture_json.resolve()),
        "capture_sha256": hashlib.sha256(capture_json.read_bytes()).hexdigest(),
        "resolution": None if resolution is None else np.atleast_1d(resolution).tolist(),
        "tile_size": int(tile_size),
        "params": asdict(params),
        "version": __version__,
        # how the stored samples are made: a work folder of another scheme starts afresh
        "samples": SAMPLES_SCHEME,
        # what a tile's file holds: tiles written by a version with other fields start afresh
        "tile_fields": list(_FIELDS),
    }


def _prepare(work: Path, manifest: dict, resume: bool, progress: bool) -> None:
    """Reuse ``work`` if it holds the same run (and ``resume``), else start it afresh."""
    mf = work / "manifest.json"
    if work.exists():
        same = False
        with contextlib.suppress(OSError, ValueError):
            same = json.loads(mf.read_text()) == manifest
        if resume and same:
            if progress:
                console.print(f"resuming the work in [bold]{work}[/]")
            return
        shutil.rmtree(work)
    (work / "tiles").mkdir(parents=True)
    write_json_atomic(mf, manifest)


def _tile_file(work: Path, k: int) -> Path:
    return work / "tiles" / f"{k:05d}.npz"


def run_tile(work: str, k: int, capture: str, params: dict[str, Any]) -> dict[str, float]:
    """One tile task: read tile ``k``'s window, reconstruct it, write its owned texels.

    Runs anywhere the paths resolve (the calling process or a Dask worker); returns the
    task's seconds per stage. Its file ``tiles/NNNNN.npz`` is written atomically.
    """
    from ..capture.spec import load_capture
    from ..chart import load_chart
    from ..pipeline import _json_ready, locality_key, reconstruct_samples

    with _TASK_LOCK:
        w = Path(work)
        timings = Timings()
        with timings.stage("read"):
            chart = load_chart(load_capture(capture).chart_spec)
            with open(w / "samples" / "meta.pkl", "rb") as fh:
                meta = pickle.load(fh)
            store = TileStore(w / "samples", meta.extra["tile_size"])
            samples = store.tile_samples(meta, k)
        if len(_CHART_CACHE) > 4:
            _CHART_CACHE.clear()
        if params.get("references") == "local":  # estimated once for the map (solve_tiled)
            key = locality_key(samples)
            if key not in _CHART_CACHE and (w / "locality.pkl").is_file():
                with open(w / "locality.pkl", "rb") as fh:
                    _CHART_CACHE[key] = pickle.load(fh)
        sol, diag = reconstruct_samples(
            samples,
            chart,
            timings=timings,
            progress=False,
            overwrite_samples=True,
            chart_cache=_CHART_CACHE,
            **params,
        )
        t = store.tiles[k]
        wr, wc = t.window_shape
        rr, cc = t.owned_shape
        arrays = {}
        for name in _FIELDS:
            v = getattr(sol, name)
            arrays[name] = v.reshape(wr, wc, *v.shape[1:])[:rr, :cc]
        for name in _CHART:
            arrays[name] = np.asarray(diag[name])
        arrays["reference"] = np.array(diag["reference"])
        arrays["references"] = np.array(diag["references"])
        arrays["locality"] = np.array(json.dumps(_json_ready(diag["locality"])))
        with atomic_path(_tile_file(w, k)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        return dict(timings.stages)


@contextlib.contextmanager
def _dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client`` of the scheduler, or of a LocalCluster of ``workers``."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:  # pragma: no cover - the dask extra is in the test extra
        raise InputError(
            "--workers/--scheduler need dask.distributed",
            hint='Install the extra: pip install "pocketrefl[dask]"',
        ) from e
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=int(workers or 1),
            threads_per_worker=1,
            processes=LOCAL_PROCESSES,
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


#: Whether ``workers=N`` starts worker processes (True; tests set False for speed).
LOCAL_PROCESSES = True


def _run_tiles(
    work: Path,
    pending: list[int],
    capture: str,
    params: TileParams,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
    store: TileStore | None = None,
) -> list[dict[str, float]]:
    """Run the pending tile tasks, locally in order or on Dask; their stage timings.

    Locally, the next tile's files are read ahead (``store.prefetch``) while a tile computes:
    its read then comes from the page cache, not the disk.
    """
    out: list[dict[str, float]] = []
    p = asdict(params)
    with progress_bar(progress) as bar:
        task = bar.add_task("tiles", total=len(pending))
        if workers is None and scheduler is None:
            for i, k in enumerate(pending):
                ahead = None
                if store is not None and i + 1 < len(pending):
                    ahead = store.prefetch(pending[i + 1])
                out.append(run_tile(str(work), k, capture, p))
                if ahead is not None:
                    ahead.join()
                bar.update(task, advance=1)
            return out
        from distributed import as_completed

        with _dask_client(workers, scheduler) as client:
            futures = client.map(
                run_tile, [str(work)] * len(pending), pending, capture=capture, params=p, pure=False
            )
            for fut in as_completed(futures):
                out.append(fut.result())
                bar.update(task, advance=1)
    return out


def _sample(cap: Any, chart: Any, work: Path, resolution: Any, tile_size: int, progress: bool):
    """The sampling pass into the work folder's store (skipped if a finished one is there)."""
    from ..capture.sample import sample_capture

    folder = work / "samples"
    store = TileStore(folder, tile_size, codes=True)
    if store.complete:
        with open(folder / "meta.pkl", "rb") as fh:
            return pickle.load(fh), store, False
    try:
        meta = sample_capture(
            cap, chart=chart, resolution=resolution, progress=progress, sink=store
        )
    finally:
        store.close()  # the writer thread stops, whether the pass finished or raised
    off = meta.light_off.target
    meta.light_off.target = np.zeros((0, 3), np.float32)
    meta.extra["tile_size"] = int(tile_size)
    with atomic_path(folder / "meta.pkl") as tmp:
        tmp.write_bytes(pickle.dumps(meta))
    store.seal(off)  # last: marks the store complete
    return meta, store, True


def _assemble(work: Path, store: TileStore) -> tuple[SolveResult, dict[str, Any]]:
    """One SolveResult over the whole map from the tiles' files, and the chart-side results."""
    ry, rx = store.resolution
    full: dict[str, NDArray[Any]] = {}
    chart: dict[str, Any] = {}
    for t in store.tiles:
        with np.load(_tile_file(work, t.index)) as z:
            for name in _FIELDS:
                v = z[name]
                if name not in full:
                    full[name] = np.empty((ry, rx, *v.shape[2:]), dtype=v.dtype)
                full[name][t.r0 : t.r1, t.c0 : t.c1] = v
            if not chart:
                chart = {n: z[n] for n in _CHART}
                chart["reference"] = str(z["reference"])
                chart["references"] = str(z["references"])
                chart["locality"] = json.loads(str(z["locality"]))
            elif str(z["reference"]) != chart["reference"]:  # pragma: no cover - chart-only
                raise RuntimeError(f"tile {t.index} chose another reference")
            elif str(z["references"]) != chart["references"]:  # pragma: no cover
                raise RuntimeError(f"tile {t.index} used other references")
    P = ry * rx
    sol = SolveResult(**{n: v.reshape(P, *v.shape[2:]) for n, v in full.items()})
    return sol, chart


def _locality(work: Path, meta: Any, chart: Any, timings: Timings, progress: bool) -> None:
    """The locality estimate of the map (``references="local"``), once, into the work folder:
    every tile task (any process) reads it instead of fitting the light again."""
    from ..pipeline import locality_setup

    if (work / "locality.pkl").is_file():
        return
    with timings.stage("geometry"):
        setup = locality_setup(meta, chart, progress)
    with atomic_path(work / "locality.pkl") as tmp:
        with open(tmp, "wb") as fh:
            pickle.dump(setup, fh)


def solve_tiled(
    cap: Any,
    chart: Any,
    *,
    out: str | Path | None,
    resolution: Any,
    tile_size: int,
    params: TileParams,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = True,
    timings: Timings | None = None,
    progress: bool = True,
) -> tuple[SolveResult, dict[str, Any], Any, Path]:
    """Sample, reconstruct tile by tile and assemble (see the module doc).

    Returns the whole map's SolveResult, the diagnostics (the chart side: ``reference``,
    ``neighbourhoods``, ``n_neighbourhoods``, ``frames``, ``a``, ``B``, ``B_sat``; and
    ``tiles``, ``tiles_run``, ``tiles_wall_s``), the sampling pass's :class:`Samples` (chart
    side only; its ``target`` is empty) and the work folder (the caller removes it when the
    result is safely written; a temporary one when ``out`` is None).
    """
    timings = timings or Timings()
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise InputError("workers must be at least 1", field="workers", value=workers)
    capture_json = Path(cap.path)
    if out is None:
        work = Path(tempfile.mkdtemp(prefix="pocketrefl-work-"))
        shutil.rmtree(work)
    else:
        work = work_folder(out)
    _prepare(work, _manifest(capture_json, resolution, tile_size, params), resume, progress)
    with timings.stage("sample"):
        meta, store, sampled = _sample(cap, chart, work, resolution, tile_size, progress)
    timings.items["sample"] = (meta.n_frames, "frames")
    pending = [t.index for t in store.tiles if not _tile_file(work, t.index).is_file()]
    if params.references == "local" and pending:
        _locality(work, meta, chart, timings, progress)
    t0 = time.perf_counter()
    stages = _run_tiles(
        work, pending, str(capture_json), params, workers, scheduler, progress, store
    )
    wall = time.perf_counter() - t0
    for st in stages:
        for name, sec in st.items():
            timings.stages[name] = timings.stages.get(name, 0.0) + sec
    P = store.resolution[0] * store.resolution[1]
    for name in ("calibrate", "align", "reconstruct"):
        if name in timings.stages:
            timings.items[name] = (P, "px")
    sol, ch = _assemble(work, store)
    diag = {
        **ch,
        "n_neighbourhoods": int(len(ch["neighbourhoods"])),
        "frames": meta.n_frames,
        "tiles": len(store.tiles),
        "tiles_run": len(pending),
        "tiles_wall_s": wall,
        "resampled": sampled,
    }
    return sol, diag, meta, work


#: Largest sample array (``P * T * 13`` bytes: float32 RGB and a flag) kept in memory whole:
#: 256 x 256 x 900 (731 MiB, peak 2.4 GB) still is; the in-memory peak is ~3.2 x this.
IN_MEMORY_BYTES = 800 * 2**20


def choose_tile_size(
    cap: Any,
    resolution: Any,
    tile_size: int | None,
    workers: int | None = None,
    scheduler: str | None = None,
) -> int | None:
    """The tile size of a run, or None for one in-memory tile (the whole map at once).

    An explicit ``tile_size`` is used as given; with ``workers`` or ``scheduler``
    :data:`~.tiles.DEFAULT_TILE`; otherwise the run tiles (with the default size) only when
    the map's samples would exceed :data:`IN_MEMORY_BYTES` -- the results are the same.
    """
    from ..capture.frames import open_frames
    from ..capture.geometry import as_resolution, homography_from_corners, native_resolution
    from .tiles import DEFAULT_TILE, tile_layout

    if tile_size is not None:
        tile_layout((1, 1), tile_size)  # validates
        return int(tile_size)
    if workers is not None or scheduler is not None:
        return DEFAULT_TILE
    if resolution is not None:
        res = as_resolution(resolution)
    elif cap.target_corners_px is None:
        return None  # sample_capture names the problem
    else:
        size = np.asarray(cap.target_size_mm, dtype=np.float64)
        Ht = homography_from_corners(np.asarray(cap.target_corners_px, np.float64), size)
        res = native_resolution(Ht, size)
    n = res[0] * res[1] * len(open_frames(cap)) * 13
    return DEFAULT_TILE if n > IN_MEMORY_BYTES else None
