"""Numba kernels of the local linear reconstruction (method.md §6, Eqs. 12-16 of Ren et al. 2011).

House style: contiguous float/int arrays and scalars only, no validation, no optional arguments.
The public wrappers live in :mod:`pocketrefl.reconstruct.nnls` and
:mod:`pocketrefl.reconstruct.solve`.

Contents
--------
* :func:`nnls_gram_core` -- Lawson-Hanson active-set NNLS in *Gram form*: given
  ``G = A^T A`` (n x n), ``h = A^T y`` and ``yty = y^T y``, minimise ``||y - A u||^2`` over
  ``u >= 0`` without ever touching ``A``. Caller-provided scratch, no allocation.
* :func:`nnls_gram_batch` -- the same over a batch of problems (``prange``).
* :func:`project_pixel` / :func:`project_chunk` -- the pixels' projections ``[a, b]^T r`` on
  the basis (the right-hand sides of Eq. 16), blocked sums in a fixed order.
* :func:`solve_pixels_kernel` -- Eqs. 14-16 per pixel: colour estimate (Eq. 15), then one joint
  NNLS over the three stacked channels (Eq. 16) for every candidate neighbourhood, whose Gram
  matrix and right-hand side are assembled from one precomputed chart Gram matrix and the pixel's
  projections, with exact rank-1 downdates for the dropped (saturated) components.
"""

from __future__ import annotations

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange

# Relative threshold under which a column is taken as linearly dependent on the passive set:
# squared Cholesky pivot <= DEP_TOL * G_jj, i.e. the column's part orthogonal to the passive
# columns is below 1e-6 of its norm.
DEP_TOL = 1e-12
# Relative optimality tolerance on the dual w_j = a_j . (y - A u): stop when, for every zero
# variable, w_j <= W_TOL * ||a_j|| * max(||y||, sum_i ||a_i|| u_i).
W_TOL = 1e-10
# Pixels are processed in blocks of this many per prange iteration; scratch is per block.
BLOCK = 32
# Pruning of the candidate neighbourhoods by a lower bound (``solve_pixels_kernel``): the
# unconstrained least-squares residual bounds the NNLS residual from below. It is used only
# where every squared Cholesky pivot of the Gram matrix is at least PRUNE_PIVOT times its
# diagonal (its rounding error is then below ~1e-8 of y.y), and lowered by PRUNE_MARGIN * y.y.
PRUNE_PIVOT = 1e-6
PRUNE_MARGIN = 1e-6
# Most active-set iterations of the bounded fit of clipped components (``_bounded_fit``).
BOUND_ITERATIONS = 12
# Weight of the squared overshoot of the model above a clipped component's bound, against 1
# for its shortfall below: a weak prior that a highlight is not far above the clip level. It
# makes the minimiser unique (a lobe seen only in clipped frames would otherwise grow without
# limit at no cost) and keeps a chart lobe too peaked for a long clipped run from overshooting
# it many times over. Measured on the main validation case (local+bound, the references
# peaking in clipped frames kept: pipeline._solve_local), mean / worst % observed: 1e-3 5.34 /
# 227.5, 3e-4 4.96 / 209.3, 1e-4 4.77 / 191.9, 3e-5 4.59 / 171.6, 1e-5 4.44 / 147.4, 1e-6 5.41 /
# 177.4. Below 3e-4 the white metals (silver, aluminium: every channel clipped in 30 % of the
# frames) gain and the others that clip lose (copper-polished 5.9 -> 10.1 -> 24.8 %,
# nickel-polished 6.6 -> 8.2 -> 37.9 % at 1e-4, 3e-5 and 1e-5); at 3e-4 no material is worse
# than at 1e-3 (docs/research/clipping/REPORT.md). 1e-6 also let synthetic sharp highlights
# blow up (tests/reconstruct/test_bounds.py).
BOUND_OVERSHOOT = 3e-4
# A flagged sample's channels within this fraction of its brightest are taken as clipped too
# (lower bounds); the dimmer ones as measurements (``clipped_values``).
CLIP_NEAR = 0.75
# Frames per partial sum of the projections (``project_pixel``).
PROJECT_BLOCK = 32


@njit
def _cholesky_solve(G, h, pidx, npass, L, z):
    """Cholesky-solve ``G[P, P] z = h[P]`` for the passive set ``P = pidx[:npass]``.

    Returns the squared pivot of the *last* passive column divided by its diagonal (a measure of
    its independence from the others), or -1.0 if an earlier pivot is not positive.
    """
    last_rel = 1.0
    for a in range(npass):
        ia = pidx[a]
        for b in range(a + 1):
            ib = pidx[b]
            acc = G[ia, ib]
            for c in range(b):
                acc -= L[a, c] * L[b, c]
            if a == b:
                gd = G[ia, ia]
                if acc <= 0.0 or gd <= 0.0:
                    if a == npass - 1:
                        return 0.0
                    return -1.0
                if a == npass - 1:
                    last_rel = acc / gd
                L[a, a] = np.sqrt(acc)
            else:
                L[a, b] = acc / L[b, b]
    # forward substitution L v = h_P, then back substitution L^T z = v (z holds v first)
    for a in range(npass):
        acc = h[pidx[a]]
        for c in range(a):
            acc -= L[a, c] * z[c]
        z[a] = acc / L[a, a]
    for a in range(npass - 1, -1, -1):
        acc = z[a]
        for c in range(a + 1, npass):
            acc -= L[c, a] * z[c]
        z[a] = acc / L[a, a]
    return last_rel


