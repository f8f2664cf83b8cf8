"""Numba kernels of the sampling pass: the bilinear rectification of the target, texel
clipping flags, chart-tile robust means, and the transposed write of a block of frames into the
pixel-major sample arrays.

Contiguous arrays (or plain strided views) and scalars only; no validation here. The kernels
release the GIL (``nogil``), so the frame workers of :func:`~pocketrefl.capture.sample.
sample_capture` run them in parallel.

The robust means reproduce :func:`~pocketrefl.capture.sample.robust_mean` bit for bit: the same
sorted values, summed one after another in float64 starting from the first kept value (what
``numpy.mean(axis=0, dtype=float64)`` does over the rows of an ``(n, 3)`` array), divided by
the count and rounded to float32.
"""

from __future__ import annotations

import numpy as np

from .._shared.numba import njit, pjit, prange


@njit(inline="always")
def _blend(v00, v01, v10, v11, ax, ay):
    """``v00 + ax (v01 - v00)`` along x on both tap rows, then the same along y, in float64,
    rounded once to float32: the one expression of every rectification of the project."""
    top = v00 + ax * (v01 - v00)
    bottom = v10 + ax * (v11 - v10)
    return np.float32(top + ay * (bottom - top))


@njit(inline="always")
def _bilinear(img, lut, y0, y1, x0, x1, ax, ay, c):
    """Channel ``c`` of ``img`` (codes) at a texel: its 4 taps through ``lut``, blended
    (:func:`_blend`). Every rectification of the project (a frame, many frames of a window)
    evaluates this one expression, so they agree bit for bit.
    """
    return _blend(
        np.float64(lut[img[y0, x0, c], c]),
        np.float64(lut[img[y0, x1, c], c]),
        np.float64(lut[img[y1, x0, c], c]),
        np.float64(lut[img[y1, x1, c], c]),
        ax,
        ay,
    )


@njit
def rectify_frame(img, lut, ty0, ty1, tx0, tx1, ax, ay, out):
    """``out[p]``: the linear RGB of texel ``p``, bilinear in ``img`` (one frame).

    ``img`` (h, w, 3) integer codes; ``lut`` (n_codes, 3) float32 their linear values;
    ``ty0 … tx1`` (P,) int64 the texels' taps in ``img`` (edge-clamped: replicated borders);
    ``ax``, ``ay`` (P,) float64 their fractional positions between the taps; ``out`` (P, 3)
    float32. Serial (the sampling pass runs it in its frame workers).
    """
    for p in range(out.shape[0]):
        for c in range(3):
            out[p, c] = _bilinear(img, lut, ty0[p], ty1[p], tx0[p], tx1[p], ax[p], ay[p], c)


