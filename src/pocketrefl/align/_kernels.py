"""Numba kernels of the adapted dynamic time warping (method.md section 5, Appendix).

House style: contiguous arrays and scalars only, no validation, no optional arguments. The public
functions in :mod:`pocketrefl.align.dtw` validate and call these. The slow, obviously-correct
version is ``tests/naive/dtw_naive.py``; these kernels reproduce it bit for bit (same
floating-point expressions in the same order, same tie-breaking).

Indices here are 0-based: cell (i, j) is the paper's (i + 1, j + 1); the paper's border row and
column 0 are the implicit values "infinite" and the origin E[-1, -1] = 0.

Memory per sequence pair: one uint8 predecessor per cell (n * m bytes), one rolling row of E
(float64) and one rolling row of insertion counters (int64; float64 holding the same integers
in the lane kernels, see :func:`cell_lanes`), both of length m; the deletion counter runs along
the row as a scalar. E and the insertion counters are updated in place: the value above
(i - 1, j) is read before it is overwritten and carried as the next cell's diagonal.

Step codes stored in the predecessor matrix: 0 match (from (i-1, j-1)), 1 insertion (from
(i-1, j), the reference advances alone), 2 deletion (from (i, j-1), the source advances alone).

Speed: one DP row is a serial chain (E[i, j] needs E[i, j-1]), so a single pair is latency
bound. The batch kernel therefore advances ``LANES`` pixels in lock-step (structure of arrays,
lane index innermost): the lane loop has no loop-carried dependency and LLVM vectorizes it.
Measured on the development machine (Xeon, 2 cores, contended; one core, 900 x 900, kernel
only): scalar pair ~0.33 G cells/s; 8 / 32 / 64 / 128 lanes ~0.44 / 0.70 / 0.85 / 0.9 G cells/s
(below 32 lanes the per-cell-column overhead of the lane loop dominates; LLVM emits 4-wide
AVX2/AVX-512VL code for it). End to end (with back-trace and warp) 64 lanes measured 1.35-1.45x
faster than 32, so groups of ~64 it is: a share of P pixels runs in ceil(P / LANES_MAX)
groups of equal size (at most LANES_MAX = 80 lanes, rounded up to a multiple of LANE_ROUND), at
(LANES_MAX + 1) * n * m bytes of scratch per thread (~66 MB at 900 x 900). float32 E was
measured no faster (~0.7 G cells/s at 64 lanes) and would break bit-equality with the float64
reference, so everything runs in float64.
"""

from __future__ import annotations

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange

__all__ = [
    "LANES",
    "dtw_core",
    "backtrace",
    "backtrace_lanes",
    "path_forwards",
    "warp_apply",
    "dtw_pair",
    "align_batch_kernel",
    "align_batch_serial",
    "cell_lanes",
    "match_barrier",
    "count_nonfinite",
]

LANES = 64
LANES_MAX = 80
LANE_ROUND = 8
_INF = np.inf


@njit
def dtw_core(p3, q3, match_only, lam, width, E, ins, pred):
    """Fill the predecessor matrix of one pair; return the total cost E[n-1, m-1].

    p3 (n,) float64 cubed reference, q3 (m,) float64 cubed source, match_only (m,) uint8,
    lam float, width int (half-width of the band |i - j| <= width; >= max(n, m) for the full
    search), scratch E (m,) float64, ins (m,) int64, output pred (n * m,) uint8 (row-major).
    Cells outside the band are left unwritten in pred. Returns inf if no admissible path.
    """
    n = p3.shape[0]
    m = q3.shape[0]
    for j in range(m):
        E[j] = _INF
        ins[j] = 0
    for i in range(n):
        lo = max(0, i - width)
        hi = min(m - 1, i + width)
        pi = p3[i]
        if lo == 0:
            ediag = 0.0 if i == 0 else _INF
        else:
            ediag = E[lo - 1]
        eleft = _INF
        kdel = 0
        row = i * m
        for j in range(lo, hi + 1):
            up = E[j]
            d = pi - q3[j]
            c = d * d
            best = ediag + c
            st = 0
            ki = ins[j] + 1
            kd = kdel + 1
            if match_only[j] == 0:
                ci = up + (c + lam * ki)
                cd = eleft + (c + lam * kd)
                if ci < best:
                    best = ci
                    st = 1
                if cd < best:
                    best = cd
                    st = 2
            ins[j] = ki if st == 1 else 0
            kdel = kd if st == 2 else 0
            pred[row + j] = st
            ediag = up
            E[j] = best
            eleft = best
    return E[m - 1]


