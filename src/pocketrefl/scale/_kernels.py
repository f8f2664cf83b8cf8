"""Kernels of the tile store: a block of frame columns gathered into one tile's layout."""

from __future__ import annotations

from .._shared.numba import njit


@njit
def gather_tile(rect, sat, pix, vals, flags):
    """``vals[q, j] = rect[j, pix[q]]`` and ``flags[q, j] = sat[j, pix[q]]`` (no GIL held).

    ``rect`` ``(n, P, 3)`` float32 and ``sat`` ``(n, P)`` bool: n frame columns of the whole
    map; ``pix`` ``(m,)`` int64 texel indices of the tile's window; ``vals`` ``(m, n, 3)``
    float32 and ``flags`` ``(m, n)`` uint8 are written. Plain copies: bit for bit numpy's
    ``rect[:, pix].transpose(1, 0, 2)``.
    """
    n = rect.shape[0]
    for q in range(pix.shape[0]):
        p = pix[q]
        for j in range(n):
            vals[q, j, 0] = rect[j, p, 0]
            vals[q, j, 1] = rect[j, p, 1]
            vals[q, j, 2] = rect[j, p, 2]
            flags[q, j] = sat[j, p]
