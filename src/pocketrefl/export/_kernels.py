"""Numba kernels of the glTF 2.0 metallic-roughness BRDF and of its per-texel fit.

The BRDF (glTF 2.0 Appendix B with KHR_materials_specular and KHR_materials_ior), per channel c,
with h the half vector, S = (1 − |o·h|)⁵, α = roughness², D the GGX / Trowbridge–Reitz
distribution and V the height-correlated Smith visibility::

    F_c   = f0_c + (1 − f0_c) S,             f0_c = min(1, ((ior − 1)/(ior + 1))² specularColor_c)
    diel_c  = (1 − specular · max_c F_c) base_c / π + specular · F_c · D V
    metal_c = (base_c + (1 − base_c) S) D V
    ρ_c   = (1 − metallic) diel_c + metallic · metal_c

Packed texel parameters ``p`` (length 9): base colour RGB, metallic, roughness, specular,
dielectric f0 RGB (already the clamped product of the IOR's f0 and the specular colour).

For a fixed roughness the BRDF is, per channel, ρ_c = Σ_a k_a,c φ_a with the four basis
functions φ = ((1 − S)/π, S/π, (1 − S) D V, S D V) and the coefficients

    k_1,c = (1 − m) base_c (1 − w F),   k_2,c = (1 − m) base_c (1 − w),
    k_3,c = (1 − m) w f0_c + m base_c,  k_4 = (1 − m) w + m,       F = max_c f0_c

(m = metallic, w = specular), which is what makes the fit cheap: the squared Ngan-style error is
a quadratic form in k over Gram tables integrated once per roughness.
"""

from __future__ import annotations

import math

import numpy as np

from pocketrefl._shared.numba import njit, pjit, prange
from pocketrefl.svbrdf._kernels import bilinear_taps, texel_directions

N_PARAMS = 9
INV_PI = 1.0 / math.pi


@njit
def ggx_d(alpha, cos_h):
    """GGX / Trowbridge–Reitz D(h) = α² / (π ((n·h)² (α² − 1) + 1)²) (glTF 2.0 Appendix B)."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (math.pi * t * t)


@njit
def smith_v(alpha, cos_i, cos_o):
    """Height-correlated Smith visibility V = G₂ / (4 (n·i)(n·o)) of GGX (Heitz 2014).

    V = 0.5 / ((n·i) √((n·o)² (1 − α²) + α²) + (n·o) √((n·i)² (1 − α²) + α²)).
    """
    a2 = alpha * alpha
    gv = cos_i * math.sqrt(cos_o * cos_o * (1.0 - a2) + a2)
    gl = cos_o * math.sqrt(cos_i * cos_i * (1.0 - a2) + a2)
    return 0.5 / (gv + gl)


@njit
def _half(ix, iy, iz, ox, oy, oz):
    """(n·h, |o·h|) of the half vector of i and o."""
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    return hz / hn, abs(ox * hx + oy * hy + oz * hz) / hn


@njit
def gltf_brdf(p, ix, iy, iz, ox, oy, oz, out):
    """ρ of packed glTF parameters ``p`` for one direction pair; RGB into ``out[0:3]``."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    if iz <= 0.0 or oz <= 0.0:
        return
    r = p[4]
    alpha = r * r
    nh, vh = _half(ix, iy, iz, ox, oy, oz)
    m1 = 1.0 - vh
    s5 = m1 * m1 * m1 * m1 * m1
    dv = ggx_d(alpha, nh) * smith_v(alpha, iz, oz)
    metallic = p[3]
    w = p[5]
    fmax = max(p[6], p[7], p[8])
    fmax = fmax + (1.0 - fmax) * s5
    for c in range(3):
        base = p[c]
        fd = p[6 + c] + (1.0 - p[6 + c]) * s5
        diel = (1.0 - w * fmax) * base * INV_PI + w * fd * dv
        metal = (base + (1.0 - base) * s5) * dv
        out[c] = (1.0 - metallic) * diel + metallic * metal


@pjit
def gltf_brdf_many(p, wi, wo):
    """One packed material over (N, 3) direction pairs -> (N, 3)."""
    n = wi.shape[0]
    res = np.zeros((n, 3))
    for q in prange(n):
        out = np.empty(3)
        gltf_brdf(p, wi[q, 0], wi[q, 1], wi[q, 2], wo[q, 0], wo[q, 1], wo[q, 2], out)
        for c in range(3):
            res[q, c] = out[c]
    return res


