"""Numba kernels of the adapted DTW restricted to a band about a centre path (``align_grid``).

House style as in :mod:`pocketrefl.align._kernels`: contiguous arrays and scalars, no
validation; :mod:`pocketrefl.align.grid` validates and calls these.

**Band.** Row i (reference index, 0-based) may use the source columns lo[i] .. hi[i]. From a
centre path c (source index expected for reference index i) and a half-width w the rows start
as ``[round(c_i) - w, round(c_i) + w]`` clipped to the grid, and are then *repaired* so that the
band is a connected staircase that holds (0, 0) and (n-1, m-1): lo[0] = 0, hi[n-1] = m-1, hi is
made non-decreasing (running maximum forwards), lo non-decreasing (running minimum backwards)
and every row touches the previous one (lo[i] <= hi[i-1] + 1, by raising hi[i-1]). Every cell
of such a band is reachable from (0, 0) by the three DTW steps, and (n-1, m-1) from every cell.

**DP.** The same recurrence, expressions, tie-breaking and match-only rule as ``dtw_core`` /
``_dtw_lanes``; cells outside the band are infinite. So a band cell whose three predecessors
hold the full search's values and whose full-search choice lies in the band gets bit-identical
E, counters and step code. E and the insertion counters live in rolling rows of length m (as in
the full kernel); the predecessors are stored ragged, row i at ``off[i] + j - lo[i]``, so the
big scratch is sum_i (hi[i] - lo[i] + 1) ~ n (2 w + 1) bytes per lane, not n m.

**Edge.** A band cell is an *edge cell* if one of its DTW predecessors or successors inside the
n x m grid lies outside the band (for a staircase: j = lo[i] > 0, j = hi[i] < m - 1,
j > hi[i-1], or j < lo[i+1]). The back-trace reports whether the optimal banded path visits an
edge cell ("touched"): only then can a path through outside cells have entered the banded
path's neighbourhood directly. (This is a heuristic certificate, not a proof: see
:mod:`pocketrefl.align.grid`.)

**Lanes.** As in the full kernel, L pixels run in lock-step (lane index innermost) over one
shared band: the union of their own bands (then repaired). A pixel's band is therefore a
superset of its own |j - c(i)| <= w rows; its edge test is against the shared band.
"""

from __future__ import annotations

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange

from ._kernels import (
    _finish_pixel,
    _prepare_source,
    backtrace_lanes,
    cell_lanes,
    dtw_core,
    match_barrier,
    path_forwards,
    warp_apply,
)

__all__ = [
    "BAND_LANES",
    "band_repair",
    "band_from_centre",
    "dtw_band_lanes",
    "backtrace_band",
    "dtw_band_pair",
    "grid_centres",
    "band_grid_kernel",
    "full_pixels_kernel",
]

#: Pixels per lock-step group of the banded kernel (see ``band_grid_kernel``): a coarse cell
#: of up to BAND_LANES_MAX texels runs as one group of that many lanes (rounded up to a
#: multiple of LANE_ROUND), a bigger one in groups of BAND_LANES.
BAND_LANES = 64
BAND_LANES_MAX = 96
LANE_ROUND = 8
_INF = np.inf


@njit
def band_repair(lo, hi, m):
    """Make rows lo..hi (clipped to [0, m-1]) a connected staircase from (0, 0) to (n-1, m-1)."""
    n = lo.shape[0]
    for i in range(n):
        if lo[i] < 0:
            lo[i] = 0
        if hi[i] > m - 1:
            hi[i] = m - 1
        if lo[i] > m - 1:
            lo[i] = m - 1
        if hi[i] < 0:
            hi[i] = 0
    lo[0] = 0
    hi[n - 1] = m - 1
    for i in range(1, n):
        if hi[i] < hi[i - 1]:
            hi[i] = hi[i - 1]
    for i in range(n - 2, -1, -1):
        if lo[i] > lo[i + 1]:
            lo[i] = lo[i + 1]
    for i in range(n):
        if hi[i] < lo[i]:
            hi[i] = lo[i]
    # hi = max(hi, lo) of two non-decreasing sequences: still non-decreasing. Raising hi[i-1]
    # to lo[i] - 1 < hi[i] keeps it so and never breaks row i-2's contact with row i-1.
    for i in range(1, n):
        if lo[i] > hi[i - 1] + 1:
            hi[i - 1] = lo[i] - 1