@njit
def ls_lower_bound(G, h, yty, L, v):
    """A lower bound on ``min_{u >= 0} ||y - A u||^2`` from the unconstrained least squares.

    ``yty - h^T G^{-1} h`` (the residual of the unconstrained minimum, which no constrained one
    can beat) through the Cholesky factor ``L`` of ``G`` ((n, n) scratch) and ``v = L^{-1} h``
    ((n,) scratch), less ``PRUNE_MARGIN * yty`` for its rounding; 0.0 (no information) if a
    squared pivot falls below ``PRUNE_PIVOT`` times its diagonal (a nearly dependent column,
    whose rounding error could exceed the margin). Never negative.
    """
    n = G.shape[0]
    for a in range(n):
        for b in range(a + 1):
            acc = G[a, b]
            for c in range(b):
                acc -= L[a, c] * L[b, c]
            if a == b:
                if not acc > PRUNE_PIVOT * G[a, a]:
                    return 0.0
                L[a, a] = np.sqrt(acc)
            else:
                L[a, b] = acc / L[b, b]
    vv = 0.0
    for a in range(n):
        acc = h[a]
        for c in range(a):
            acc -= L[a, c] * v[c]
        v[a] = acc / L[a, a]
        vv += v[a] * v[a]
    return max(yty - vv - PRUNE_MARGIN * yty, 0.0)


@njit
def chart_bound_factors(MF, LC, LCinv, W, Wsq, ok):
    """Per candidate F, the pixel-independent part of :func:`schur_lower_bound`.

    ``MF`` (S, k+1, k+1): the candidates' Gram blocks ``[[a, b^T], [b, C]]`` (column 0 the
    diffuse response). Writes the lower Cholesky factor ``LC`` (S, k, k) of ``C`` (the specular
    members' block), its inverted diagonal ``LCinv`` (S, k), ``W = LC^-1 b`` (S, k), ``Wsq =
    |W|^2`` (S,) and ``ok`` (S,) uint8: 1 where every squared pivot of ``C`` is above
    ``PRUNE_PIVOT`` times its diagonal (else the kernel uses :func:`ls_lower_bound`).
    """
    S = MF.shape[0]
    k = MF.shape[1] - 1
    for f in range(S):
        ok[f] = 1
        for a in range(k):
            for b in range(a + 1):
                acc = MF[f, a + 1, b + 1]
                for c in range(b):
                    acc -= LC[f, a, c] * LC[f, b, c]
                if a == b:
                    if not acc > PRUNE_PIVOT * MF[f, a + 1, a + 1]:
                        ok[f] = 0
                        break
                    LC[f, a, a] = np.sqrt(acc)
                    LCinv[f, a] = 1.0 / LC[f, a, a]
                else:
                    LC[f, a, b] = acc * LCinv[f, b]
            if ok[f] == 0:
                break
        if ok[f] == 0:
            continue
        ww = 0.0
        for a in range(k):
            acc = MF[f, a + 1, 0]
            for c in range(a):
                acc -= LC[f, a, c] * W[f, c]
            W[f, a] = acc * LCinv[f, a]
            ww += W[f, a] * W[f, a]
        Wsq[f] = ww


@njit
def schur_lower_bound(mf, LC, LCinv, W, Wsq, dd, ds, ss, h, yty, v):
    """:func:`ls_lower_bound` of the colour-weighted Gram matrix ``G = [[dd a, ds b^T],
    [ds b, ss C]]`` of an unflagged pixel, from the candidate's factors of ``C``
    (:func:`chart_bound_factors`): eliminating the specular block first,

    ``h^T G^-1 h = |v|^2 / ss + (h_0 - ds w.v / ss)^2 / (dd a - ds^2 |w|^2 / ss)``,

    ``v = LC^-1 h_1``, ``w = LC^-1 b``: one triangular solve of order k per pixel and
    candidate instead of a Cholesky factorisation of order k + 1. The pivots of ``ss C`` are
    those of ``C`` (checked once per candidate); the last one, the Schur complement of the
    diffuse column, is checked here against ``PRUNE_PIVOT`` times its diagonal, as
    :func:`ls_lower_bound` checks its pivots. ``v`` (k,) scratch. Never negative.
    """
    k = LC.shape[0]
    a0 = mf[0, 0]
    sigma = dd * a0 - ds * ds * Wsq / ss
    if not (ss > 0.0 and dd * a0 > 0.0 and sigma > PRUNE_PIVOT * (dd * a0)):
        return 0.0
    vv = 0.0
    wv = 0.0
    for i in range(k):
        acc = h[i + 1]
        for c in range(i):
            acc -= LC[i, c] * v[c]
        v[i] = acc * LCinv[i]
        vv += v[i] * v[i]
        wv += W[i] * v[i]
    r = h[0] - ds * wv / ss
    quad = vv / ss + r * r / sigma
    return max(yty - quad - PRUNE_MARGIN * yty, 0.0)


@njit(inline="always")
def _colour_gram(M, dd, ds, ss, Gf, n):
    """The colour-weighted Gram matrix of Eq. 16 from the lower triangle of the block ``M``."""
    Gf[0, 0] = dd * M[0, 0]
    for i in range(1, n):
        Gf[i, 0] = ds * M[i, 0]
        Gf[0, i] = Gf[i, 0]
        for j in range(1, i + 1):
            Gf[i, j] = ss * M[i, j]
            Gf[j, i] = Gf[i, j]


@njit
def gram_residual(G, h, yty, x, n):
    """yty - 2 h.x + x.G x (clipped at 0): the squared residual of x in Gram form."""
    res = yty
    for i in range(n):
        if x[i] != 0.0:
            gx = 0.0
            for j in range(n):
                gx += G[i, j] * x[j]
            res -= x[i] * (2.0 * h[i] - gx)
    return max(res, 0.0)