@njit
def backtrace(pred, lane, path_i, path_j):
    """Follow the predecessors from (n-1, m-1) to (0, 0); write the path forwards.

    pred (n, m, L) uint8 step codes of lane ``lane``; path_i, path_j (>= n + m - 1,) int64
    outputs. Returns the path length h, or -1 if the walk left the grid (only possible when
    the total cost was infinite).
    """
    i = pred.shape[0] - 1
    j = pred.shape[1] - 1
    k = 0
    while True:
        path_i[k] = i
        path_j[k] = j
        k += 1
        if i == 0 and j == 0:
            break
        st = pred[i, j, lane]
        if st == 0:
            i -= 1
            j -= 1
        elif st == 1:
            i -= 1
        else:
            j -= 1
        if i < 0 or j < 0:
            return -1
    for a in range(k // 2):
        b = k - 1 - a
        t = path_i[a]
        path_i[a] = path_i[b]
        path_i[b] = t
        t = path_j[a]
        path_j[a] = path_j[b]
        path_j[b] = t
    return k


@njit
def backtrace_lanes(pred, cnt, lo, hi, off, edges, PI, PJ, h, touched):
    """Back-trace lanes 0..cnt-1 of one lock-step fill together, one step of each per round.

    ``pred`` (rows, L) uint8: the step codes of cell (i, j) in row ``off[i] + j - lo[i]`` (the
    full search: lo = 0, hi = m - 1, off[i] = i m); lo / hi (n,) the band's columns per row.
    Writes lane l's path *backwards* from (n-1, m-1) into PI[l, :h[l]], PJ[l, :h[l]]; h[l] = -1
    if the walk left the band (only when its cost was infinite). With ``edges``, touched[l]
    says whether the path visits an edge cell of the band (``_band_kernels`` docstring).

    The same walk as :func:`backtrace` lane by lane, but the lanes advance together: the
    texels of one group have nearly the same paths, so at each round most lanes read the same
    64-byte row of ``pred`` (the codes of one cell for all lanes). One lane at a time instead
    reads a new cache line at every step, from a scratch far larger than the caches.
    """
    # The edge test and the step are written out, not shared with backtrace / backtrace_band:
    # with them as helper functions (inlined or not) this walk measured 4x slower.
    n = lo.shape[0]
    m = hi[n - 1] + 1
    ci = np.empty(cnt, np.int64)
    cj = np.empty(cnt, np.int64)
    walking = np.ones(cnt, np.bool_)
    for l in range(cnt):
        ci[l] = n - 1
        cj[l] = m - 1
        h[l] = 0
        touched[l] = False
    active = cnt
    while active > 0:
        for l in range(cnt):
            if not walking[l]:
                continue
            i = ci[l]
            j = cj[l]
            k = h[l]
            PI[l, k] = i
            PJ[l, k] = j
            h[l] = k + 1
            if edges and not touched[l]:
                if (j == lo[i] and j > 0) or (j == hi[i] and j < m - 1):
                    touched[l] = True
                elif (i > 0 and j > hi[i - 1]) or (i < n - 1 and j < lo[i + 1]):
                    touched[l] = True
            if i == 0 and j == 0:
                walking[l] = False
                active -= 1
                continue
            st = pred[off[i] + j - lo[i], l]
            if st == 0:
                i -= 1
                j -= 1
            elif st == 1:
                i -= 1
            else:
                j -= 1
            if i < 0 or j < 0 or j < lo[i] or j > hi[i]:
                h[l] = -1
                touched[l] = True
                walking[l] = False
                active -= 1
                continue
            ci[l] = i
            cj[l] = j


@njit
def path_forwards(PI, PJ, lane, h, path_i, path_j):
    """Lane ``lane``'s backward path of :func:`backtrace_lanes` into path_i / path_j, forwards."""
    for k in range(h):
        path_i[k] = PI[lane, h - 1 - k]
        path_j[k] = PJ[lane, h - 1 - k]


@njit
def warp_apply(path_i, path_j, h, X, F, out, out_flags, pos, acc):
    """Eq. 10: for every reference index t, average the source rows matched to it.

    path_i, path_j (h,) a valid monotone path covering every reference index; X (m, C) source
    values, F (m,) bool source flags; outputs out (n, C), out_flags (n,) bool (any matched
    source flagged), pos (n,) mean matched source index; scratch acc (n, C + 2) float64.

    One pass over the path adds each step into its reference index's row of ``acc`` (the
    sums of the C channels, of the source indices and the count), then a pass over the rows
    divides: the same float64 sums, in the same order, as averaging run by run, without a
    branch per step (1.4x faster on a tile's paths).
    """
    n = out.shape[0]
    C = X.shape[1]
    for t in range(n):
        for c in range(C + 2):
            acc[t, c] = 0.0
        out_flags[t] = False
    for k in range(h):
        t = path_i[k]
        j = path_j[k]
        for c in range(C):
            acc[t, c] += X[j, c]
        acc[t, C] += j
        acc[t, C + 1] += 1.0
        out_flags[t] = out_flags[t] or F[j]
    for t in range(n):
        cnt = acc[t, C + 1]
        for c in range(C):
            out[t, c] = acc[t, c] / cnt
        pos[t] = acc[t, C] / cnt


@njit
def _prepare_source(q, use_tau, tau, q3, match_only):
    """Cubes of one source row and its match-only mask (q_j > tau * max(q))."""
    m = q.shape[0]
    qmax = -_INF
    for j in range(m):
        v = np.float64(q[j])
        q3[j] = v * v * v
        if v > qmax:
            qmax = v
    thr = tau * qmax
    for j in range(m):
        match_only[j] = 1 if (use_tau and np.float64(q[j]) > thr) else 0


@pjit
def count_nonfinite(x):
    """Number of NaN / infinite values of the 1-D float array ``x`` (``prange`` over blocks).

    ``v - v`` is 0.0 for a finite v and NaN otherwise, so the count is an integer sum of one
    comparison per value: branch-free, vectorized, one pass at memory speed. On a tile's
    calibrated samples (16,641 x 900 x 3 float32, 180 MB; 2 threads) 7.5-8.3 ms against
    24.6-25.4 ms for the ``np.isfinite(np.sum(a, dtype=float64))`` it replaced.
    """
    n = x.shape[0]
    block = 1 << 16
    bad = 0
    for b in prange((n + block - 1) // block):
        c = 0
        for i in range(b * block, min(n, (b + 1) * block)):
            v = x[i]
            c += (v - v) != 0.0
        bad += c
    return bad


@njit
def dtw_pair(p3, q, use_tau, tau, lam, width, path_i, path_j):
    """One pair, for :func:`pocketrefl.align.dtw_path`: returns (cost, h); h = -1 if no path."""
    n = p3.shape[0]
    m = q.shape[0]
    q3 = np.empty(m)
    match_only = np.empty(m, np.uint8)
    E = np.empty(m)
    ins = np.empty(m, np.int64)
    pred = np.empty(n * m, np.uint8)
    _prepare_source(q, use_tau, tau, q3, match_only)
    cost = dtw_core(p3, q3, match_only, lam, width, E, ins, pred)
    if not np.isfinite(cost):
        return cost, -1
    return cost, backtrace(pred.reshape((n, m, 1)), 0, path_i, path_j)


@njit(inline="always")
def cell_lanes(L, pi, lam, Ej, insj, q3j, barj, predij, ediag, eleft, kdel):
    """One cell (i, j) of the DP for L pixels in lock-step (the appendix's recurrence, Eq. 20).

    ``Ej``/``insj``: row-i values of E and C_ins at column j (updated in place; on entry they
    hold row i-1's); ``ediag``/``eleft``: E at (i-1, j-1) and (i, j-1); ``kdel``: C_del at
    (i, j-1); ``barj``: the match-only rule of source sample j as a barrier (0.0 where the
    insertion and deletion steps are allowed, +inf where only a match is, see
    :func:`match_barrier`); ``predij``: chosen step (0 match, 1 insertion, 2 deletion). Ties
    prefer match, then insertion, then deletion.

    The barrier is added to both step costs: ``x + 0.0`` is ``x`` exactly (the costs are
    >= +0.0 or NaN), and ``x + inf`` is +inf (or NaN), which never compares below the match
    cost, so the codes and values are bit for bit those of ``dtw_core``'s ``match_only[j] ==
    0`` test. The test as a uint8 flag cost a byte load, a compare, a sign extension to 64
    bits and two ands per 4 lanes; on the AMD EPYC (Zen 3, AVX2) the barrier measured
    0.64-0.65 -> 0.67-0.69 G lane-cells/s (one core, 900 x 900, 64 lanes).

    The counters may be of any type that holds the integers up to n + m exactly; the lane
    kernels use float64. With integer counters ``lam * ki`` needs an integer-to-double
    conversion per lane, and AVX2 has no packed int64 -> double instruction (AVX-512DQ has):
    LLVM then converted the lanes one by one (vpextrq + scalar vcvtsi2sd, 8 per 4 lanes). With
    float64 counters the whole cell is packed arithmetic. On an AMD EPYC with AVX2 only (one
    core, 900 x 900, 80 lanes) that measured 0.37 -> 0.73 G lane-cells/s, and 0.28 -> 0.45 G
    cells/s for the whole ``align_batch`` (benchmarks/dtw.py --quick), with bit-identical E,
    codes and paths (every counter value is an integer below 2^53).

    The step code is formed arithmetically (2 td + (ti and not td)) and the counters by
    selects: no short-circuit branch is left in the lane loop. On one 64-lane group of the
    full-frame benchmark capture that measured 0.82 -> 1.0 G cells/s (one core, best of 12),
    and 1.0-1.15x on a whole 129 x 129 tile's ``align_grid``, with bit-identical E, codes and
    paths.
    """
    for l in range(L):
        up = Ej[l]
        d = pi - q3j[l]
        c = d * d
        ki = insj[l] + 1
        kd = kdel[l] + 1
        cm = ediag[l] + c
        ci = (up + (c + lam * ki)) + barj[l]
        cd = (eleft[l] + (c + lam * kd)) + barj[l]
        ti = ci < cm
        best = ci if ti else cm
        td = cd < best
        best = cd if td else best
        tin = ti & (~td)
        insj[l] = ki if tin else 0
        kdel[l] = kd if td else 0
        predij[l] = np.uint8(td) * np.uint8(2) + np.uint8(tin)
        ediag[l] = up
        Ej[l] = best
        eleft[l] = best


@njit
def match_barrier(match_only, lane, out):
    """Lane ``lane`` of the barrier array ``out`` (m, L) float64 from a uint8 match-only mask:
    +inf where the source sample is match-only, 0.0 elsewhere (:func:`cell_lanes`)."""
    for j in range(match_only.shape[0]):
        out[j, lane] = _INF if match_only[j] != 0 else 0.0


@njit
def _dtw_lanes(p3, q3, barrier, lam, width, E, ins, kdel, eleft, ediag, pred):
    """``dtw_core`` for LANES pixels in lock-step; arrays carry the lane index last.

    q3 (m, L) float64, barrier (m, L) float64 (the match-only rule, :func:`match_barrier`),
    E (m, L) float64, ins (m, L) counters (float64 in the kernels), scratch kdel (L,) counters,
    eleft, ediag (L,), pred (n, m, L) uint8. The total cost of lane l is left in E[m-1, l].
    Same expressions as ``dtw_core``, with the branches turned into selects.
    """
    n = p3.shape[0]
    m = q3.shape[0]
    L = q3.shape[1]
    for j in range(m):
        for l in range(L):
            E[j, l] = _INF
            ins[j, l] = 0
    for i in range(n):
        lo = max(0, i - width)
        hi = min(m - 1, i + width)
        pi = p3[i]
        for l in range(L):
            if lo == 0:
                ediag[l] = 0.0 if i == 0 else _INF
            else:
                ediag[l] = E[lo - 1, l]
            eleft[l] = _INF
            kdel[l] = 0
        for j in range(lo, hi + 1):
            Ej = E[j]
            insj = ins[j]
            q3j = q3[j]
            barj = barrier[j]
            predij = pred[i, j]
            cell_lanes(L, pi, lam, Ej, insj, q3j, barj, predij, ediag, eleft, kdel)


@njit
def _finish_pixel(
    k, p3, Qk, tau, lam, width, cost_k, pred, lane, X, F, warped, out_flags, pos, cost, relaxed, s
):
    """Back-trace and warp pixel k from lane ``lane`` of its filled predecessors ``pred``.

    If no admissible path exists (infinite cost), the pixel is re-run without the match-only
    rule and marked relaxed. ``s`` is the per-thread scratch tuple
    (q3, match_only, E, ins, pred_flat, path_i, path_j, acc).
    """
    q3, match_only, E, ins, pred_flat, path_i, path_j, acc = s
    n = p3.shape[0]
    m = Qk.shape[0]
    rel = False
    if not np.isfinite(cost_k):
        _prepare_source(Qk, False, tau, q3, match_only)
        cost_k = dtw_core(p3, q3, match_only, lam, width, E, ins, pred_flat)
        pred = pred_flat.reshape((n, m, 1))
        lane = 0
        rel = True
    h = backtrace(pred, lane, path_i, path_j)
    warp_apply(path_i, path_j, h, X[k], F[k], warped[k], out_flags[k], pos[k], acc)
    cost[k] = cost_k
    relaxed[k] = rel


@njit
def _align_range(
    start,
    stop,
    p3,
    Q,
    use_tau,
    tau,
    lam,
    width,
    X,
    F,
    warped,
    out_flags,
    pos,
    cost,
    relaxed,
    predflat,
):
    """Align pixels start..stop-1 with one set of scratch buffers (one thread's share).

    The share runs in ``ceil(N / LANES_MAX)`` lock-step groups of (nearly) equal size, each
    with its size rounded up to a multiple of LANE_ROUND lanes (the extra lanes are dummies):
    289 pixels are 4 groups of 72-73, not 4 of 64 and one of 33 in 64 lanes. Each lane's DP
    is its own, so the grouping does not change any result. ``predflat`` (>= n m LANES_MAX)
    uint8 is the big scratch (the lanes' predecessors), owned by the calling thread and viewed
    as (n, m, lanes) per group; the small scratch is allocated here.
    """
    n = p3.shape[0]
    m = Q.shape[1]
    C = X.shape[2]
    L = LANES_MAX
    q3buf = np.empty(m * L)
    barbuf = np.empty(m * L)
    Ebuf = np.empty(m * L)
    insbuf = np.empty(m * L)
    kdel = np.empty(L)
    eleft = np.empty(L)
    ediag = np.empty(L)
    pred_flat = np.empty(n * m, np.uint8)
    q3 = np.empty(m)
    match_only = np.empty(m, np.uint8)
    E = np.empty(m)
    ins = np.empty(m, np.int64)
    path_i = np.empty(n + m, np.int64)
    path_j = np.empty(n + m, np.int64)
    acc = np.empty((n, C + 2))
    s = (q3, match_only, E, ins, pred_flat, path_i, path_j, acc)
    # the whole grid as the "band" of the lock-step back-trace: cell (i, j) is row i m + j
    lo = np.zeros(n, np.int64)
    hi = np.full(n, m - 1, np.int64)
    off = np.arange(n, dtype=np.int64) * m
    PI = np.empty((L, n + m), np.int64)
    PJ = np.empty((L, n + m), np.int64)
    hL = np.empty(L, np.int64)
    tL = np.empty(L, np.bool_)
    N = stop - start
    ngroups = -(-N // L)
    for grp in range(ngroups):
        # A group of g pixels in lock-step over Lg lanes; the extra lanes are dummies (zero
        # source, no match-only cells) whose results are discarded.
        k = start + grp * N // ngroups
        g = start + (grp + 1) * N // ngroups - k
        Lg = -(-g // LANE_ROUND) * LANE_ROUND
        q3L = q3buf[: m * Lg].reshape((m, Lg))
        barL = barbuf[: m * Lg].reshape((m, Lg))
        EL = Ebuf[: m * Lg].reshape((m, Lg))
        insL = insbuf[: m * Lg].reshape((m, Lg))
        predL = predflat[: n * m * Lg].reshape((n, m, Lg))
        pred2 = predflat[: n * m * Lg].reshape((n * m, Lg))
        for l in range(Lg):
            if l < g:
                _prepare_source(Q[k + l], use_tau, tau, q3, match_only)
                for j in range(m):
                    q3L[j, l] = q3[j]
                match_barrier(match_only, l, barL)
            else:
                for j in range(m):
                    q3L[j, l] = 0.0
                    barL[j, l] = 0.0
        _dtw_lanes(p3, q3L, barL, lam, width, EL, insL, kdel, eleft, ediag, predL)
        # a finite path never leaves the cells the fill wrote (a Sakoe-Chiba band included)
        backtrace_lanes(pred2, g, lo, hi, off, False, PI, PJ, hL, tL)
        for l in range(g):
            if np.isfinite(EL[m - 1, l]):
                path_forwards(PI, PJ, l, hL[l], path_i, path_j)
                kk = k + l
                warp_apply(
                    path_i, path_j, hL[l], X[kk], F[kk], warped[kk], out_flags[kk], pos[kk], acc
                )
                cost[kk] = EL[m - 1, l]
                relaxed[kk] = False
                continue
            _finish_pixel(
                k + l,
                p3,
                Q[k + l],
                tau,
                lam,
                width,
                EL[m - 1, l],
                predL,
                l,
                X,
                F,
                warped,
                out_flags,
                pos,
                cost,
                relaxed,
                s,
            )


@pjit
def align_batch_kernel(
    p3, Q, use_tau, tau, lam, width, X, F, warped, out_flags, pos, cost, relaxed, nchunks
):
    """Parallel over pixels: ``prange`` over ``nchunks`` contiguous shares, scratch per share.

    p3 (n,) float64; Q (P, m) float32/64 matching signals; X (P, m, C) float32/64 calibrated;
    F (P, m) bool; outputs warped (P, n, C) float32, out_flags (P, n) bool, pos (P, n) float32,
    cost (P,) float64, relaxed (P,) bool. Scratch: about (LANES_MAX + 1) * n * m bytes per
    thread with one share per thread (the predecessors of one lane group), never P * n * m.
    The shares are equal in pixels (each then runs in equal groups, ``_align_range``): 289
    pixels on 2 threads are 2 groups of 72-73 each, where whole 64-lane groups gave one thread
    3 groups and the other 2.
    """
    P = Q.shape[0]
    # One predecessor scratch per share (the caller makes one share per thread), allocated and
    # page-faulted once per call rather than once per lane group.
    pred_all = np.empty((nchunks, p3.shape[0] * Q.shape[1] * LANES_MAX), np.uint8)
    for c in prange(nchunks):
        start = c * P // nchunks
        stop = (c + 1) * P // nchunks
        _align_range(
            start,
            stop,
            p3,
            Q,
            use_tau,
            tau,
            lam,
            width,
            X,
            F,
            warped,
            out_flags,
            pos,
            cost,
            relaxed,
            pred_all[c],
        )


@njit
def align_batch_serial(
    p3, Q, use_tau, tau, lam, width, X, F, warped, out_flags, pos, cost, relaxed
):
    """Serial twin of :func:`align_batch_kernel` (for benchmarks and debugging)."""
    predL = np.empty(p3.shape[0] * Q.shape[1] * LANES_MAX, np.uint8)
    _align_range(
        0,
        Q.shape[0],
        p3,
        Q,
        use_tau,
        tau,
        lam,
        width,
        X,
        F,
        warped,
        out_flags,
        pos,
        cost,
        relaxed,
        predL,
    )