@njit
def band_from_centre(centre, width, m, lo, hi, off):
    """Rows of the band |j - round(c_i)| <= width, repaired; ragged offsets; returns #cells."""
    n = centre.shape[0]
    for i in range(n):
        c = np.int64(np.floor(centre[i] + 0.5))
        lo[i] = c - width
        hi[i] = c + width
    band_repair(lo, hi, m)
    return band_offsets(lo, hi, off)


@njit
def band_offsets(lo, hi, off):
    """off[i] = cells in rows < i; returns the total."""
    n = lo.shape[0]
    s = 0
    for i in range(n):
        off[i] = s
        s += hi[i] - lo[i] + 1
    off[n] = s
    return s


@njit
def dtw_band_lanes(p3, q3, barrier, lam, lo, hi, off, E, ins, kdel, eleft, ediag, pred):
    """Banded ``_dtw_lanes``: L pixels in lock-step over the rows lo..hi; lane index last.

    q3 (m, L) float64, barrier (m, L) float64 (the match-only rule, ``match_barrier``), lo / hi
    (n,) int64 a repaired band, off (n+1,) its ragged offsets, scratch E (m, L) float64, ins
    (m, L) and kdel (L,) counters (float64 in the kernels, see ``cell_lanes``), eleft, ediag (L,),
    output pred (>= off[n], L) uint8. The total cost of lane l is left in E[m-1, l].
    """
    n = p3.shape[0]
    m = q3.shape[0]
    L = q3.shape[1]
    for j in range(m):
        for l in range(L):
            E[j, l] = _INF
            ins[j, l] = 0
    for i in range(n):
        a = lo[i]
        b = hi[i]
        pi = p3[i]
        # The diagonal predecessor of the first cell: in row i-1's band only if a-1 >= lo[i-1]
        # (columns left of lo[i-1] hold stale values); columns right of hi[i-1] were never
        # written, so they still hold inf / 0.
        read = i > 0 and a > 0 and a - 1 >= lo[i - 1]
        d0 = 0.0 if (a == 0 and i == 0) else _INF
        for l in range(L):
            ediag[l] = E[a - 1, l] if read else d0
            eleft[l] = _INF
            kdel[l] = 0
        # Columns left of lo[i-1] (stale) are not read again (lo is non-decreasing); columns
        # right of hi[i-1] were never written (hi is non-decreasing): E = inf, ins = 0 there.
        base = off[i] - a
        for j in range(a, b + 1):
            Ej = E[j]
            insj = ins[j]
            q3j = q3[j]
            barj = barrier[j]
            predij = pred[base + j]
            cell_lanes(L, pi, lam, Ej, insj, q3j, barj, predij, ediag, eleft, kdel)


@njit
def _is_edge(i, j, n, m, lo, hi):
    if j == lo[i] and j > 0:
        return True
    if j == hi[i] and j < m - 1:
        return True
    if i > 0 and j > hi[i - 1]:
        return True
    if i < n - 1 and j < lo[i + 1]:
        return True
    return False