@njit
def nnls_gram_core(G, h, yty, x, L, z, w, sd, flags, pidx):
    """Lawson-Hanson NNLS in Gram form (Lawson & Hanson 1974, ch. 23).

    Minimises ``||y - A u||^2`` over ``u >= 0`` given ``G = A^T A`` (n, n), ``h = A^T y`` (n,)
    and ``yty = y^T y``. Used for Eqs. 14 and 16 of Ren et al. 2011.

    Parameters
    ----------
    G : (n, n) float64, symmetric positive semi-definite.
    h : (n,) float64.
    yty : float, ``y . y``.
    x : (n,) float64, out: the solution.
    L : (n, n) float64 scratch (Cholesky factor of the passive block).
    z, w, sd : (n,) float64 scratch.
    flags : (n,) int64 scratch (0 zero set, 1 passive, 2 skipped as dependent this round).
    pidx : (n,) int64 scratch (passive indices, in insertion order).

    Returns
    -------
    float
        The squared residual ``||y - A x||^2 = yty - 2 h.x + x.G x`` (clipped at 0).
    """
    n = G.shape[0]
    for i in range(n):
        x[i] = 0.0
        flags[i] = 0
        w[i] = h[i]
    if n == 0 or yty <= 0.0:
        return max(yty, 0.0)
    ynorm = np.sqrt(yty)
    # column norms ||a_j|| = sqrt(G_jj)
    for j in range(n):
        sd[j] = np.sqrt(max(G[j, j], 0.0))
    npass = 0
    max_iter = 10 * n + 50
    it = 0
    while it < max_iter:
        it += 1
        # scale of the rounding error in w = h - G x
        xs = 0.0
        for i in range(n):
            if x[i] > 0.0:
                xs += sd[i] * x[i]
        scale = W_TOL * max(ynorm, xs)
        # pick the zero-set variable with the largest (significantly) positive dual
        jmax = -1
        wmax = 0.0
        for j in range(n):
            if flags[j] == 0 and sd[j] > 0.0:
                if w[j] > sd[j] * scale and w[j] > wmax:
                    wmax = w[j]
                    jmax = j
        if jmax < 0:
            break
        pidx[npass] = jmax
        npass += 1
        flags[jmax] = 1
        rel = _cholesky_solve(G, h, pidx, npass, L, z)
        if rel <= DEP_TOL or z[npass - 1] <= 0.0:
            # dependent on the passive set (or numerically useless): skip it this round
            npass -= 1
            flags[jmax] = 2
            continue
        # inner loop: step back towards feasibility until the passive solution is positive
        while True:
            feasible = True
            for a in range(npass):
                if z[a] <= 0.0:
                    feasible = False
                    break
            if feasible:
                for a in range(npass):
                    x[pidx[a]] = z[a]
                break
            it += 1
            alpha = 2.0
            amin = -1
            for a in range(npass):
                if z[a] <= 0.0:
                    xi = x[pidx[a]]
                    t = xi / (xi - z[a])
                    if t < alpha:
                        alpha = t
                        amin = a
            for a in range(npass):
                i = pidx[a]
                x[i] += alpha * (z[a] - x[i])
            x[pidx[amin]] = 0.0
            # drop every passive variable that reached the bound
            m = 0
            for a in range(npass):
                i = pidx[a]
                if x[i] > 0.0:
                    pidx[m] = i
                    m += 1
                else:
                    x[i] = 0.0
                    flags[i] = 0
            npass = m
            if npass == 0:
                break
            _cholesky_solve(G, h, pidx, npass, L, z)
            if it >= max_iter:
                break
        # x changed: skipped columns may be useful again; refresh the dual
        for j in range(n):
            if flags[j] == 2:
                flags[j] = 0
        for j in range(n):
            acc = h[j]
            for i in range(n):
                if x[i] != 0.0:
                    acc -= G[j, i] * x[i]
            w[j] = acc
    return gram_residual(G, h, yty, x, n)


@pjit
def nnls_gram_batch(G, h, yty, x, res):
    """NNLS in Gram form over a batch: ``G`` (N, n, n), ``h`` (N, n), ``yty`` (N,).

    Writes the solutions into ``x`` (N, n) and the squared residuals into ``res`` (N,).
    """
    N = G.shape[0]
    n = G.shape[1]
    nblk = (N + BLOCK - 1) // BLOCK
    for blk in prange(nblk):
        L = np.empty((n, n))
        z = np.empty(n)
        w = np.empty(n)
        sd = np.empty(n)
        flags = np.empty(n, dtype=np.int64)
        pidx = np.empty(n, dtype=np.int64)
        for p in range(blk * BLOCK, min(N, (blk + 1) * BLOCK)):
            res[p] = nnls_gram_core(G[p], h[p], yty[p], x[p], L, z, w, sd, flags, pidx)


@njit
def _select_extremes(lum, sat, n_sel, lo_idx, lo_val, hi_idx, hi_val):
    """Indices of the ``n_sel`` smallest and largest ``lum[t]`` over ``sat[t] == 0``.

    Ties go to the earlier ``t`` (as a stable sort would). Returns how many were selected
    (``min(n_sel, number of valid t)``). ``lo_idx``/``hi_idx`` are kept sorted by value.
    """
    T = lum.shape[0]
    nlo = 0
    nhi = 0
    for t in range(T):
        if sat[t] != 0:
            continue
        v = lum[t]
        # smallest: sorted ascending, insert if strictly below the current largest kept
        if nlo < n_sel or v < lo_val[nlo - 1]:
            pos = nlo if nlo < n_sel else n_sel - 1
            while pos > 0 and lo_val[pos - 1] > v:
                lo_val[pos] = lo_val[pos - 1]
                lo_idx[pos] = lo_idx[pos - 1]
                pos -= 1
            lo_val[pos] = v
            lo_idx[pos] = t
            if nlo < n_sel:
                nlo += 1
        # largest: sorted descending, insert if strictly above the current smallest kept
        if nhi < n_sel or v > hi_val[nhi - 1]:
            pos = nhi if nhi < n_sel else n_sel - 1
            while pos > 0 and hi_val[pos - 1] < v:
                hi_val[pos] = hi_val[pos - 1]
                hi_idx[pos] = hi_idx[pos - 1]
                pos -= 1
            hi_val[pos] = v
            hi_idx[pos] = t
            if nhi < n_sel:
                nhi += 1
    return nlo