@pjit
def gram_tables(alphas, wi, wo, weight, phi):
    """⟨φ_a, φ_b⟩ (n, 4, 4) and ⟨φ_a, phi_j⟩ (n, 4, J) under ``weight`` for each α in ``alphas``."""
    n = alphas.shape[0]
    m = wi.shape[0]
    nj = phi.shape[1]
    gram = np.zeros((n, 4, 4))
    cross = np.zeros((n, 4, nj))
    for i in prange(n):
        alpha = alphas[i]
        v = np.empty(4)
        for q in range(m):
            iz = wi[q, 2]
            oz = wo[q, 2]
            if iz <= 0.0 or oz <= 0.0 or weight[q] == 0.0:
                continue
            nh, vh = _half(wi[q, 0], wi[q, 1], iz, wo[q, 0], wo[q, 1], oz)
            m1 = 1.0 - vh
            s5 = m1 * m1 * m1 * m1 * m1
            dv = ggx_d(alpha, nh) * smith_v(alpha, iz, oz)
            w = weight[q]
            v[0] = (1.0 - s5) * INV_PI * w
            v[1] = s5 * INV_PI * w
            v[2] = (1.0 - s5) * dv * w
            v[3] = s5 * dv * w
            b0 = (1.0 - s5) * INV_PI
            b1 = s5 * INV_PI
            b2 = (1.0 - s5) * dv
            b3 = s5 * dv
            for a in range(4):
                gram[i, a, 0] += v[a] * b0
                gram[i, a, 1] += v[a] * b1
                gram[i, a, 2] += v[a] * b2
                gram[i, a, 3] += v[a] * b3
                for j in range(nj):
                    cross[i, a, j] += v[a] * phi[q, j]
    return gram, cross


@pjit
def eval_pbr(params, normal, has_normal, uv, wi, wo):
    """Bilinearly blended per-texel glTF BRDF (as SVBRDF.eval blends Eq. 3) -> (N, 3)."""
    ny_, nx_ = params.shape[0], params.shape[1]
    n = uv.shape[0]
    res = np.zeros((n, 3))
    for q in prange(n):
        tmp = np.empty(3)
        li = np.empty(3)
        lo = np.empty(3)
        xs = np.empty(4, np.int64)
        ys = np.empty(4, np.int64)
        ws = np.empty(4)
        for t_ in range(bilinear_taps(uv[q, 0], uv[q, 1], nx_, ny_, xs, ys, ws)):
            x, y, w = xs[t_], ys[t_], ws[t_]
            texel_directions(normal, has_normal, y, x, wi, wo, q, li, lo)
            if wi[q, 2] <= 0.0 or wo[q, 2] <= 0.0:
                continue
            gltf_brdf(params[y, x], li[0], li[1], li[2], lo[0], lo[1], lo[2], tmp)
            for c in range(3):
                res[q, c] += w * tmp[c]
    return res


# ---------------------------------------------------------------------------------------------
# The fit: θ = (base RGB, metallic, specular, f0 RGB) in [0, 1]⁸ at a roughness-table position t


@njit
def _coefficients(th, k, jac):
    """k (3, 4) of θ (module docstring) and its Jacobian jac (3, 4, 8)."""
    m = th[3]
    w = th[4]
    amax = 0
    big_f = th[5]
    for c in range(1, 3):
        if th[5 + c] > big_f:
            big_f = th[5 + c]
            amax = c
    jac[:] = 0.0
    for c in range(3):
        b = th[c]
        f0 = th[5 + c]
        k[c, 0] = (1.0 - m) * b * (1.0 - w * big_f)
        k[c, 1] = (1.0 - m) * b * (1.0 - w)
        k[c, 2] = (1.0 - m) * w * f0 + m * b
        k[c, 3] = (1.0 - m) * w + m
        jac[c, 0, c] = (1.0 - m) * (1.0 - w * big_f)
        jac[c, 0, 3] = -b * (1.0 - w * big_f)
        jac[c, 0, 4] = -(1.0 - m) * b * big_f
        jac[c, 0, 5 + amax] = -(1.0 - m) * b * w
        jac[c, 1, c] = (1.0 - m) * (1.0 - w)
        jac[c, 1, 3] = -b * (1.0 - w)
        jac[c, 1, 4] = -(1.0 - m) * b
        jac[c, 2, c] = m
        jac[c, 2, 3] = b - w * f0
        jac[c, 2, 4] = (1.0 - m) * f0
        jac[c, 2, 5 + c] = (1.0 - m) * w
        jac[c, 3, 3] = 1.0 - w
        jac[c, 3, 4] = 1.0 - m


