"""Numba kernels of normal recovery (method.md §7): the temporal distortion of Eq. 18.

House style: contiguous arrays and scalars only, no validation. The DTW itself is the align
stage's kernel (:func:`pocketrefl.align._kernels.dtw_core`, the paper's adapted DTW with the
cubed cost, the sustained insertion / deletion penalty and the match-only rule), run on short
windows about a sequence's highlight; the slow reference is
``tests/normals/test_normals_kernels.py::naive_distortion``.
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange
from pocketrefl.align._kernels import _prepare_source, backtrace, dtw_core

__all__ = [
    "warp_distortion",
    "window_signal",
    "candidate_distortions",
    "flatten_clipped",
    "highlight_centroids",
]

_PEAK_LEVEL = 0.5
"""Reference frames at or above this normalized level make up the peak of Eq. 18."""
_LAMBDA = 0.01
"""λ of Eq. 9 as a fraction of the reference window's mean (method.md §5)."""


@njit
def window_signal(x, start, n, dec, out):
    """``out[:n]``: means of ``n`` blocks of ``dec`` samples of ``x`` from ``start``, scaled to
    [0, 1] by their minimum and maximum (all 0 if flat)."""
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        acc = 0.0
        for k in range(dec):
            acc += x[start + i * dec + k]
        v = acc / dec
        out[i] = v
        lo = min(lo, v)
        hi = max(hi, v)
    span = hi - lo
    for i in range(n):
        out[i] = (out[i] - lo) / span if span > 0.0 else 0.0


@njit
def warp_distortion(p, q, tau, E, ins, pred, path_i, path_j, q3, mo, p3):
    """Eq. 18 between a reference ``p`` (n,) and a source ``q`` (m,), both scaled to [0, 1].

    The adapted DTW path (match-only where ``q > tau max q``; relaxed if no path obeys it)
    gives ``w(t)``, the mean source index matched to reference index ``t``; the distortion is
    the mean of ``(w(t) - t)^2`` over the reference's peak (``p(t) >= 0.5``). Scratch: ``E``,
    ``q3`` (m,) float64, ``ins`` (m,) int64, ``mo`` (m,) uint8, ``pred`` (n m,) uint8,
    ``path_i``, ``path_j`` (n + m,) int64, ``p3`` (n,) float64.
    """
    n = p.shape[0]
    m = q.shape[0]
    s = 0.0
    for i in range(n):
        p3[i] = p[i] * p[i] * p[i]
        s += p[i]
    lam = _LAMBDA * s / n
    width = max(n, m)
    _prepare_source(q, True, tau, q3, mo)
    cost = dtw_core(p3, q3, mo, lam, width, E, ins, pred)
    if not math.isfinite(cost):
        _prepare_source(q, False, tau, q3, mo)
        cost = dtw_core(p3, q3, mo, lam, width, E, ins, pred)
    h = backtrace(pred[: n * m].reshape((n, m, 1)), 0, path_i, path_j)
    acc = 0.0
    cnt = 0
    k = 0
    while k < h:
        t = path_i[k]
        sj = 0.0
        c = 0
        while k < h and path_i[k] == t:
            sj += path_j[k]
            c += 1
            k += 1
        if p[t] >= _PEAK_LEVEL:
            d = sj / c - t
            acc += d * d
            cnt += 1
    return acc / cnt if cnt > 0 else 0.0