@njit
def pixel_colours(r, sat, n_colour, lum, lo_idx, lo_val, hi_idx, hi_val, dcol, scol):
    """Diffuse and specular colours of one pixel (Eq. 15 of Ren et al. 2011; method.md §6).

    ``r`` (T, 3) calibrated aligned samples, ``sat`` (T,) uint8 (1 = saturated/invalid).
    ``lum`` (T,), ``lo_*``/``hi_*`` (n_colour,) scratch. Writes unit RGB vectors into ``dcol``
    (d0) and ``scol`` (s0); returns the number of valid samples.

    * luminance = mean of the three channels;
    * m_lo / m_hi = per-channel mean over the ``n_colour`` least / most luminous valid samples;
    * d0 = max(m_lo, 0) / ||.||, grey (1, 1, 1)/sqrt(3) if zero;
    * s0 = max(m_hi - m_lo, 0) / ||.||, d0 if zero.
    """
    T = r.shape[0]
    nvalid = 0
    for t in range(T):
        lum[t] = (r[t, 0] + r[t, 1] + r[t, 2]) / 3.0
        if sat[t] == 0:
            nvalid += 1
    grey = 1.0 / np.sqrt(3.0)
    if nvalid == 0:
        for c in range(3):
            dcol[c] = grey
            scol[c] = grey
        return 0
    nsel = _select_extremes(lum, sat, n_colour, lo_idx, lo_val, hi_idx, hi_val)
    # the sums of m_lo / m_hi build up in dcol / scol (no allocation: the GPU runs this too)
    for c in range(3):
        dcol[c] = 0.0
        scol[c] = 0.0
    for a in range(nsel):
        for c in range(3):
            dcol[c] += r[lo_idx[a], c]
            scol[c] += r[hi_idx[a], c]
    nd = 0.0
    ns = 0.0
    for c in range(3):
        mlo = dcol[c] / nsel
        mhi = scol[c] / nsel
        dcol[c] = max(mlo, 0.0)
        scol[c] = max(mhi - mlo, 0.0)
        nd += dcol[c] * dcol[c]
        ns += scol[c] * scol[c]
    if nd > 0.0:
        nd = np.sqrt(nd)
        for c in range(3):
            dcol[c] /= nd
    else:
        for c in range(3):
            dcol[c] = grey
    if ns > 0.0:
        ns = np.sqrt(ns)
        for c in range(3):
            scol[c] /= ns
    else:
        for c in range(3):
            scol[c] = dcol[c]
    return nvalid


@njit
def project_pixel(XT, r, q):
    """One pixel's projections on the basis: ``q[j, c] = sum_t XT[t, j] r[t, c]``.

    ``XT`` (T, J1) float64 the basis [a, b_1..b_J] transposed, ``r`` (T, 3) float64 the pixel's
    samples, ``q`` (J1, 3) float64 out. Each sum is blocked: the frames in runs of
    PROJECT_BLOCK, each run summed in order, the runs' sums added in order (rounding error
    ~(PROJECT_BLOCK + T / PROJECT_BLOCK) eps instead of T eps for one running sum, which left
    the Gram-form residual of noise-free pixels above its 1e-7 ||r|| floor). The loop over j is
    the vectorized one. The result does not depend on a BLAS library's blocking and is the
    same for a shared basis (:func:`project_chunk`) and a pixel's own (``solve_pixels_local``).
    On 2,048 pixels x 900 frames x 24 columns it measured 3-5x faster than numpy's stacked
    ``matmul`` (one small GEMM per pixel): 9-14 against 37-60 ms, 2 threads (AVX2 VM).
    """
    T = XT.shape[0]
    J1 = XT.shape[1]
    acc = np.zeros((3, J1))
    blk = np.empty((3, J1))
    b0 = blk[0]
    b1 = blk[1]
    b2 = blk[2]
    for t0 in range(0, T, PROJECT_BLOCK):
        blk[:] = 0.0
        for t in range(t0, min(T, t0 + PROJECT_BLOCK)):
            r0 = r[t, 0]
            r1 = r[t, 1]
            r2 = r[t, 2]
            xt = XT[t]
            for j in range(J1):
                v = xt[j]
                b0[j] += v * r0
                b1[j] += v * r1
                b2[j] += v * r2
        for c in range(3):
            for j in range(J1):
                acc[c, j] += blk[c, j]
    for j in range(J1):
        for c in range(3):
            q[j, c] = acc[c, j]


@pjit
def project_chunk(XT, Rc, Q):
    """:func:`project_pixel` for every pixel of ``Rc`` (P, T, 3) against one basis; Q (P, J1, 3)."""
    for p in prange(Rc.shape[0]):
        project_pixel(XT, Rc[p], Q[p])


@pjit
def prepare_chunk(Rin, sat, Rc, nclip):
    """Copy pixel samples to float64, zeroing saturated components; count non-finite valid ones.

    ``Rin`` (P, T, 3) float32/float64, ``sat`` (P, T) uint8, ``Rc`` (P, T, 3) float64 out,
    ``nclip`` (P,) int64 out: the flagged frames clipped in every channel (:func:`_white`).
    Returns the number of non-finite values outside ``sat`` (0 if the input is clean).
    """
    P = Rin.shape[0]
    T = Rin.shape[1]
    bad = 0
    for p in prange(P):
        nb = 0
        nw = 0
        for t in range(T):
            if sat[p, t] != 0:
                nw += _white(Rin, p, t)
                for c in range(3):
                    Rc[p, t, c] = 0.0
            else:
                for c in range(3):
                    v = np.float64(Rin[p, t, c])
                    if not np.isfinite(v):
                        nb += 1
                        v = 0.0
                    Rc[p, t, c] = v
        nclip[p] = nw
        bad += nb
    return bad


@njit
def _white(Rin, p, t):
    """1 if the (flagged) sample is clipped in every channel, else 0: its three channels are
    finite, the brightest > 0 and the other two within CLIP_NEAR of it (the rule of
    :func:`clipped_values`). No channel measures the sample there (a white highlight), so only
    a lower bound on it is known."""
    x0 = np.float64(Rin[p, t, 0])
    x1 = np.float64(Rin[p, t, 1])
    x2 = np.float64(Rin[p, t, 2])
    if not (np.isfinite(x0) and np.isfinite(x1) and np.isfinite(x2)):
        return 0
    top = max(x0, x1, x2)
    return 1 if top > 0.0 and min(x0, x1, x2) >= CLIP_NEAR * top else 0