@njit
def _objective(k, gram, h, tt):
    """Σ_c k_cᵀ G k_c − 2 k_c·h_c + T_c: the squared error summed over the channels."""
    f = 0.0
    for c in range(3):
        f += tt[c]
        for a in range(4):
            ga = 0.0
            for b in range(4):
                ga += gram[a, b] * k[c, b]
            f += k[c, a] * (ga - 2.0 * h[c, a])
    return f


@njit
def _solve_free(mat, rhs, free, out):
    """Solve mat[free, free] x = rhs[free] by Gaussian elimination; x = 0 off ``free``."""
    n = mat.shape[0]
    idx = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if free[i]:
            idx[m] = i
            m += 1
    a = np.empty((m, m + 1))
    for r in range(m):
        for c in range(m):
            a[r, c] = mat[idx[r], idx[c]]
        a[r, m] = rhs[idx[r]]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if a[piv, col] == 0.0:
            return False
        if piv != col:
            for c in range(m + 1):
                a[col, c], a[piv, c] = a[piv, c], a[col, c]
        for r in range(col + 1, m):
            f = a[r, col] / a[col, col]
            for c in range(col, m + 1):
                a[r, c] -= f * a[col, c]
    out[:] = 0.0
    for r in range(m - 1, -1, -1):
        s = a[r, m]
        for c in range(r + 1, m):
            s -= a[r, c] * out[idx[c]]
        out[idx[r]] = s / a[r, r]
    return True


@njit
def _inner_fit(th, gram, h, tt, iters, f0_max):
    """Box-constrained Levenberg–Marquardt on θ at fixed roughness; θ updated in place.

    Bounds: [0, 1], and [0, f0_max] for the dielectric f0 (a dielectric reflecting more is a
    metal). Variables at a bound whose gradient points outwards are held (projected Newton);
    returns the final squared error (summed over the channels).
    """
    k = np.empty((3, 4))
    jac = np.empty((3, 4, 8))
    grad = np.empty(8)
    hess = np.empty((8, 8))
    mat = np.empty((8, 8))
    step = np.empty(8)
    trial = np.empty(8)
    free = np.empty(8, np.bool_)
    gk = np.empty(4)
    gj = np.empty((4, 8))
    upper = np.ones(8)
    upper[5:8] = f0_max
    _coefficients(th, k, jac)
    f = _objective(k, gram, h, tt)
    lam = 1e-3
    f_new = f
    for _ in range(iters):
        grad[:] = 0.0
        hess[:] = 0.0
        for c in range(3):
            for a in range(4):
                s = -h[c, a]
                for b in range(4):
                    s += gram[a, b] * k[c, b]
                gk[a] = s
            for a in range(4):  # G J_c, (4, 8)
                for q in range(8):
                    v = 0.0
                    for b in range(4):
                        v += gram[a, b] * jac[c, b, q]
                    gj[a, q] = v
            for p in range(8):
                g = 0.0
                for a in range(4):
                    g += jac[c, a, p] * gk[a]
                grad[p] += 2.0 * g
                for q in range(p, 8):
                    v = 0.0
                    for a in range(4):
                        v += jac[c, a, p] * gj[a, q]
                    hess[p, q] += 2.0 * v
        tr = 0.0
        for p in range(8):
            for q in range(p):
                hess[p, q] = hess[q, p]
            tr += hess[p, p]
            at_hi = th[p] >= upper[p] and grad[p] < 0.0
            free[p] = not ((th[p] <= 0.0 and grad[p] > 0.0) or at_hi)
        improved = False
        for _t in range(12):
            for p in range(8):
                for q in range(8):
                    mat[p, q] = hess[p, q]
                mat[p, p] += lam * (hess[p, p] + 1e-9 * tr + 1e-300)
                trial[p] = -grad[p]
            if not _solve_free(mat, trial, free, step):
                lam *= 4.0
                continue
            for p in range(8):
                trial[p] = min(upper[p], max(0.0, th[p] + step[p]))
            _coefficients(trial, k, jac)
            f_new = _objective(k, gram, h, tt)
            if f_new < f:
                improved = True
                break
            lam *= 4.0
        if not improved:
            break
        gain = f - f_new
        for p in range(8):
            th[p] = trial[p]
        f = f_new
        lam = max(lam / 3.0, 1e-12)
        if gain <= 1e-12 * abs(f) + 1e-300:
            break
    return f