@pjit
def candidate_distortions(q, S, wstart, nwin, dec, active, peak_q, peak_s, cand, tau, out):
    """Eq. 18 summed over the passes, for every texel and each of its candidate cap samples.

    ``q`` (P, T) float64 texel signals and ``S`` (M, T) float64 specular-cap signals (both
    divided by the Lambertian cap at their normals); per pass k: ``nwin[k]`` window blocks of
    ``dec[k]`` frames; per texel: ``wstart`` (P, K) int64 first frame of its window,
    ``active`` (P, K) uint8 (the pass shows a highlight), ``peak_q`` (P, K) int64 frame of its
    peak; ``peak_s`` (M, K) int64 each cap sample's peak frame; ``cand`` (P, C) int64 candidate
    rows of ``S`` (-1: none). ``out`` (P, C) float64: the distortion in frames², ``inf`` for
    no candidate. A candidate whose peak lies outside the texel's window costs the squared
    offset of the two peaks instead (no DTW: the warp would have to move the peak that far).
    """
    P = q.shape[0]
    K = nwin.shape[0]
    C = cand.shape[1]
    nmax = 1
    for k in range(K):
        nmax = max(nmax, nwin[k])
    for p in prange(P):
        qw = np.empty(nmax)
        pw = np.empty(nmax)
        E = np.empty(nmax)
        q3 = np.empty(nmax)
        p3 = np.empty(nmax)
        ins = np.empty(nmax, np.int64)
        mo = np.empty(nmax, np.uint8)
        pred = np.empty(nmax * nmax, np.uint8)
        pi = np.empty(2 * nmax, np.int64)
        pj = np.empty(2 * nmax, np.int64)
        for c in range(C):
            out[p, c] = np.inf if cand[p, c] < 0 else 0.0
        for k in range(K):
            if active[p, k] == 0:
                continue
            n = nwin[k]
            d = dec[k]
            a = wstart[p, k]
            b = a + n * d
            window_signal(q[p], a, n, d, qw)
            for c in range(C):
                i = cand[p, c]
                if i < 0:
                    continue
                ps = peak_s[i, k]
                if ps < a or ps >= b:
                    off = float(ps - peak_q[p, k])
                    out[p, c] += off * off
                    continue
                window_signal(S[i], a, n, d, pw)
                dist = warp_distortion(
                    pw[:n], qw[:n], tau, E[:n], ins[:n], pred, pi, pj, q3[:n], mo[:n], p3[:n]
                )
                out[p, c] += dist * d * d


@njit
def flatten_clipped(x, sat, bounds, out):
    """``out``: ``x`` (P, T) with every run of clipped frames set to the run's maximum.

    ``sat`` (P, T) uint8 clipped flags; ``bounds`` (K + 1,) int64 first columns of the passes
    and the end (a run never crosses a pass). A clipped highlight divided by a rising
    Lambertian reference is a sloped plateau whose maximum sits at the clipping's onset; made
    flat, its middle is the highlight's middle.
    """
    P, T = x.shape
    for p in range(P):
        for t in range(T):
            out[p, t] = x[p, t]
        for k in range(bounds.shape[0] - 1):
            t = bounds[k]
            while t < bounds[k + 1]:
                if sat[p, t] == 0:
                    t += 1
                    continue
                e = t
                hi = -np.inf
                while e < bounds[k + 1] and sat[p, e] != 0:
                    hi = max(hi, x[p, e])
                    e += 1
                for u in range(t, e):
                    out[p, u] = hi
                t = e


@njit
def highlight_centroids(x, bounds, level, out):
    """Sub-frame time of each row's highlight in each pass: ``out`` (P, K) float64 columns.

    Per pass k (columns ``bounds[k]:bounds[k + 1]``): the threshold is
    ``base + level (max - base)`` with ``base`` the pass's median; the time is the centroid,
    weighted by ``x - threshold``, of the run of columns at or above the threshold that holds
    the maximum (the first maximum's column if the pass is flat).
    """
    P = x.shape[0]
    K = bounds.shape[0] - 1
    for p in range(P):
        for k in range(K):
            a = bounds[k]
            b = bounds[k + 1]
            seg = x[p, a:b]
            i = int(np.argmax(seg))
            hi = seg[i]
            thr = np.median(seg)
            thr += level * (hi - thr)
            if not hi > thr:
                out[p, k] = a + i
                continue
            lo = i
            while lo > 0 and seg[lo - 1] >= thr:
                lo -= 1
            up = i
            while up < b - a - 1 and seg[up + 1] >= thr:
                up += 1
            sw = 0.0
            st = 0.0
            for t in range(lo, up + 1):
                w = seg[t] - thr
                sw += w
                st += w * t
            out[p, k] = a + st / sw