@njit
def backtrace_band(pred, lane, lo, hi, off, n, m, path_i, path_j):
    """Back-trace lane ``lane`` of a banded fill; returns (h, touched); h = -1 if it left the band.

    ``touched`` is True if the path visits an edge cell of the band (module docstring).
    """
    i = n - 1
    j = m - 1
    k = 0
    touched = False
    while True:
        path_i[k] = i
        path_j[k] = j
        k += 1
        if _is_edge(i, j, n, m, lo, hi):
            touched = True
        if i == 0 and j == 0:
            break
        st = pred[off[i] + j - lo[i], lane]
        if st == 0:
            i -= 1
            j -= 1
        elif st == 1:
            i -= 1
        else:
            j -= 1
        if i < 0 or j < 0 or j < lo[i] or j > hi[i]:
            return -1, True
    for a in range(k // 2):
        b = k - 1 - a
        t = path_i[a]
        path_i[a] = path_i[b]
        path_i[b] = t
        t = path_j[a]
        path_j[a] = path_j[b]
        path_j[b] = t
    return k, touched


@njit
def dtw_band_pair(p3, q, centre, width, use_tau, tau, lam, path_i, path_j, lo, hi):
    """One pair about ``centre`` (n,) float64; returns (cost, h, touched); h = -1 if no path.

    lo, hi (n,) int64 outputs: the repaired band that was searched.
    """
    n = p3.shape[0]
    m = q.shape[0]
    off = np.empty(n + 1, np.int64)
    S = band_from_centre(centre, width, m, lo, hi, off)
    q3 = np.empty(m)
    mo = np.empty(m, np.uint8)
    _prepare_source(q, use_tau, tau, q3, mo)
    q3L = q3.reshape((m, 1)).copy()
    barL = np.empty((m, 1))
    match_barrier(mo, 0, barL)
    E = np.empty((m, 1))
    ins = np.empty((m, 1))
    kdel = np.empty(1)
    eleft = np.empty(1)
    ediag = np.empty(1)
    pred = np.empty((S, 1), np.uint8)
    dtw_band_lanes(p3, q3L, barL, lam, lo, hi, off, E, ins, kdel, eleft, ediag, pred)
    cost = E[m - 1, 0]
    if not np.isfinite(cost):
        return cost, -1, True
    h, touched = backtrace_band(pred, 0, lo, hi, off, n, m, path_i, path_j)
    return cost, h, touched


@njit
def _bracket(v, grid):
    """Index a with grid[a] <= v <= grid[a+1] (grid sorted, len >= 1) and the weight of a+1."""
    G = grid.shape[0]
    if G == 1:
        return 0, 0.0
    a = 0
    while a < G - 2 and grid[a + 1] <= v:
        a += 1
    t = (v - grid[a]) / (grid[a + 1] - grid[a])
    return a, t


@njit
def grid_centres(k, rx, ys, xs, coarse_pos, out, spread):
    """Bilinear centre path of pixel k (row-major over rx columns) from the coarse warps.

    ys (Gy,), xs (Gx,) int64 coarse rows / columns; coarse_pos (Gy, Gx, n) float32 their
    positions. Writes out (n,) float64; returns max_i of the spread (max - min) of the four
    corner positions (the disagreement of the neighbours) if ``spread`` else 0.
    """
    y = k // rx
    x = k - y * rx
    a, ty = _bracket(np.float64(y), ys)
    b, tx = _bracket(np.float64(x), xs)
    a1 = a + 1 if ys.shape[0] > 1 else a
    b1 = b + 1 if xs.shape[0] > 1 else b
    w00 = (1.0 - ty) * (1.0 - tx)
    w01 = (1.0 - ty) * tx
    w10 = ty * (1.0 - tx)
    w11 = ty * tx
    n = out.shape[0]
    worst = 0.0
    for i in range(n):
        p00 = np.float64(coarse_pos[a, b, i])
        p01 = np.float64(coarse_pos[a, b1, i])
        p10 = np.float64(coarse_pos[a1, b, i])
        p11 = np.float64(coarse_pos[a1, b1, i])
        out[i] = w00 * p00 + w01 * p01 + w10 * p10 + w11 * p11
        if spread:
            hi_ = max(max(p00, p01), max(p10, p11))
            lo_ = min(min(p00, p01), min(p10, p11))
            if hi_ - lo_ > worst:
                worst = hi_ - lo_
    return worst


@njit
def _corners(k, rx, ys, xs):
    """Coarse rows a, a1 and columns b, b1 around pixel k (row-major, rx columns)."""
    y = k // rx
    x = k - y * rx
    a, _ = _bracket(np.float64(y), ys)
    b, _ = _bracket(np.float64(x), xs)
    a1 = a + 1 if ys.shape[0] > 1 else a
    b1 = b + 1 if xs.shape[0] > 1 else b
    return a, a1, b, b1


@njit
def grid_envelope(k, rx, ys, xs, coarse_pos, lo_out, hi_out):
    """Per reference index, min and max of the four surrounding coarse texels' positions."""
    y = k // rx
    x = k - y * rx
    a, _ = _bracket(np.float64(y), ys)
    b, _ = _bracket(np.float64(x), xs)
    a1 = a + 1 if ys.shape[0] > 1 else a
    b1 = b + 1 if xs.shape[0] > 1 else b
    for i in range(lo_out.shape[0]):
        p00 = np.float64(coarse_pos[a, b, i])
        p01 = np.float64(coarse_pos[a, b1, i])
        p10 = np.float64(coarse_pos[a1, b, i])
        p11 = np.float64(coarse_pos[a1, b1, i])
        lo_out[i] = min(min(p00, p01), min(p10, p11))
        hi_out[i] = max(max(p00, p01), max(p10, p11))


@njit
def _band_range(
    g0,
    g1,
    gstep,
    idx,
    gstart,
    rx,
    ys,
    xs,
    coarse_pos,
    coarse_cost,
    cost_ratio,
    width,
    envelope,
    p3,
    Q,
    use_tau,
    tau,
    lam,
    X,
    F,
    warped,
    out_flags,
    pos,
    cost,
    touched,
    cells,
    cap,
):
    """Banded alignment of the lane groups g0, g0 + gstep, ... < g1 (one share; see the kernel)."""
    n = p3.shape[0]
    m = Q.shape[1]
    C = X.shape[2]
    # Lane scratch for the widest group, viewed per group as C-contiguous (rows, Lg) arrays.
    L = LANE_ROUND
    for g in range(g0, g1, gstep):
        L = max(L, -(-(gstart[g + 1] - gstart[g]) // LANE_ROUND) * LANE_ROUND)
    q3buf = np.empty(m * L)
    barbuf = np.empty(m * L)
    Ebuf = np.empty(m * L)
    insbuf = np.empty(m * L)
    kdel = np.empty(L)
    eleft = np.empty(L)
    ediag = np.empty(L)
    q3 = np.empty(m)
    mo = np.empty(m, np.uint8)
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    off = np.empty(n + 1, np.int64)
    centre = np.empty(n)
    centre_hi = np.empty(n)
    path_i = np.empty(n + m, np.int64)
    path_j = np.empty(n + m, np.int64)
    acc = np.empty((n, C + 2))
    predbuf = np.empty(cap * L, np.uint8)
    PI = np.empty((L, n + m), np.int64)
    PJ = np.empty((L, n + m), np.int64)
    hL = np.empty(L, np.int64)
    tL = np.empty(L, np.bool_)
    for g in range(g0, g1, gstep):
        k0 = gstart[g]
        cnt = gstart[g + 1] - k0
        # Union of the lanes' bands |j - round(c_l(i))| <= width.
        for i in range(n):
            lo[i] = m
            hi[i] = -1
        for l in range(cnt):
            if envelope:
                grid_envelope(idx[k0 + l], rx, ys, xs, coarse_pos, centre, centre_hi)
            else:
                grid_centres(idx[k0 + l], rx, ys, xs, coarse_pos, centre, False)
            for i in range(n):
                c = np.int64(np.floor(centre[i] + 0.5))
                c1 = np.int64(np.floor(centre_hi[i] + 0.5)) if envelope else c
                if c - width < lo[i]:
                    lo[i] = c - width
                if c1 + width > hi[i]:
                    hi[i] = c1 + width
        band_repair(lo, hi, m)
        S = band_offsets(lo, hi, off)
        Lg = -(-cnt // LANE_ROUND) * LANE_ROUND
        if S * Lg > predbuf.shape[0]:
            predbuf = np.empty(S * Lg, np.uint8)
        pred = predbuf[: S * Lg].reshape((S, Lg))
        q3L = q3buf[: m * Lg].reshape((m, Lg))
        barL = barbuf[: m * Lg].reshape((m, Lg))
        EL = Ebuf[: m * Lg].reshape((m, Lg))
        insL = insbuf[: m * Lg].reshape((m, Lg))
        for l in range(Lg):
            if l < cnt:
                _prepare_source(Q[idx[k0 + l]], use_tau, tau, q3, mo)
                for j in range(m):
                    q3L[j, l] = q3[j]
                match_barrier(mo, l, barL)
            else:
                for j in range(m):
                    q3L[j, l] = 0.0
                    barL[j, l] = 0.0
        dtw_band_lanes(p3, q3L, barL, lam, lo, hi, off, EL, insL, kdel, eleft, ediag, pred)
        backtrace_lanes(pred, cnt, lo, hi, off, True, PI, PJ, hL, tL)
        for l in range(cnt):
            k = idx[k0 + l]
            c_k = EL[m - 1, l]
            cells[k] = S
            if not np.isfinite(c_k) or hL[l] < 0:
                touched[k] = 2
                continue
            if tL[l]:
                touched[k] = 1
                continue
            h = hL[l]
            path_forwards(PI, PJ, l, h, path_i, path_j)
            a, a1, b, b1 = _corners(k, rx, ys, xs)
            cmax = max(
                max(coarse_cost[a, b], coarse_cost[a, b1]),
                max(coarse_cost[a1, b], coarse_cost[a1, b1]),
            )
            if c_k > cost_ratio * cmax:
                touched[k] = 3
                continue
            touched[k] = 0
            warp_apply(path_i, path_j, h, X[k], F[k], warped[k], out_flags[k], pos[k], acc)
            cost[k] = c_k


@pjit
def band_grid_kernel(
    idx,
    gstart,
    rx,
    ys,
    xs,
    coarse_pos,
    coarse_cost,
    cost_ratio,
    width,
    envelope,
    p3,
    Q,
    use_tau,
    tau,
    lam,
    X,
    F,
    warped,
    out_flags,
    pos,
    cost,
    touched,
    cells,
    nchunks,
    cap,
):
    """Banded alignment of the pixels ``idx`` (int64) about their coarse neighbours' warps.

    Lane group g is ``idx[gstart[g]:gstart[g+1]]`` (pixels of one coarse cell, at most
    BAND_LANES_MAX; the group runs that many lanes rounded up to a multiple of LANE_ROUND).
    The group searches the union of its pixels' bands: with ``envelope``, rows
    [min - width, max + width] of the four surrounding coarse warps (the same for a whole
    coarse cell); else |j - round(c(i))| <= width about each pixel's bilinear centre c.

    Pixel k's centre path c is the bilinear interpolation of the coarse warps ``coarse_pos``
    (Gy, Gx, n) float32 at (k // rx, k % rx) between the coarse rows ``ys`` and columns ``xs``.
    Writes warped / out_flags / pos / cost of pixel k (as ``align_batch_kernel``), touched[k]
    (uint8: 0 accepted; else rerun it with the full search, its other outputs being then
    unspecified: 1 the banded path visits an edge cell, 2 no banded path exists, 3 its banded
    cost exceeds ``cost_ratio`` times the largest full-search cost of its four coarse
    neighbours, ``coarse_cost`` (Gy, Gx) float64) and cells[k] (cells of its group's band).
    ``prange`` over ``nchunks`` interleaved shares of lane groups (share c takes groups c,
    c + nchunks, ...: the cost of a group follows the target's content, so contiguous shares
    left one thread ~10 % more cells than the other on the demo's map); ``cap`` is the initial
    predecessor scratch rows per thread (grown on demand).
    """
    groups = gstart.shape[0] - 1
    for c in prange(nchunks):
        _band_range(
            c,
            groups,
            nchunks,
            idx,
            gstart,
            rx,
            ys,
            xs,
            coarse_pos,
            coarse_cost,
            cost_ratio,
            width,
            envelope,
            p3,
            Q,
            use_tau,
            tau,
            lam,
            X,
            F,
            warped,
            out_flags,
            pos,
            cost,
            touched,
            cells,
            cap,
        )


@pjit
def full_pixels_kernel(idx, p3, Q, use_tau, tau, lam, X, F, warped, out_flags, pos, cost, relaxed):
    """Full search of a few pixels ``idx`` one at a time (scalar ``dtw_core``), ``prange``.

    For lists too short to fill the lock-step groups of ``align_batch_kernel`` (the idle lanes
    would cost as much as real ones). Bit-identical to it per pixel.
    """
    n = p3.shape[0]
    m = Q.shape[1]
    C = X.shape[2]
    for t in prange(idx.shape[0]):
        k = idx[t]
        q3 = np.empty(m)
        mo = np.empty(m, np.uint8)
        E = np.empty(m)
        ins = np.empty(m, np.int64)
        pred_flat = np.empty(n * m, np.uint8)
        path_i = np.empty(n + m, np.int64)
        path_j = np.empty(n + m, np.int64)
        acc = np.empty((n, C + 2))
        s = (q3, mo, E, ins, pred_flat, path_i, path_j, acc)
        _prepare_source(Q[k], use_tau, tau, q3, mo)
        c_k = dtw_core(p3, q3, mo, lam, max(n, m), E, ins, pred_flat)
        _finish_pixel(
            k,
            p3,
            Q[k],
            tau,
            lam,
            max(n, m),
            c_k,
            pred_flat.reshape((n, m, 1)),
            0,
            X,
            F,
            warped,
            out_flags,
            pos,
            cost,
            relaxed,
            s,
        )