@pjit
def clipped_values(Rin, sat, out, kind):
    """What the flagged components say, for ``clipped="bound"``: ``out`` / ``kind`` (P, T, 3).

    A flagged (p, t) is clipped in its brightest channel, and in every channel within
    CLIP_NEAR of it (calibrated by the grey diffuse standard, the channels' clip levels are
    close: 0.84-1 of the brightest on the validation's clipped white metals): those are lower
    bounds (``kind`` 1; a clipped reading is at most the true one, and so is a bilinear tap or
    a warped average, Eq. 10, that mixes in clipped samples). The dimmer channels were not
    clipped: they are measurements (``kind`` 2; as one-sided bounds their noise would bias the
    fit up). ``out`` holds the recorded value; ``kind`` 0 (nothing) where the sample is not
    flagged, not finite, or its brightest channel is not > 0 (an invalid frame).
    """
    P = Rin.shape[0]
    T = Rin.shape[1]
    for p in prange(P):
        for t in range(T):
            top = -np.inf
            for c in range(3):
                out[p, t, c] = 0.0
                kind[p, t, c] = 0
                x = np.float64(Rin[p, t, c])
                if x > top:  # NaN never
                    top = x
            if sat[p, t] == 0 or not (np.isfinite(top) and top > 0.0):
                continue
            for c in range(3):
                x = np.float64(Rin[p, t, c])
                if np.isfinite(x):
                    out[p, t, c] = x
                    kind[p, t, c] = 1 if x >= CLIP_NEAR * top else 2


@njit
def _hinge(XT, rows, u, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, n):
    """Terms of the objective at the pixel's flagged components, for the model of u.

    Model of component (t, c): ``dcol[c] u_0 a_t + scol[c] sum_i u_i b_(rows[i], t)``.
    Sets ``act[a * 3 + c]``: 0 nothing (``Yk`` 0, or t in S_F: ``f_mask``); for a bound
    (``Yk`` 1) 1 where the model is below it (term ``(y - m)^2``), 2 at or above it (term
    ``BOUND_OVERSHOOT (m - y)^2``); 3 for a measurement (``Yk`` 2, term ``(y - m)^2``).
    Returns the sum of the terms and whether ``act`` changed.
    """
    total = 0.0
    changed = False
    for a in range(nsat):
        t = satlist[a]
        skip = f_mask[t] != 0
        xt = XT[t]
        A = u[0] * xt[0]
        S = 0.0
        for i in range(1, n):
            S += u[i] * xt[rows[i]]
        for c in range(3):
            y = Yc[t, c]
            code = 0
            if not skip and Yk[t, c] != 0:
                d = y - (dcol[c] * A + scol[c] * S)
                if Yk[t, c] == 2:
                    total += d * d
                    code = 3
                elif d > 0.0:
                    total += d * d
                    code = 1
                else:
                    total += BOUND_OVERSHOOT * d * d
                    code = 2
            if act[a * 3 + c] != code:
                changed = True
                act[a * 3 + c] = code
    return total, changed


@njit
def _code_weight(code):
    """Weight of a flagged component's row in the system for its :func:`_hinge` code."""
    if code == 0:
        return 0.0
    return BOUND_OVERSHOOT if code == 2 else 1.0


@njit
def _bounded_update(G, h, XT, rows, dcol, scol, Yc, satlist, nsat, old, act, n):
    """Add to G, h the rows of the flagged components whose weight changed from code ``old``
    to code ``act`` (:func:`_hinge`: 1 below a bound or a measurement, BOUND_OVERSHOOT above a
    bound; a bound is an observation at its value); returns the change of their weighted
    y.y. From ``old`` all 0 it adds every row; later only the few whose side changed."""
    dyy = 0.0
    for a in range(nsat):
        al = 0.0
        be = 0.0
        ga = 0.0
        hd = 0.0
        hs = 0.0
        moved = False
        for c in range(3):
            o = old[a * 3 + c]
            code = act[a * 3 + c]
            if o == code:
                continue
            wt = _code_weight(code) - _code_weight(o)
            if wt == 0.0:
                continue
            moved = True
            y = Yc[satlist[a], c]
            al += wt * dcol[c] * dcol[c]
            be += wt * dcol[c] * scol[c]
            ga += wt * scol[c] * scol[c]
            hd += wt * dcol[c] * y
            hs += wt * scol[c] * y
            dyy += wt * y * y
        if not moved:
            continue
        xt = XT[satlist[a]]
        x0 = xt[0]
        G[0, 0] += al * x0 * x0
        h[0] += hd * x0
        for i in range(1, n):
            xi = xt[rows[i]]
            G[i, 0] += be * xi * x0
            G[0, i] = G[i, 0]
            h[i] += hs * xi
            for j in range(1, i + 1):
                G[i, j] += ga * xi * xt[rows[j]]
                G[j, i] = G[i, j]
    return dyy


@njit
def _bounded_fit(
    G0, h0, yty0, res0, XT, rows, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, prev, n,
    x, xb, G, h, L, z, w, sd, flags, pidx,
):  # fmt: skip
    """Minimise the bounded objective of one candidate (``solve_pixels_kernel``, Notes).

    ``x`` holds the unbounded NNLS solution on entry (objective ``res0`` over the valid set)
    and the best solution found on exit; returns its objective (valid residual + the bound
    terms of :func:`_hinge`). A pixel whose flagged components carry no bound keeps ``x``.
    """
    for a in range(3 * nsat):
        act[a] = 0
        prev[a] = 0
    short, changed = _hinge(XT, rows, x, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, n)
    if not changed:
        return res0  # no component carries a bound
    best = res0 + short
    for i in range(n):
        h[i] = h0[i]
        for j in range(n):
            G[i, j] = G0[i, j]
    yy = 0.0
    for _ in range(BOUND_ITERATIONS):
        # the system of the current sides: the previous one plus the rows that moved
        yy += _bounded_update(G, h, XT, rows, dcol, scol, Yc, satlist, nsat, prev, act, n)
        for a in range(3 * nsat):
            prev[a] = act[a]
        nnls_gram_core(G, h, yty0 + yy, xb, L, z, w, sd, flags, pidx)
        short, changed = _hinge(XT, rows, xb, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, n)
        obj = gram_residual(G0, h0, yty0, xb, n) + short
        if obj < best:
            best = obj
            for i in range(n):
                x[i] = xb[i]
        if not changed:
            break
    return best


