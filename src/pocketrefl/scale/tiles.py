"""The tile layout of a target map: owned rectangles and the windows that are processed.

A tiled run must give every texel exactly the result of the untiled run. Calibration and the
reconstruction are per texel; the alignment's grid search (:func:`pocketrefl.align.grid.
align_grid`, ``step`` 8) is not: a banded texel's centre path comes from the four coarse texels
(every 8th row and column, plus the last ones) of its coarse cell. So tiles are cut on coarse
lines: a tile *owns* the rows ``[r0, r1)`` and columns ``[c0, c1)``, with ``r0, r1, c0, c1``
multiples of the tile size (itself a multiple of 8) or the map's end, and is processed over its
*window*, which adds one halo row and column (the coarse line ``r1``, ``c1``) where the map goes
on. The window's own coarse sub-grid is then the map's, restricted to it, so every coarse cell of
an owned texel lies in the window, whole. A one-texel remainder at the end of an axis is owned by
the tile before it (it is that tile's halo anyway).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError

__all__ = ["Tile", "tile_layout", "GRID_STEP", "DEFAULT_TILE"]

#: The coarse step of the grid search (``reconstruct_samples`` uses ``align_grid(step=8)``).
GRID_STEP = 8
#: Default tile side, texels: 129 x 129 windows of 900 frames hold 180 MB of float32 samples.
DEFAULT_TILE = 128


@dataclass(frozen=True)
class Tile:
    """One tile: its index, owned rows/columns ``[r0, r1) x [c0, c1)`` and window ends."""

    index: int
    r0: int
    r1: int
    c0: int
    c1: int
    wr1: int
    wc1: int

    @property
    def window_shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the processed window (owned part plus halo)."""
        return self.wr1 - self.r0, self.wc1 - self.c0

    @property
    def owned_shape(self) -> tuple[int, int]:
        return self.r1 - self.r0, self.c1 - self.c0

    def window_pixels(self, width: int) -> NDArray[np.int64]:
        """Row-major texel indices (``r * width + c``) of the window, in window order."""
        rr = np.arange(self.r0, self.wr1, dtype=np.int64)
        cc = np.arange(self.c0, self.wc1, dtype=np.int64)
        return (rr[:, None] * width + cc[None, :]).ravel()


def _cuts(size: int, tile: int) -> list[int]:
    cuts = list(range(0, size, tile)) + [size]
    if len(cuts) > 2 and cuts[-1] - cuts[-2] == 1:  # a lone halo line: the tile before owns it
        del cuts[-2]
    return cuts


def tile_layout(resolution: tuple[int, int], tile: int = DEFAULT_TILE) -> list[Tile]:
    """The tiles of a ``(R_y, R_x)`` map, row-major; ``tile`` must be a multiple of 8.

    Raises
    ------
    InputError
        ``tile`` not a positive multiple of :data:`GRID_STEP`.
    """
    if isinstance(tile, bool) or not isinstance(tile, int) or tile < 1 or tile % GRID_STEP:
        raise InputError(
            "the tile size must be a positive multiple of 8 (the grid search's coarse step)",
            field="tile_size",
            value=tile,
            hint=f"e.g. {DEFAULT_TILE}",
        )
    ry, rx = int(resolution[0]), int(resolution[1])
    rows, cols = _cuts(ry, tile), _cuts(rx, tile)
    out = []
    for i in range(len(rows) - 1):
        for j in range(len(cols) - 1):
            r0, r1, c0, c1 = rows[i], rows[i + 1], cols[j], cols[j + 1]
            out.append(Tile(len(out), r0, r1, c0, c1, min(r1 + 1, ry), min(c1 + 1, rx)))
    return out
