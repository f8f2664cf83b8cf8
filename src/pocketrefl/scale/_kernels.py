"""Kernels of the tile store: a block of frame columns gathered into one tile's layout."""

from __future__ import annotations

import numpy as np

from .._shared.numba import njit, pjit, prange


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


@pjit
def scatter_blocks(vals, flags, lengths, cols, dest, target, sat):
    """The blocks of one tile file into its pixel-major arrays (``prange`` over runs of texels).

    ``vals`` (N,) float32 and ``flags`` (N,) uint8: the tile's files, block after block, block b
    ``(n, lengths[b], 3)`` and ``(n, lengths[b])`` for the n window texels; ``cols`` the
    columns of the blocks, in order; ``dest[col]`` the column of ``target`` ``(n, T, 3)``
    float32 / ``sat`` ``(n, T)`` bool it goes to, or -1 (a dropped column). Plain copies: bit
    for bit the block-by-block slicing in :meth:`~pocketrefl.scale.store.TileStore.load`'s
    reference (``tests/scale/test_scale_store.py``).
    """
    n = target.shape[0]
    nblk = lengths.shape[0]
    first = np.zeros(nblk + 1, np.int64)  # first column of block b in cols
    for b in range(nblk):
        first[b + 1] = first[b] + lengths[b]
    # Texels in runs of 64 (one prange item each), blocks inside: a run's rows of target and
    # of every block stay within a few hundred pages. A 129 x 129 x 900 tile of the full-frame
    # benchmark took 0.17 s (2 threads) against 0.25-0.45 s for the numpy slicing per block
    # this replaces; the rest of a load is first-touch page faults of the fresh arrays.
    for c in prange((n + 63) // 64):
        q0 = 64 * c
        q1 = min(n, q0 + 64)
        for b in range(nblk):
            nb = lengths[b]
            a = first[b]
            for q in range(q0, q1):
                rv = (n * a + q * nb) * 3
                rf = n * a + q * nb
                for jj in range(nb):
                    d = dest[cols[a + jj]]
                    if d < 0:
                        continue
                    target[q, d, 0] = vals[rv + 3 * jj]
                    target[q, d, 1] = vals[rv + 3 * jj + 1]
                    target[q, d, 2] = vals[rv + 3 * jj + 2]
                    sat[q, d] = flags[rf + jj] != 0
