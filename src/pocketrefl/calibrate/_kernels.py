"""Numba kernels of the calibration stage: robust normalization (Eq. 7) and Gaussian repair of
clipped runs (method.md §4.5). Contiguous arrays and scalars only; no validation here.
"""

from __future__ import annotations

import numpy as np

from .._shared.numba import njit, pjit, prange


@njit
def _insert_ascending(buf, m, v):
    """Insert ``v`` into the sorted ``buf[:m]`` (``m < buf.size``); returns ``m + 1``."""
    j = m
    while j > 0 and buf[j - 1] > v:
        buf[j] = buf[j - 1]
        j -= 1
    buf[j] = v
    return m + 1


@njit
def _normalize_row(x, valid, n, out, small, large):
    """Eq. 7 of one row: ``x`` (T,) float32, ``valid`` (T,) bool/uint8 → ``out`` (T,) float32.

    ``small`` / ``large`` are scratch float64 arrays of at least ``n`` values. The ``n`` smallest
    valid values are kept sorted ascending, the ``n`` largest sorted descending (as negatives),
    so the extremes are summed in the order of a full sort (same result, bit for bit)."""
    T = x.shape[0]
    cnt = 0
    ms = 0
    ml = 0
    for t in range(T):
        v = x[t]
        if valid[t] and np.isfinite(v):
            cnt += 1
            f = np.float64(v)
            if ms < n:
                ms = _insert_ascending(small, ms, f)
            elif f < small[n - 1]:
                _insert_ascending(small, n - 1, f)
            if ml < n:
                ml = _insert_ascending(large, ml, -f)
            elif -f < large[n - 1]:
                _insert_ascending(large, n - 1, -f)
    if cnt == 0:
        for t in range(T):
            out[t] = 0.0
        return
    k = min(n, cnt)
    lo = 0.0
    hi = 0.0
    for j in range(k):
        lo += small[j]
        hi += -large[j]
    lo /= k
    hi /= k
    rng = hi - lo
    scale = max(abs(hi), abs(lo))
    if not (rng > 1e-12 and rng > 1e-6 * scale):
        for t in range(T):
            out[t] = 0.0
        return
    inv = 1.0 / rng
    for t in range(T):
        v = x[t]
        out[t] = (v - lo) * inv if np.isfinite(v) else 0.0


@pjit
def normalize_rows(x, valid, n, out):
    """Eq. 7 per row of ``x`` (N, T) float32: (x - mean of n smallest valid) / (mean of n largest
    valid - that); ``valid`` (N, T) uint8; flat or empty rows → 0. Writes ``out`` (N, T) float32."""
    N = x.shape[0]
    for i in prange(N):
        small = np.empty(n, dtype=np.float64)
        large = np.empty(n, dtype=np.float64)
        _normalize_row(x[i], valid[i], n, out[i], small, large)


@njit
def _fit_gaussian(ts, ys, m, tc, sc):
    """Weighted log-quadratic least squares (weights y², Guo 2011) of ys over ts (m points).

    Returns (ok, amplitude, mu, sigma) in the original time units."""
    # Normal equations of ln y = c0 + c1 u + c2 u², u = (t - tc) / sc.
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for k in range(m):
        y = ys[k]
        u = (ts[k] - tc) / sc
        w = y * y
        ly = np.log(y)
        p0 = 1.0
        p1 = u
        p2 = u * u
        a[0, 0] += w * p0 * p0
        a[0, 1] += w * p0 * p1
        a[0, 2] += w * p0 * p2
        a[1, 1] += w * p1 * p1
        a[1, 2] += w * p1 * p2
        a[2, 2] += w * p2 * p2
        b[0] += w * ly * p0
        b[1] += w * ly * p1
        b[2] += w * ly * p2
    a[1, 0] = a[0, 1]
    a[2, 0] = a[0, 2]
    a[2, 1] = a[1, 2]
    det = (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )
    tr = a[0, 0] + a[1, 1] + a[2, 2]
    if not (np.isfinite(det) and abs(det) > 1e-12 * tr * tr * tr):
        return False, 0.0, 0.0, 0.0
    c = np.linalg.solve(a, b)
    c0, c1, c2 = c[0], c[1], c[2]
    if not (np.isfinite(c0) and np.isfinite(c1) and np.isfinite(c2)) or c2 >= 0.0:
        return False, 0.0, 0.0, 0.0
    mu_u = -c1 / (2.0 * c2)
    la = c0 - c1 * c1 / (4.0 * c2)
    if la > 700.0:
        return False, 0.0, 0.0, 0.0
    amp = np.exp(la)
    sigma = sc * np.sqrt(-1.0 / (2.0 * c2))
    mu = tc + sc * mu_u
    if not (np.isfinite(amp) and np.isfinite(mu) and np.isfinite(sigma)):
        return False, 0.0, 0.0, 0.0
    return True, amp, mu, sigma