@njit
def _stencil(t, n, idx, wts):
    """Four-point Lagrange interpolation at fractional node position t: nodes and weights.

    The Gram tables must be interpolated to O(Δ⁴): the squared error is a small difference of
    large terms (kᵀGk − 2kᵀh + T), so linear interpolation's O(Δ²) would swamp it.
    """
    i = min(max(int(math.floor(t)) - 1, 0), n - 4)
    x = t - i
    for a in range(4):
        w = 1.0
        for b in range(4):
            if b != a:
                w *= (x - b) / (a - b)
        idx[a] = i + a
        wts[a] = w


@njit
def _tables_at(t, gram_t, h0_t, hl_t, gram, h0, hl):
    """Gram tables at fractional node position t (:func:`_stencil`)."""
    idx = np.empty(4, np.int64)
    wts = np.empty(4)
    _stencil(t, gram_t.shape[0], idx, wts)
    gram[:] = 0.0
    h0[:] = 0.0
    hl[:] = 0.0
    for q in range(4):
        i = idx[q]
        w = wts[q]
        for r in range(4):
            h0[r] += w * h0_t[i, r]
            hl[r] += w * hl_t[i, r]
            for c in range(4):
                gram[r, c] += w * gram_t[i, r, c]


@njit
def _fit_at(t, th, d, s, gram_t, h0_t, hl_t, tt, iters, f0_max):
    gram = np.empty((4, 4))
    h0 = np.empty(4)
    hl = np.empty(4)
    h = np.empty((3, 4))
    _tables_at(t, gram_t, h0_t, hl_t, gram, h0, hl)
    for c in range(3):
        for a in range(4):
            h[c, a] = d[c] * h0[a] + s[c] * hl[a]
    return _inner_fit(th, gram, h, tt, iters, f0_max)


@njit
def shape_position(gram_t, hl_t, qll):
    """Roughness-table position t whose specular shape (β₃ φ₃ + β₄ φ₄, β ≥ 0) fits a lobe best.

    A two-variable NNLS per table node, then a parabola through the best node and its two
    neighbours. Returns a fractional node position in [0, n − 1].
    """
    n = gram_t.shape[0]
    err = np.empty(n)
    for i in range(n):
        m00 = gram_t[i, 2, 2]
        m01 = gram_t[i, 2, 3]
        m11 = gram_t[i, 3, 3]
        v0 = hl_t[i, 2]
        v1 = hl_t[i, 3]
        best = qll
        det = m00 * m11 - m01 * m01
        if det > 0.0:
            b0 = (m11 * v0 - m01 * v1) / det
            b1 = (m00 * v1 - m01 * v0) / det
            if b0 >= 0.0 and b1 >= 0.0:
                best = min(best, qll - (b0 * v0 + b1 * v1))
        if v0 > 0.0 and m00 > 0.0:
            best = min(best, qll - v0 * v0 / m00)
        if v1 > 0.0 and m11 > 0.0:
            best = min(best, qll - v1 * v1 / m11)
        err[i] = best
    j = 0
    for i in range(1, n):
        if err[i] < err[j]:
            j = i
    if j == 0 or j == n - 1:
        return float(j)
    den = err[j - 1] - 2.0 * err[j] + err[j + 1]
    if den <= 0.0:
        return float(j)
    return j + 0.5 * (err[j - 1] - err[j + 1]) / den


@pjit
def shape_positions(gram_t, hl_t, qll):
    """:func:`shape_position` of every cluster: hl_t (C, n, 4), qll (C,) -> (C,)."""
    out = np.empty(hl_t.shape[0])
    for c in prange(hl_t.shape[0]):
        out[c] = shape_position(gram_t, hl_t[c], qll[c])
    return out