@njit
def _add_outer(M, xt, rows, n):
    """``M[i, j] += x_i x_j`` over the lower triangle, ``x_i = xt[rows[i]]`` (one frame's term
    of a candidate's Gram block)."""
    for i in range(n):
        xi = xt[rows[i]]
        for j in range(i + 1):
            M[i, j] += xi * xt[rows[j]]


@njit
def solve_pixel(
    p, XT, members, MF, LC, LCinv, W, Wsq, fast, smask, sptr, sidx, gptr, gidx, fgptr, fgidx, R,
    Rsat, Q, n_colour, prune, Yc, Yk, bounded, out_u, out_nb, out_dcol, out_scol, out_res,
    out_yty, out_nvalid, lum, lo_idx, hi_idx, lo_val, hi_val, satlist, Delta, Mloc, qloc, Pgrp,
    ygrp, Gs, hs, ytys, nvs, bound, order, x, L, z, w, sd, flags, pidx, rows, dcol, scol, act,
    prev, Gb, hb, xb, built, vsc,
):  # fmt: skip
    """Eqs. 14-16 for pixel ``p``: the body of :func:`solve_pixels_kernel` (see it for the
    arguments), with its per-thread scratch (``lum`` ... ``vsc``) passed in: the CPU kernel
    calls it per pixel of a block, the GPU kernel (:mod:`pocketrefl.reconstruct._cuda`) per
    thread, on the same source."""
    T = R.shape[1]
    J1 = XT.shape[1]
    S = members.shape[0]
    k = members.shape[1]
    n = k + 1
    ngrp = gptr.shape[0] - 1
    r = R[p]
    sat = Rsat[p]
    nv_pix = pixel_colours(r, sat, n_colour, lum, lo_idx, lo_val, hi_idx, hi_val, dcol, scol)
    for c in range(3):
        out_dcol[p, c] = dcol[c]
        out_scol[p, c] = scol[c]
    dd = dcol[0] * dcol[0] + dcol[1] * dcol[1] + dcol[2] * dcol[2]
    ds = dcol[0] * scol[0] + dcol[1] * scol[1] + dcol[2] * scol[2]
    ss = scol[0] * scol[0] + scol[1] * scol[1] + scol[2] * scol[2]
    nsat = 0
    yty_pix = 0.0
    for t in range(T):
        if sat[t] != 0:
            satlist[nsat] = t
            nsat += 1
        else:
            yty_pix += r[t, 0] * r[t, 0] + r[t, 1] * r[t, 1] + r[t, 2] * r[t, 2]
    for i in range(n):
        out_u[p, i] = 0.0
    out_res[p] = 0.0
    out_yty[p] = 0.0
    out_nvalid[p] = 0
    out_nb[p] = -1
    if nv_pix == 0:
        return
    recompute = 2 * nsat > T
    if not recompute and nsat > 0:
        # the pixel's own downdate, lower triangle, all J+1 columns
        for i in range(J1):
            for j in range(i + 1):
                Delta[i, j] = 0.0
        for a in range(nsat):
            xt = XT[satlist[a]]
            for i in range(J1):
                xi = xt[i]
                if xi != 0.0:
                    for j in range(i + 1):
                        Delta[i, j] += xi * xt[j]
    # the pixel's projections and squared norms over each frame group (valid t only)
    for g in range(ngrp):
        pg = Pgrp[g]
        for j in range(J1):
            for c in range(3):
                pg[j, c] = 0.0
        yg = 0.0
        for a in range(gptr[g], gptr[g + 1]):
            t = gidx[a]
            if sat[t] != 0:
                continue
            r0 = r[t, 0]
            r1 = r[t, 1]
            r2 = r[t, 2]
            yg += r0 * r0 + r1 * r1 + r2 * r2
            xt = XT[t]
            for j in range(J1):
                xj = xt[j]
                pg[j, 0] += xj * r0
                pg[j, 1] += xj * r1
                pg[j, 2] += xj * r2
        ygrp[g] = yg
    # A: every candidate's Gram system and a lower bound on its score
    for f in range(S):
        rows[0] = 0
        for i in range(k):
            rows[i + 1] = members[f, i] + 1
        s0 = sptr[f]
        s1 = sptr[f + 1]
        n_both = 0  # saturated in the pixel and in S_F
        if nsat > 0:
            for a in range(s0, s1):
                if sat[sidx[a]] != 0:
                    n_both += 1
        nv = T - (s1 - s0) - (nsat - n_both)
        nvs[f] = nv
        if nv <= 0:
            bound[f] = np.inf
            continue
        # the candidate's Gram block over the valid set: MF[f] itself when nothing is
        # dropped (the downdate would subtract +0.0 from every entry), else Mloc
        if nsat == 0:
            pass
        elif not recompute:
            mf = MF[f]
            for i in range(n):
                ri = rows[i]
                for j in range(i + 1):
                    rj = rows[j]
                    if ri >= rj:
                        Mloc[i, j] = mf[i, j] - Delta[ri, rj]
                    else:
                        Mloc[i, j] = mf[i, j] - Delta[rj, ri]
            if n_both > 0:
                for a in range(s0, s1):
                    t = sidx[a]
                    if sat[t] == 0:
                        continue
                    _add_outer(Mloc, XT[t], rows, n)
        else:
            # many dropped: recompute over the valid components
            for i in range(n):
                for j in range(i + 1):
                    Mloc[i, j] = 0.0
            for t in range(T):
                if sat[t] != 0 or smask[f, t] != 0:
                    continue
                _add_outer(Mloc, XT[t], rows, n)
        # right-hand side: projections over the pixel's valid t, minus t in S_F (the
        # union of the frame groups that saturate a member of F)
        yty = yty_pix
        for i in range(n):
            for c in range(3):
                qloc[i, c] = Q[p, rows[i], c]
        for a in range(fgptr[f], fgptr[f + 1]):
            g = fgidx[a]
            yty -= ygrp[g]
            pg = Pgrp[g]
            for i in range(n):
                ri = rows[i]
                qloc[i, 0] -= pg[ri, 0]
                qloc[i, 1] -= pg[ri, 1]
                qloc[i, 2] -= pg[ri, 2]
        if yty < 0.0:
            yty = 0.0
        Gf = Gs[f]
        hf = hs[f]
        # colour-weighted Gram matrix (phase B forms a quick candidate's) and
        # right-hand side of Eq. 16
        hf[0] = dcol[0] * qloc[0, 0] + dcol[1] * qloc[0, 1] + dcol[2] * qloc[0, 2]
        for i in range(1, n):
            hf[i] = scol[0] * qloc[i, 0] + scol[1] * qloc[i, 1] + scol[2] * qloc[i, 2]
        ytys[f] = yty
        if nsat == 0 and fast[f] != 0:  # quick bound; phase B forms the system
            built[f] = 0
            lb = 0.0
            if prune:
                lb = schur_lower_bound(
                    MF[f], LC[f], LCinv[f], W[f], Wsq[f], dd, ds, ss, hf, yty, vsc
                )
            bound[f] = lb / nv
        else:
            built[f] = 1
            _colour_gram(MF[f] if nsat == 0 else Mloc, dd, ds, ss, Gf, n)
            bound[f] = ls_lower_bound(Gf, hf, yty, L, z) / nv if prune else 0.0
    # B: NNLS in increasing order of the bounds, until a bound exceeds the best score
    # (no later candidate can then win or tie); the winner is the sequential one: the
    # least score, ties to the earlier neighbourhood.
    for f in range(S):
        a = f
        while a > 0 and bound[order[a - 1]] > bound[f]:
            order[a] = order[a - 1]
            a -= 1
        order[a] = f
    best_score = np.inf
    best_f = S
    for a in range(S):
        f = order[a]
        if bound[f] > best_score:
            break
        nv = nvs[f]
        if nv <= 0:
            continue
        if built[f] == 0:  # a quick candidate: its block is MF[f] (phase A)
            _colour_gram(MF[f], dd, ds, ss, Gs[f], n)
            built[f] = 1
        res = nnls_gram_core(Gs[f], hs[f], ytys[f], x, L, z, w, sd, flags, pidx)
        if bounded and nsat > 0:
            rows[0] = 0  # this candidate's columns (phase A left the last one's)
            for i in range(k):
                rows[i + 1] = members[f, i] + 1
            res = _bounded_fit(
                Gs[f], hs[f], ytys[f], res, XT, rows, dcol, scol, Yc[p], Yk[p], smask[f],
                satlist, nsat, act, prev, n, x, xb, Gb, hb, L, z, w, sd, flags, pidx,
            )  # fmt: skip
        score = res / nv
        if score < best_score or (score == best_score and f < best_f):
            best_score = score
            best_f = f
            out_nb[p] = f
            for i in range(n):
                out_u[p, i] = x[i]
            out_res[p] = res
            out_yty[p] = ytys[f]
            out_nvalid[p] = nv


