"""The sampled target sequences on disk: written once while the frames stream by.

:class:`TileStore` is a :class:`~pocketrefl.capture.sample.SampleSink` of one of two kinds.

**Codes** (``codes=True``, what :func:`~pocketrefl.scale.run.solve_tiled` uses): the pass hands
it the codes of the target's image window of every frame column (``wants_codes``), appended to
``codes.bin``, and its :class:`~pocketrefl.capture.sample.Rectifier` (``rectifier.pkl``). A
tile's :meth:`TileStore.load` reads the pixels its window's taps need and resamples them with
that rectifier, bit for bit the in-memory samples. A map finer than the image stores far less
than its samples (1280 x 720 texels of a 400 x 298-pixel window: 0.32 GB against 10.8 GB).

**Samples** (``codes=False``): during the one pass of
:func:`~pocketrefl.capture.sample.sample_capture` over the frames it receives blocks of frame
columns of the whole map and appends, for every tile of the layout (:mod:`.tiles`), the block's
samples of that tile's window to the tile's own files:

* ``tile_NNNNN.f32``: blocks of ``(n_window, n_block, 3)`` float32 linear values;
* ``tile_NNNNN.sat``: blocks of ``(n_window, n_block)`` uint8 clipping flags;
* ``index.npz``: the column indices of every block, the kept-column mask (the detected
  light-off frame dropped) and the light-off frame's target texels; written last, so its
  presence means the store is complete.

Plain file writes (no memory map): the process's memory holds a few blocks of frames, never the
``(P, T, 3)`` array, and the page cache the kernel keeps for the files is not the process's.
The gathering and the writes run in a writer thread of the store (the kernel holds no GIL), so
the sampling pass goes on decoding frames while a block is written; :meth:`TileStore.finish`
waits for it and raises what it raised.
:meth:`TileStore.load` reads one tile back as ``(n_window, T, 3)`` float32 and ``(n_window, T)``
bool, bit for bit the rows of the arrays an in-memory pass would have made.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pickle
import queue
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_path
from ..capture.sample import Samples
from . import _kernels
from .tiles import Tile, tile_layout

__all__ = ["TileStore", "WRITE_AHEAD", "warm_files"]

_CODES = "codes.bin"
_RECTIFIER = "rectifier.pkl"

#: Blocks queued for the writer thread before :meth:`TileStore.write` waits (each is one
#: block of the sampling pass, at most 64 MiB: ``capture.sample._BLOCK_BYTES``).
WRITE_AHEAD = 2


class TileStore:
    """Tile-major store of a capture's target samples in ``folder`` (see the module doc)."""

    def __init__(
        self, folder: str | os.PathLike[str], tile_size: int, *, codes: bool = False
    ) -> None:
        self.folder = Path(folder)
        self.tile_size = int(tile_size)
        #: The sampling pass hands this store the codes of the target's image window
        #: (``SampleSink.wants_codes``): see the module doc.
        self.wants_codes = bool(codes)
        self._rectifier: Any = None
        self.resolution: tuple[int, int] | None = None
        self.tiles: list[Tile] = []
        self._pixels: list[NDArray[np.int64]] = []
        self._blocks: list[NDArray[np.int64]] = []
        self._keep = np.zeros(0, dtype=np.bool_)
        self._queue: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        self._error: BaseException | None = None
        if self.complete:
            with np.load(self.folder / "index.npz") as z:
                self._layout(tuple(int(v) for v in z["resolution"]))
            # a finished store is read as what it holds, whatever was asked for
            self.wants_codes = (self.folder / _RECTIFIER).is_file()

    def _layout(self, resolution: tuple[int, int]) -> None:
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.tiles = tile_layout(self.resolution, self.tile_size)
        self._pixels = [t.window_pixels(self.resolution[1]) for t in self.tiles]

    # ------------------------------------------------------------------ writing (a SampleSink)

    def _file(self, k: int, ext: str) -> Path:
        return self.folder / f"tile_{k:05d}.{ext}"

    @property
    def complete(self) -> bool:
        """True when a whole sampling pass was stored (``index.npz`` is written last)."""
        return (self.folder / "index.npz").is_file()

    def start(self, resolution: tuple[int, int], n_columns: int) -> None:
        """Empty the folder and lay out the tiles of a ``resolution`` map for a new pass."""
        self.close()
        self.folder.mkdir(parents=True, exist_ok=True)
        for f in self.folder.iterdir():
            f.unlink()
        self._layout(resolution)
        self._blocks = []
        self._keep = np.ones(int(n_columns), dtype=np.bool_)
        self._error = None
        self._queue = queue.Queue(maxsize=WRITE_AHEAD)
        self._writer = threading.Thread(target=self._drain, name="tile-store-writer", daemon=True)
        self._writer.start()

    def start_codes(self, resolution: tuple[int, int], n_columns: int, rectifier: Any) -> None:
        """:meth:`start` for a pass that hands over codes (``rectifier``: their samples)."""
        self.start(resolution, n_columns)
        self._rectifier = rectifier
        with atomic_path(self.folder / _RECTIFIER) as tmp:
            tmp.write_bytes(pickle.dumps(rectifier))

    def write_codes(self, crops: NDArray[Any], cols: NDArray[np.int64]) -> None:
        """Append a block of columns' crops (``(n, h, w, 3)`` codes) to the codes file (queued
        for the writer thread as :meth:`write` is)."""
        if self._queue is None:
            raise RuntimeError("TileStore.write_codes before start")
        self._raise()
        self._queue.put((np.ascontiguousarray(crops), None))
        self._blocks.append(np.asarray(cols, dtype=np.int64).copy())

    def write(
        self, rect: NDArray[np.float32], sat: NDArray[np.bool_], cols: NDArray[np.int64]
    ) -> None:
        """Append a block of columns (``rect`` ``(n, P, 3)``, ``sat`` ``(n, P)``) to every tile.

        The block is queued for the writer thread (at most :data:`WRITE_AHEAD` wait): the
        caller must not modify ``rect`` or ``sat`` afterwards. An error of an earlier block is
        raised here or by :meth:`finish`.
        """
        if self._queue is None:
            raise RuntimeError("TileStore.write before start")
        self._raise()
        rect = np.ascontiguousarray(rect, dtype=np.float32)
        sat = np.ascontiguousarray(sat, dtype=np.bool_)
        self._queue.put((rect, sat))
        self._blocks.append(np.asarray(cols, dtype=np.int64).copy())

    def _drain(self) -> None:
        """The writer thread: gather and append the queued blocks until ``None`` arrives."""
        q = self._queue
        assert q is not None
        scratch: dict[tuple[int, int], tuple[NDArray[np.float32], NDArray[np.uint8]]] = {}
        while (item := q.get()) is not None:
            if self._error is not None:
                continue  # a block failed: the pass is lost; drain so the producer never blocks
            try:
                self._append(*item, scratch)
            except BaseException as e:  # noqa: BLE001 - re-raised in the producer's thread
                self._error = e

    def _append(self, rect, sat, scratch) -> None:
        if sat is None:  # a block of codes: one file, frame after frame
            with open(self.folder / _CODES, "ab") as fh:
                fh.write(memoryview(rect).cast("B"))
            return
        n = rect.shape[0]
        for k, pix in enumerate(self._pixels):
            if (pix.size, n) not in scratch:  # reused: no fresh pages to fault in per block
                scratch[pix.size, n] = (
                    np.empty((pix.size, n, 3), dtype=np.float32),
                    np.empty((pix.size, n), dtype=np.uint8),
                )
            vals, flags = scratch[pix.size, n]
            _kernels.gather_tile(rect, sat, pix, vals, flags)
            with open(self._file(k, "f32"), "ab") as fh:
                fh.write(memoryview(vals).cast("B"))
            with open(self._file(k, "sat"), "ab") as fh:
                fh.write(memoryview(flags).cast("B"))

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Wait for the writer thread to write what is queued and stop it (idempotent)."""
        if self._writer is not None:
            assert self._queue is not None
            self._queue.put(None)
            self._writer.join()
            self._writer = None
            self._queue = None

    def finish(self, keep: NDArray[np.bool_]) -> None:
        """Wait for the queued blocks; record the kept-column mask (the detected light-off
        frame's column dropped). Raises the writer's error, if any."""
        self.close()
        self._raise()
        self._keep = np.asarray(keep, dtype=np.bool_)

    def seal(self, light_off_target: NDArray[np.float32]) -> None:
        """Write ``index.npz`` (blocks, kept columns, light-off texels): the store is complete."""
        self.close()
        self._raise()
        lengths = np.array([b.size for b in self._blocks], dtype=np.int64)
        cols = np.concatenate(self._blocks) if self._blocks else np.zeros(0, np.int64)
        with atomic_path(self.folder / "index.npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    resolution=np.array(self.resolution, dtype=np.int64),
                    lengths=lengths,
                    cols=cols,
                    keep=self._keep,
                    light_off=light_off_target,
                )

    # ------------------------------------------------------------------ reading

    def files(self, k: int) -> list[Path]:
        """The files tile ``k``'s :meth:`load` reads (a store of codes: none of its own)."""
        if self.wants_codes:
            return []
        return [self._file(k, "f32"), self._file(k, "sat")]

    def prefetch(self, k: int) -> threading.Thread | None:
        """Read tile ``k``'s files in a background thread, so that its :meth:`load` finds them
        in the page cache (started while the tile before it computes; see :func:`warm_files`).
        None for a store of codes: its tiles have no files of their own."""
        files = self.files(k)
        if not files:
            return None
        th = threading.Thread(target=warm_files, args=(files,), daemon=True)
        th.start()
        return th

    def load(self, k: int) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32]]:
        """Tile ``k``'s ``(n, T, 3)`` samples, ``(n, T)`` clipping flags, ``(n, 3)`` light-off."""
        with np.load(self.folder / "index.npz") as z:
            lengths, cols, keep, off = z["lengths"], z["cols"], z["keep"], z["light_off"]
        n = self._pixels[k].size
        n_keep = int(np.count_nonzero(keep))
        dest = np.full(keep.size, -1, dtype=np.int64)
        dest[keep] = np.arange(n_keep, dtype=np.int64)
        if cols.size != keep.size or not np.array_equal(np.sort(cols), np.arange(keep.size)):
            raise InputError(
                "the sample store's index does not list every column once",
                file=self.folder / "index.npz",
                field="cols",
                hint="Delete the work folder (.<output>.work) and run again",
            )
        if self.wants_codes:
            target, sat = self._resample(k, cols, dest, n_keep)
            return target, sat, off[self._pixels[k]]
        vals = np.fromfile(self._file(k, "f32"), dtype=np.float32)
        flags = np.fromfile(self._file(k, "sat"), dtype=np.uint8)
        want = n * int(lengths.sum())
        for f, got, per in (
            (self._file(k, "f32"), vals.size, 3),
            (self._file(k, "sat"), flags.size, 1),
        ):
            if got != want * per:
                raise InputError(
                    f"a tile file of the sample store is incomplete ({got} values, "
                    f"{want * per} expected)",
                    file=f,
                    hint="Delete the work folder (.<output>.work) and run again",
                )
        target = np.empty((n, n_keep, 3), dtype=np.float32)
        sat = np.empty((n, n_keep), dtype=np.bool_)
        _kernels.scatter_blocks(vals, flags, lengths, cols, dest, target, sat)
        return target, sat, off[self._pixels[k]]

    def _resample(self, k, cols, dest, n_keep):
        """Tile ``k``'s samples from the stored codes (the pass's own :class:`Rectifier`)."""
        if self._rectifier is None:
            self._rectifier = pickle.loads((self.folder / _RECTIFIER).read_bytes())
        rect = self._rectifier
        t = self.tiles[k]
        win = rect.window(t.r0, t.wr1, t.c0, t.wc1)
        h, w = rect.crop_shape
        path = self.folder / _CODES
        dtype = rect.codes_dtype
        size = path.stat().st_size if path.is_file() else 0
        if size != cols.size * h * w * 3 * dtype.itemsize:
            raise InputError(
                f"the codes file of the sample store is incomplete ({size} bytes, "
                f"{cols.size * h * w * 3 * dtype.itemsize} expected)",
                file=path,
                hint="Delete the work folder (.<output>.work) and run again",
            )
        codes = np.memmap(path, dtype=dtype, mode="r", shape=(cols.size, h, w, 3))
        ya, yb, xa, xb = win.box
        box = np.ascontiguousarray(codes[:, ya:yb, xa:xb])  # one read of the pixels it needs
        del codes
        n = self._pixels[k].size
        out_col = dest[cols]  # output column of each stored frame (-1: dropped)
        pos = np.empty(n_keep, dtype=np.int64)  # the stored frame of each output column
        pos[out_col[out_col >= 0]] = np.flatnonzero(out_col >= 0)
        sat = np.empty((n, n_keep), dtype=np.bool_)
        target = np.empty((n, n_keep, 3), dtype=np.float32)
        win.resample(box, pos, target, sat)  # texel-major, straight from the codes
        return target, sat

    def tile_samples(self, meta: Samples, k: int) -> Samples:
        """The :class:`Samples` of tile ``k``'s window (``meta``: the store pass's chart side)."""
        target, sat, off = self.load(k)
        return dataclasses.replace(
            meta,
            target=target,
            target_saturated=sat,
            light_off=dataclasses.replace(meta.light_off, target=off),
            resolution=self.tiles[k].window_shape,
            # where the window lies in the whole map (locality-aware references need it)
            extra={
                **meta.extra,
                "window": (self.tiles[k].r0, self.tiles[k].c0),
                "map_resolution": self.resolution,
            },
        )


def warm_files(paths: list[Path], chunk: int = 8 * 2**20) -> None:
    """Read ``paths`` once and throw the bytes away: the kernel keeps them in its page cache.

    A freshly written tile file is read back at the disk's speed (~350 MB/s on the
    development VM, whose page cache does not keep written pages); read ahead by this while
    the tile before it computes, the :meth:`TileStore.load` of it takes ~0.3 s/GB instead.
    ``posix_fadvise(WILLNEED)`` measured no effect there. Missing files are skipped (the load
    raises).
    """
    buf = bytearray(chunk)
    for p in paths:
        with contextlib.suppress(OSError), open(p, "rb", buffering=0) as fh:
            while fh.readinto(buf):
                pass