@pjit
def fit_texels(d, s, cluster, t0, gram_t, h0_t, hl_t, q00, q0l, qll, iters, f0_max):
    """Fit every texel: θ (P, 8) and roughness-table position t (P,).

    Per texel: two starts (dielectric: base = d, f0 = s, specular 1; metal: base = s,
    metallic 1) at the cluster's shape position t0, the better one refined at t0 ± 1 and at the
    vertex of the parabola through the three errors.
    """
    p_count = d.shape[0]
    theta = np.zeros((p_count, 8))
    tpos = np.zeros(p_count)
    n = gram_t.shape[0]
    for p in prange(p_count):
        ci = cluster[p]
        hlc = hl_t[ci]
        dp = d[p]
        sp = s[p]
        tt = np.empty(3)
        for c in range(3):
            tt[c] = dp[c] * dp[c] * q00 + 2.0 * dp[c] * sp[c] * q0l[ci] + sp[c] * sp[c] * qll[ci]
        t = t0[ci]
        a = np.zeros(8)
        b = np.zeros(8)
        for c in range(3):
            a[c] = min(1.0, dp[c])
            a[5 + c] = min(f0_max, sp[c])
            b[c] = min(1.0, sp[c])
        a[4] = 1.0
        b[3] = 1.0
        b[4] = 1.0
        fa = _fit_at(t, a, dp, sp, gram_t, h0_t, hlc, tt, iters, f0_max)
        fb = _fit_at(t, b, dp, sp, gram_t, h0_t, hlc, tt, iters, f0_max)
        best = a.copy() if fa <= fb else b.copy()
        fbest = min(fa, fb)
        tbest = t
        lo = max(t - 1.0, 0.0)
        hi = min(t + 1.0, n - 1.0)
        th_lo = best.copy()
        f_lo = _fit_at(lo, th_lo, dp, sp, gram_t, h0_t, hlc, tt, iters, f0_max)
        th_hi = best.copy()
        f_hi = _fit_at(hi, th_hi, dp, sp, gram_t, h0_t, hlc, tt, iters, f0_max)
        f_mid = fbest
        if f_lo < fbest:
            best, fbest, tbest = th_lo.copy(), f_lo, lo
        if f_hi < fbest:
            best, fbest, tbest = th_hi.copy(), f_hi, hi
        if hi > lo:
            # parabola through (lo, f_lo), (t, f_mid), (hi, f_hi) on a possibly uneven grid
            x0, x1, x2 = lo - t, 0.0, hi - t
            den = (x0 - x1) * (x0 - x2) * (x1 - x2)
            if den != 0.0:
                ca = (x2 * (f_mid - f_lo) + x1 * (f_lo - f_hi) + x0 * (f_hi - f_mid)) / den
                cb = x2 * x2 * (f_lo - f_mid) + x1 * x1 * (f_hi - f_lo) + x0 * x0 * (f_mid - f_hi)
                cb /= den
                if ca > 0.0:
                    tv = min(max(t - cb / (2.0 * ca), lo), hi)
                    th_v = best.copy()
                    f_v = _fit_at(tv, th_v, dp, sp, gram_t, h0_t, hlc, tt, iters, f0_max)
                    if f_v < fbest:
                        best, fbest, tbest = th_v, f_v, tv
        for k in range(8):
            theta[p, k] = best[k]
        tpos[p] = tbest
    return theta, tpos


@pjit
def texel_errors(theta, tpos, d, s, cluster, gram_t, h0_t, cross_l, u, tt):
    """Squared error summed over RGB of each texel's θ at its table position t -> (P,)."""
    p_count = d.shape[0]
    n_lobes = u.shape[1]
    n = gram_t.shape[0]
    out = np.zeros(p_count)
    for p in prange(p_count):
        idx = np.empty(4, np.int64)
        wts = np.empty(4)
        gram = np.zeros((4, 4))
        h = np.zeros((3, 4))
        k = np.empty((3, 4))
        jac = np.empty((3, 4, 8))
        ci = cluster[p]
        _stencil(tpos[p], n, idx, wts)
        for q in range(4):
            i = idx[q]
            w = wts[q]
            for r in range(4):
                hl = 0.0
                for j in range(n_lobes):
                    hl += u[ci, j] * cross_l[i, r, j]
                for c in range(3):
                    h[c, r] += w * (d[p, c] * h0_t[i, r] + s[p, c] * hl)
                for c in range(4):
                    gram[r, c] += w * gram_t[i, r, c]
        _coefficients(theta[p], k, jac)
        out[p] = max(_objective(k, gram, h, tt[p]), 0.0)
    return out
