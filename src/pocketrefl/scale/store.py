"""The sampled target sequences on disk, tile-major: written once while the frames stream by.

:class:`TileStore` is a :class:`~pocketrefl.capture.sample.SampleSink`: during the one pass of
:func:`~pocketrefl.capture.sample.sample_capture` over the frames it receives blocks of frame
columns of the whole map and appends, for every tile of the layout (:mod:`.tiles`), the block's
samples of that tile's window to the tile's own files:

* ``tile_NNNNN.f32``: blocks of ``(n_window, n_block, 3)`` float32 linear values;
* ``tile_NNNNN.sat``: blocks of ``(n_window, n_block)`` uint8 clipping flags;
* ``index.npz``: the column indices of every block, the kept-column mask (the detected
  light-off frame dropped) and the light-off frame's target texels; written last, so its
  presence means the store is complete.

Plain file writes (no memory map): the process's memory holds one block of frames, never the
``(P, T, 3)`` array, and the page cache the kernel keeps for the files is not the process's.
:meth:`TileStore.load` reads one tile back as ``(n_window, T, 3)`` float32 and ``(n_window, T)``
bool, bit for bit the rows of the arrays an in-memory pass would have made.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._shared.io import atomic_path
from ..capture.sample import Samples
from . import _kernels
from .tiles import Tile, tile_layout

__all__ = ["TileStore"]


class TileStore:
    """Tile-major store of a capture's target samples in ``folder`` (see the module doc)."""

    def __init__(self, folder: str | os.PathLike[str], tile_size: int) -> None:
        self.folder = Path(folder)
        self.tile_size = int(tile_size)
        self.resolution: tuple[int, int] | None = None
        self.tiles: list[Tile] = []
        self._pixels: list[NDArray[np.int64]] = []
        self._blocks: list[NDArray[np.int64]] = []
        self._keep = np.zeros(0, dtype=np.bool_)
        if self.complete:
            with np.load(self.folder / "index.npz") as z:
                self._layout(tuple(int(v) for v in z["resolution"]))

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
        self.folder.mkdir(parents=True, exist_ok=True)
        for f in self.folder.iterdir():
            f.unlink()
        self._layout(resolution)
        self._blocks = []
        self._keep = np.ones(int(n_columns), dtype=np.bool_)

    def write(
        self, rect: NDArray[np.float32], sat: NDArray[np.bool_], cols: NDArray[np.int64]
    ) -> None:
        """Append a block of columns (``rect`` ``(n, P, 3)``, ``sat`` ``(n, P)``) to every tile."""
        n = rect.shape[0]
        rect = np.ascontiguousarray(rect, dtype=np.float32)
        sat = np.ascontiguousarray(sat, dtype=np.bool_)
        for k, pix in enumerate(self._pixels):
            vals = np.empty((pix.size, n, 3), dtype=np.float32)
            flags = np.empty((pix.size, n), dtype=np.uint8)
            _kernels.gather_tile(rect, sat, pix, vals, flags)
            with open(self._file(k, "f32"), "ab") as fh:
                fh.write(memoryview(vals).cast("B"))
            with open(self._file(k, "sat"), "ab") as fh:
                fh.write(memoryview(flags).cast("B"))
        self._blocks.append(np.asarray(cols, dtype=np.int64).copy())

    def finish(self, keep: NDArray[np.bool_]) -> None:
        """Record the kept-column mask (the detected light-off frame's column dropped)."""
        self._keep = np.asarray(keep, dtype=np.bool_)

    def seal(self, light_off_target: NDArray[np.float32]) -> None:
        """Write ``index.npz`` (blocks, kept columns, light-off texels): the store is complete."""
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

    def load(self, k: int) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32]]:
        """Tile ``k``'s ``(n, T, 3)`` samples, ``(n, T)`` clipping flags, ``(n, 3)`` light-off."""
        with np.load(self.folder / "index.npz") as z:
            lengths, cols, keep, off = z["lengths"], z["cols"], z["keep"], z["light_off"]
        n = self._pixels[k].size
        t_all = keep.size
        vals = np.fromfile(self._file(k, "f32"), dtype=np.float32)
        flags = np.fromfile(self._file(k, "sat"), dtype=np.uint8)
        target = np.empty((n, t_all, 3), dtype=np.float32)
        sat = np.zeros((n, t_all), dtype=np.bool_)
        a = 0
        for nb, c0 in zip(lengths.tolist(), np.cumsum(lengths) - lengths, strict=True):
            c: slice | NDArray[np.int64] = cols[c0 : c0 + nb]
            if nb and (np.diff(c) == 1).all():  # a run of consecutive columns: a slice
                c = slice(int(c[0]), int(c[0]) + nb)
            target[:, c] = vals[a * n * 3 : (a + nb) * n * 3].reshape(n, nb, 3)
            sat[:, c] = flags[a * n : (a + nb) * n].reshape(n, nb).view(np.bool_)
            a += nb
        if not keep.all():
            target, sat = target[:, keep], sat[:, keep]
        return target, sat, off[self._pixels[k]]

    def tile_samples(self, meta: Samples, k: int) -> Samples:
        """The :class:`Samples` of tile ``k``'s window (``meta``: the store pass's chart side)."""
        target, sat, off = self.load(k)
        return dataclasses.replace(
            meta,
            target=target,
            target_saturated=sat,
            light_off=dataclasses.replace(meta.light_off, target=off),
            resolution=self.tiles[k].window_shape,
        )