@pjit
def rectify_frames(box, pos, lut, ty0, ty1, tx0, tx1, ax, ay, sat, out, out_sat):
    """``out[p, t]``, ``out_sat[p, t]``: :func:`rectify_frame` and :func:`texel_clipped` of
    texel ``p`` in frame ``box[pos[t]]``.

    ``box`` (F, h, w, 3) integer codes of the pixels every tap lies in, frame after frame;
    ``pos`` (T,) int64; the taps as in :func:`rectify_frame`, relative to the box; ``sat`` the
    clipping code; ``out`` (n, T, 3) float32 and ``out_sat`` (n, T) bool, texel-major.
    ``prange`` over runs of 64 texels, frames inside: the box rows a run reads stay in cache
    while its rows of ``out`` are written in order. The flags come from the codes the blend
    loads anyway: on a 129 x 129 window of the full-frame benchmark map (a box of 54 x 43
    pixels, 900 frames, 3.7 % of the flags set; 2 threads) 0.13-0.17 s, where the samples
    alone and then a pass over the frames for the flags, (T, n), and their transposition took
    0.17-0.23 s (alternated 4 times; the same values and flags).
    """
    n = ty0.shape[0]
    T = pos.shape[0]
    run = 64
    for r in prange((n + run - 1) // run):
        p1 = min(n, r * run + run)
        for t in range(T):
            img = box[pos[t]]
            for p in range(r * run, p1):
                y0 = ty0[p]
                y1 = ty1[p]
                x0 = tx0[p]
                x1 = tx1[p]
                clip = False
                for c in range(3):
                    a00 = img[y0, x0, c]
                    a01 = img[y0, x1, c]
                    a10 = img[y1, x0, c]
                    a11 = img[y1, x1, c]
                    out[p, t, c] = _blend(
                        np.float64(lut[a00, c]),
                        np.float64(lut[a01, c]),
                        np.float64(lut[a10, c]),
                        np.float64(lut[a11, c]),
                        ax[p],
                        ay[p],
                    )
                    clip = clip | (a00 >= sat) | (a01 >= sat) | (a10 >= sat) | (a11 >= sat)
                out_sat[p, t] = clip


@njit
def _clipped_at(img, y, x, sat):
    return img[y, x, 0] >= sat or img[y, x, 1] >= sat or img[y, x, 2] >= sat


@njit
def texel_clipped(crop, ty0, ty1, tx0, tx1, sat, out):
    """``out[p]``: any channel of any of the 4 bilinear taps of texel ``p`` is ``>= sat``.

    ``crop`` (h, w, 3) integer codes; ``ty0 … tx1`` (P,) int64 tap rows / columns in ``crop``;
    ``out`` (P,) bool."""
    h, w = crop.shape[0], crop.shape[1]
    m = np.empty((h, w), dtype=np.bool_)
    for y in range(h):
        for x in range(w):
            m[y, x] = crop[y, x, 0] >= sat or crop[y, x, 1] >= sat or crop[y, x, 2] >= sat
    for p in range(out.shape[0]):
        out[p] = m[ty0[p], tx0[p]] or m[ty0[p], tx1[p]] or m[ty1[p], tx0[p]] or m[ty1[p], tx1[p]]


@njit
def _trimmed_sum_sorted(v, lo, hi):
    """Sequential float64 sum of ``v[lo:hi]`` (``hi > lo``), starting from ``v[lo]``."""
    acc = np.float64(v[lo])
    for q in range(lo + 1, hi):
        acc += np.float64(v[q])
    return acc


@njit
def tile_means_sort(img, rows, cols, starts, counts, ks, lut, sat, means, nclip):
    """Robust means of every tile by sorting (any code depth).

    ``img`` (H, W, 3) codes; tile ``t`` is the pixels ``rows/cols[starts[t]:starts[t] +
    counts[t]]``; ``ks`` (n_tiles,) values dropped at each end; ``lut`` (n_codes, 3) float32.
    Writes ``means`` (n_tiles, 3) float32 (NaN for an empty tile) and ``nclip`` (n_tiles,) int64:
    pixels with a channel ``>= sat``."""
    n_t = starts.shape[0]
    nmax = 0
    for t in range(n_t):
        nmax = max(nmax, counts[t])
    buf = np.empty(nmax, dtype=np.float32)
    for t in range(n_t):
        s0 = starts[t]
        n = counts[t]
        nc = 0
        for q in range(n):
            r = rows[s0 + q]
            c = cols[s0 + q]
            if _clipped_at(img, r, c, sat):
                nc += 1
        nclip[t] = nc
        if n == 0:
            for ch in range(3):
                means[t, ch] = np.nan
            continue
        k = ks[t]
        for ch in range(3):
            for q in range(n):
                buf[q] = lut[img[rows[s0 + q], cols[s0 + q], ch], ch]
            v = np.sort(buf[:n])
            means[t, ch] = np.float32(_trimmed_sum_sorted(v, k, n - k) / (n - 2 * k))


@njit
def tile_means_hist(img, rows, cols, starts, counts, ks, lut, order, sat, means, nclip):
    """:func:`tile_means_sort` for 8-bit codes by counting: ``order`` (3, 256) int64 is, per
    channel, the codes sorted by their ``lut`` value (stable), so walking the histogram in that
    order visits the same sorted values."""
    n_t = starts.shape[0]
    hist = np.zeros((3, 256), dtype=np.int64)
    for t in range(n_t):
        s0 = starts[t]
        n = counts[t]
        hist[:, :] = 0
        nc = 0
        for q in range(n):
            r = rows[s0 + q]
            c = cols[s0 + q]
            a0 = img[r, c, 0]
            a1 = img[r, c, 1]
            a2 = img[r, c, 2]
            hist[0, a0] += 1
            hist[1, a1] += 1
            hist[2, a2] += 1
            if a0 >= sat or a1 >= sat or a2 >= sat:
                nc += 1
        nclip[t] = nc
        if n == 0:
            for ch in range(3):
                means[t, ch] = np.nan
            continue
        lo = ks[t]
        hi = n - lo
        for ch in range(3):
            acc = np.float64(0.0)
            first = True
            pos = 0
            for rk in range(256):
                code = order[ch, rk]
                m = hist[ch, code]
                if m == 0:
                    continue
                a = max(pos, lo)
                b = min(pos + m, hi)
                if b > a:
                    v = np.float64(lut[code, ch])
                    for _ in range(b - a):
                        if first:
                            acc = v
                            first = False
                        else:
                            acc += v
                pos += m
                if pos >= hi:
                    break
            means[t, ch] = np.float32(acc / (hi - lo))


@njit
def scatter_columns(target, target_sat, rects, rsats, slots, cols):
    """``target[:, cols[i]] = rects[slots[i]]`` and the same for the flags, row by row.

    ``target`` (P, T, 3) float32, ``target_sat`` (P, T) bool, ``rects`` (K, P, 3) float32,
    ``rsats`` (K, P) bool, ``slots`` / ``cols`` (n,) int64."""
    P = target.shape[0]
    n = slots.shape[0]
    for p in range(P):
        for i in range(n):
            k = slots[i]
            j = cols[i]
            target[p, j, 0] = rects[k, p, 0]
            target[p, j, 1] = rects[k, p, 1]
            target[p, j, 2] = rects[k, p, 2]
            target_sat[p, j] = rsats[k, p]