@pjit
def repair_rows(x, sat, n_side, max_gain, out):
    """Replace each run of ``sat`` (N, T) uint8 in ``x`` (N, T) float32 by a Gaussian fitted to
    up to ``n_side`` unsaturated positive samples on each side (method.md §4.5).

    The repaired value is max(fit, clipped value), capped at ``max_gain`` × the run's largest
    clipped value. A run keeps its clipped values when the fit fails: fewer than 3 usable points
    (or, with both sides present, fewer than 2 on a side), a non-concave log fit, or a peak
    outside the run (or beyond the missing side)."""
    N = x.shape[0]
    for i in prange(N):
        ts = np.empty(2 * n_side, dtype=np.float64)
        ys = np.empty(2 * n_side, dtype=np.float64)
        _repair_row(x[i], sat[i], n_side, max_gain, out[i], ts, ys)


@njit
def _repair_row(x, sat, n_side, max_gain, out, ts, ys):
    """:func:`repair_rows` of one row; ``ts`` / ``ys`` scratch float64 of ``2 * n_side``."""
    T = x.shape[0]
    for t in range(T):
        out[t] = x[t]
    t = 0
    while t < T:
        if not sat[t]:
            t += 1
            continue
        a = t
        while t < T and sat[t]:
            t += 1
        b = t  # run is [a, b)
        top = 0.0
        for j in range(a, b):
            v = x[j]
            if np.isfinite(v) and v > top:
                top = v
        m = 0
        nl = 0
        j = a - 1
        while j >= 0 and nl < n_side and not sat[j]:
            v = x[j]
            if np.isfinite(v) and v > 0.0:
                ts[m] = j
                ys[m] = v
                m += 1
            nl += 1
            j -= 1
        left = m
        nr = 0
        j = b
        while j < T and nr < n_side and not sat[j]:
            v = x[j]
            if np.isfinite(v) and v > 0.0:
                ts[m] = j
                ys[m] = v
                m += 1
            nr += 1
            j += 1
        right = m - left
        if m < 3 or (left > 0 and right > 0 and (left < 2 or right < 2)):
            continue
        if left == 0 and right == 0:
            continue
        tc = 0.5 * (a + b - 1)
        sc = 0.5 * (b - a) + n_side
        ok, amp, mu, sigma = _fit_gaussian(ts, ys, m, tc, sc)
        if not ok:
            continue
        span = max(b - a, 1)
        lo_mu = a - 1 - 0.5 * span
        hi_mu = b + 0.5 * span
        if left == 0:
            lo_mu = -np.inf  # the peak may lie before the sequence start
        if right == 0:
            hi_mu = np.inf
        if not (lo_mu <= mu <= hi_mu):
            continue
        cap = max_gain * top if top > 0.0 else np.inf
        for j in range(a, b):
            f = amp * np.exp(-((j - mu) ** 2) / (2.0 * sigma * sigma))
            if f > cap:
                f = cap
            v = x[j]
            if not np.isfinite(v):
                v = 0.0
            out[j] = f if f > v else v


_ROW_BLOCK = 64
"""Rows per task of :func:`calibrate_rows` (scratch buffers are allocated once per block)."""