@pjit
def solve_pixels_kernel(
    XT,
    members,
    MF,
    LC,
    LCinv,
    W,
    Wsq,
    fast,
    smask,
    sptr,
    sidx,
    gptr,
    gidx,
    fgptr,
    fgidx,
    R,
    Rsat,
    Q,
    n_colour,
    prune,
    Yc,
    Yk,
    bounded,
    out_u,
    out_nb,
    out_dcol,
    out_scol,
    out_res,
    out_yty,
    out_nvalid,
):
    """Eqs. 14-16 for a chunk of pixels (method.md §6).

    Parameters
    ----------
    XT : (T, J+1) float64, columns ``[a, b_1..b_J]`` with chart-saturated entries set to 0.
    members : (S, k) int64, neighbourhood members (0-based references; column ``j+1`` of ``XT``).
    MF : (S, k+1, k+1) float64, ``X_F X_F^T`` over the components valid for neighbourhood F
        (``X_F`` = columns ``[0, members+1]`` of ``XT``): the chart Gram matrix restricted to F.
    LC, LCinv, W, Wsq, fast : :func:`chart_bound_factors` of ``MF`` (``fast`` its ``ok``):
        candidate F's bound for a pixel with no flagged sample comes from
        :func:`schur_lower_bound` where ``fast[f]`` is 1, and its Gram system is then formed
        only if its NNLS runs (zeros: :func:`ls_lower_bound` and every system formed).
    smask : (S, T) uint8, 1 where some member of F is saturated (the set S_F).
    sptr, sidx : CSR lists of S_F (``sidx[sptr[f]:sptr[f+1]]``).
    gptr, gidx : CSR lists of the frame groups: the frames where some reference is saturated,
        grouped by which references are (group g is ``gidx[gptr[g]:gptr[g+1]]``).
    fgptr, fgidx : CSR lists of the groups that make up S_F (those saturating a member of F).
    R : (P, T, 3) float64, pixel samples with the pixel's saturated components set to 0.
    Rsat : (P, T) uint8, 1 = saturated/invalid component of the pixel.
    Q : (P, J+1, 3) float64, ``X R_p`` per channel (projections over the pixel's valid t).
    n_colour : int, samples averaged for the colour estimate (Eq. 15).
    prune : bool, skip the NNLS of candidates whose lower bound (:func:`ls_lower_bound`) shows
        they cannot win (the result is the same; False solves every candidate).
    Yc, Yk : (P, T, 3) float64 / uint8, the recorded values at the pixel's flagged components
        and what they are (:func:`clipped_values`: 1 lower bound, 2 measurement, 0 nothing);
        only read if ``bounded``.
    bounded : bool, fit the flagged components as lower bounds (squared shortfall added to the
        objective; see Notes) instead of dropping them.
    out_u : (P, k+1) float64, out: ``[u_0, u_1..u_k]`` of the best neighbourhood.
    out_nb : (P,) int64, out: best neighbourhood (-1 if the pixel has no valid component).
    out_dcol, out_scol : (P, 3) float64, out: unit colours d0, s0.
    out_res : (P,) float64, out: squared residual of Eq. 16 over the valid components.
    out_yty : (P,) float64, out: squared norm of the stacked r over the valid components.
    out_nvalid : (P,) int64, out: number of valid components t (per channel).

    Notes
    -----
    Valid set of (pixel, F): ``V = {t : not Rsat[t] and t not in S_F}``. The Gram block is
    ``sum_{t in V} x_F x_F^T = MF[f] - sum_{t in Rsat, t not in S_F} x_F x_F^T``; the pixel's
    whole downdate ``Delta = sum_{t in Rsat} x x^T`` ((J+1)^2) is formed once and corrected
    by the few ``t in Rsat and S_F``. Where the pixel drops more than half the components, each
    block is recomputed over V instead. The projections are corrected by subtracting the
    ``t in S_F, not Rsat``: S_F is the union of the frame groups that saturate a member of F,
    so the pixel's projections over each group are formed once and each candidate subtracts
    its groups' (a candidate's own loop over S_F was a third of the kernel's time).

    Pruning: every candidate's Gram system is formed first, with a lower bound on its score
    (its unconstrained least-squares residual per valid component, which no NNLS solution can
    beat; :func:`ls_lower_bound`). The NNLS then runs in increasing order of the bounds and
    stops at the first bound above the best score so far: the candidates left can neither win
    nor tie. The winner is the one the sequential loop over all candidates keeps (least score,
    ties to the earlier candidate), so the outputs are the same bit for bit; on the full-frame
    capture about 5 of the 21 candidates are solved per pixel. For a pixel with no flagged
    sample (the Gram block is then ``MF[f]`` itself) the bound comes from the candidate's
    precomputed factors of its specular block (:func:`schur_lower_bound`), and only the
    candidates that reach phase B get their Gram system formed: on a full-frame tile (one
    thread) 47.3-48.4 -> 39.3-40.3 µs per pixel for the whole ``solve_pixels``, the same results.

    Bounds (``bounded``): a clipped sample says the true value is at least the recorded one.
    Each candidate's objective becomes ``||r_V - X_V u||^2 + sum_(t, c) rho(y_tc - m_tc)``
    over the valid set V and the pixel's flagged components that carry something (frames in
    S_F excepted), m the model, ``rho(d) = d^2`` for a measurement and, for a bound, for
    d > 0 (below it), ``BOUND_OVERSHOOT d^2`` else; convex, minimised over u >= 0 by an
    active-set (semismooth Newton) iteration: every bound joins the system as an observation
    at the bound, weighted by the side its model is on, the NNLS is solved again, until the
    sides repeat (at most BOUND_ITERATIONS; the best objective seen is kept). The score is the
    objective over nv.
    The unconstrained lower bound of the valid part still bounds it from below, so pruning
    stays exact.
    """
    P = R.shape[0]
    T = R.shape[1]
    J1 = XT.shape[1]
    S = members.shape[0]
    n = members.shape[1] + 1
    ngrp = gptr.shape[0] - 1
    nblk = (P + BLOCK - 1) // BLOCK
    for blk in prange(nblk):
        # per-block (per-thread) scratch
        lum = np.empty(T)
        lo_idx = np.empty(n_colour, dtype=np.int64)
        hi_idx = np.empty(n_colour, dtype=np.int64)
        lo_val = np.empty(n_colour)
        hi_val = np.empty(n_colour)
        satlist = np.empty(T, dtype=np.int64)
        Delta = np.empty((J1, J1))
        Mloc = np.empty((n, n))
        qloc = np.empty((n, 3))
        Pgrp = np.empty((ngrp, J1, 3))
        ygrp = np.empty(ngrp)
        Gs = np.empty((S, n, n))
        hs = np.empty((S, n))
        ytys = np.empty(S)
        nvs = np.empty(S, dtype=np.int64)
        bound = np.empty(S)
        order = np.empty(S, dtype=np.int64)
        x = np.empty(n)
        L = np.empty((n, n))
        z = np.empty(n)
        w = np.empty(n)
        sd = np.empty(n)
        flags = np.empty(n, dtype=np.int64)
        pidx = np.empty(n, dtype=np.int64)
        rows = np.empty(n, dtype=np.int64)
        dcol = np.empty(3)
        scol = np.empty(3)
        act = np.zeros(3 * T, dtype=np.uint8)
        prev = np.zeros(3 * T, dtype=np.uint8)
        Gb = np.empty((n, n))
        hb = np.empty(n)
        xb = np.empty(n)
        built = np.empty(S, dtype=np.uint8)
        vsc = np.empty(n)
        for p in range(blk * BLOCK, min(P, (blk + 1) * BLOCK)):
            solve_pixel(
                p, XT, members, MF, LC, LCinv, W, Wsq, fast, smask, sptr, sidx, gptr, gidx, fgptr,
                fgidx, R, Rsat, Q, n_colour, prune, Yc, Yk, bounded, out_u, out_nb, out_dcol,
                out_scol, out_res, out_yty, out_nvalid, lum, lo_idx, hi_idx, lo_val, hi_val,
                satlist, Delta, Mloc, qloc, Pgrp, ygrp, Gs, hs, ytys, nvs, bound, order, x, L, z,
                w, sd, flags, pidx, rows, dcol, scol, act, prev, Gb, hb, xb, built, vsc,
            )  # fmt: skip


@pjit
def lerp_columns(src, lo, w, out):
    """Linear interpolation along the second axis: ``out[r, c] = (1 - w[c]) src[r, lo[c]] +
    w[c] src[r, lo[c] + 1]`` (the locality-aware references between their rendered columns).

    ``src`` (R, N, K) float64, ``lo`` (C,) int64 in ``[0, N - 2]``, ``w`` (C,) float64, ``out``
    (R, C, K) float64 (written). Each value is the two-term expression above in float64, as
    the numpy expression ``(1 - w) * s0 + w * s1``.
    """
    R = src.shape[0]
    C = lo.shape[0]
    K = src.shape[2]
    for rc in prange(R * C):
        r = rc // C
        c = rc % C
        i = lo[c]
        wc = w[c]
        w0 = 1.0 - wc
        s0 = src[r, i]
        s1 = src[r, i + 1]
        o = out[r, c]
        for k in range(K):
            o[k] = w0 * s0[k] + wc * s1[k]