@pjit
def calibrate_rows(
    seq,
    off,
    off_scale,
    lam,
    frame_valid,
    saturated,
    fill_t,
    fill_lo,
    fill_hi,
    fill_w,
    fill_zero,
    n,
    n_side,
    max_gain,
    keep_partial,
    scale,
    partial,
    cal,
    valid,
    match,
):
    """The whole per-texel calibration in one pass over each row (method.md §4, Eqs. 5–7).

    Inputs: ``seq`` (P, T, 3) float32 linear samples, ``off`` (P, 3) float32 light-off values,
    ``off_scale`` (T, 3) float32 factors of the light-off values per frame (ones: Eq. 5's plain
    subtraction; ``off * off_scale`` is rounded to float32 first), ``lam`` (T, 3) float32 the
    Lambertian tile's r̃_L, ``frame_valid`` (T,) bool, ``saturated`` (P, T) bool; the
    interpolation of the invalid frames (``fill_t`` (B,) int64 frames, from ``fill_lo`` /
    ``fill_hi`` with float32 weights ``fill_w``; ``fill_zero``: no valid frame at all); ``n``,
    ``n_side``, ``max_gain`` as :func:`normalize_rows` / :func:`repair_rows`;
    ``scale`` (3,) float32 per-channel factors of the stored ``cal`` (ones: none).

    Outputs (written): ``partial`` (P, T, 3) max(seq − off · off_scale, 0) if ``keep_partial``
    (else it is not touched and may be a dummy); ``cal`` (P, T, 3) (partial / lam) * scale
    at valid frames, else 0 * scale (the division and the product rounded to float32 one after
    the other, as ``cal = partial / lam; cal *= scale`` in numpy; the validity and the matching
    signal use the unscaled quotient); ``cal`` may be ``seq`` itself (each sample is read
    before its calibrated value is written); ``valid`` (P, T) bool not saturated, frame valid, finite luminance;
    ``match`` (P, T) float32 the matching signal (luminance, non-finite → 0, invalid frames
    interpolated, clipped runs at valid frames repaired, Eq. 7 over the valid frames).

    Float32 arithmetic throughout, in the order of the numpy definitions
    (:func:`~pocketrefl.calibrate.calibrate.subtract_ambient`, ``divide_lambertian``,
    ``luminance``, ``fill_invalid_frames``, ``matching_signal``), so the results are equal bit
    for bit."""
    P, T = seq.shape[0], seq.shape[1]
    third = np.float32(1.0 / 3.0)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    # The per-sample arithmetic runs over the row's 3 T values as one flat loop, with the
    # per-frame and per-channel factors spread to that length once per call: no branch and
    # no stride-3 pattern is left in it, so LLVM vectorizes it (8 float32 lanes); the row's
    # quotients go to a scratch row first because ``cal`` may be ``seq`` itself (a write
    # over the array being read would send the loop to its scalar version). On a full-frame
    # tile (16,641 rows of 900 frames, 2 threads) the calibration went 0.133-0.144 ->
    # 0.118 s, the same outputs bit for bit.
    T3 = 3 * T
    offs3 = off_scale.reshape(T3)
    lam3 = lam.reshape(T3)
    fv3 = np.empty(T3, dtype=np.bool_)
    k3 = np.empty(T3, dtype=np.float32)
    for t in range(T):
        for c in range(3):
            fv3[3 * t + c] = frame_valid[t]
            k3[3 * t + c] = scale[c]
    n_blocks = (P + _ROW_BLOCK - 1) // _ROW_BLOCK
    for blk in prange(n_blocks):
        lum = np.empty(T, dtype=np.float32)
        rep = np.empty(T, dtype=np.float32)
        rsat = np.empty(T, dtype=np.bool_)
        ts = np.empty(2 * n_side, dtype=np.float64)
        ys = np.empty(2 * n_side, dtype=np.float64)
        small = np.empty(n, dtype=np.float64)
        large = np.empty(n, dtype=np.float64)
        o3 = np.empty(T3, dtype=np.float32)
        q3 = np.empty(T3, dtype=np.float32)
        dscratch = np.empty(T3, dtype=np.float32)
        for p in range(blk * _ROW_BLOCK, min(P, (blk + 1) * _ROW_BLOCK)):
            for t in range(T):
                o3[3 * t] = off[p, 0]
                o3[3 * t + 1] = off[p, 1]
                o3[3 * t + 2] = off[p, 2]
            s3 = seq[p].reshape(T3)
            # the differences go straight to ``partial`` when it is kept, else to scratch
            d3 = partial[p].reshape(T3) if keep_partial else dscratch
            for k in range(T3):
                d = s3[k] - o3[k] * offs3[k]
                # np.maximum(d, 0): d itself when d >= 0 or NaN
                d = d if (d >= zero or d != d) else zero
                d3[k] = d
                q3[k] = d / lam3[k] if fv3[k] else zero
            c3 = cal[p].reshape(T3)
            for k in range(T3):
                c3[k] = q3[k] * k3[k]
            for t in range(T):
                y = (q3[3 * t] + q3[3 * t + 1] + q3[3 * t + 2]) * third
                fin = np.isfinite(y)
                fv = frame_valid[t]
                s = saturated[p, t]
                valid[p, t] = fv and fin and not s
                lum[t] = y if fin else zero
                rsat[t] = s and fv
            if fill_zero:
                for t in range(T):
                    lum[t] = zero
            else:
                for b in range(fill_t.shape[0]):
                    w = fill_w[b]
                    lum[fill_t[b]] = (one - w) * lum[fill_lo[b]] + w * lum[fill_hi[b]]
            _repair_row(lum, rsat, n_side, max_gain, rep, ts, ys)
            for t in range(T):
                if not np.isfinite(rep[t]):
                    rep[t] = zero
            _normalize_row(rep, frame_valid, n, match[p], small, large)
