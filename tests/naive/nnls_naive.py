"""Slow, obviously-correct reference of the per-pixel reconstruction (Eqs. 14-16, Ren et al. 2011).

Literal Eq. 16: stack the three channels, delete the dropped rows, call ``scipy.optimize.nnls``
for every candidate neighbourhood, keep the least residual. Mirrors the semantics documented in
:func:`pocketrefl.reconstruct.solve.solve_pixels` (colours, saturation, ranking, ties).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize


def colours_naive(r: np.ndarray, valid: np.ndarray, n_colour: int = 10):
    """Unit colours (d0, s0) of one pixel, Eq. 15: ``r`` (T, 3), ``valid`` (T,) bool."""
    grey = np.full(3, 1.0 / np.sqrt(3.0))
    idx = np.nonzero(valid)[0]
    if idx.size == 0:
        return grey, grey
    lum = r[idx].mean(axis=1)
    n = min(n_colour, idx.size)
    lo = idx[np.argsort(lum, kind="stable")[:n]]
    hi = idx[np.argsort(-lum, kind="stable")[:n]]
    m_lo = r[lo].mean(axis=0)
    m_hi = r[hi].mean(axis=0)
    d = np.maximum(m_lo, 0.0)
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else grey
    s = np.maximum(m_hi - m_lo, 0.0)
    s = s / np.linalg.norm(s) if np.linalg.norm(s) > 0 else d
    return d, s


def _inputs(a, B, r, B_sat, r_sat, n_colour):
    """The arrays of one pixel as float64 / bool (no mask: nothing flagged) and its colours."""
    a = np.asarray(a, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    B_sat = np.zeros(B.shape, bool) if B_sat is None else np.asarray(B_sat, bool)
    r_sat = np.zeros(a.size, bool) if r_sat is None else np.asarray(r_sat, bool)
    d0, s0 = colours_naive(r, ~r_sat, n_colour)
    return a, B, r, B_sat, r_sat, d0, s0


def solve_pixel_naive(a, B, r, neighbourhoods, *, B_sat=None, r_sat=None, n_colour=10):
    """One pixel, literally. Returns a dict with the fields of ``SolveResult`` (unshaped).

    Also ``scores``: the ranking score (squared residual per valid component, ``inf`` where a
    neighbourhood leaves no valid component) of every candidate neighbourhood, and ``r_rms``:
    the RMS of the stacked r over the chosen set's valid components.
    """
    a, B, r, B_sat, r_sat, d0, s0 = _inputs(a, B, r, B_sat, r_sat, n_colour)
    T = a.size
    best = None
    scores = np.full(len(neighbourhoods), np.inf)
    for f, F in enumerate(np.asarray(neighbourhoods)):
        keep = ~r_sat & ~B_sat[F].any(axis=0)
        nv = int(keep.sum())
        if nv == 0:
            continue
        # Eq. 16: rows = 3 stacked channels over the kept components
        cols = [np.concatenate([d0[c] * a[keep] for c in range(3)])]
        for j in F:
            cols.append(np.concatenate([s0[c] * B[j, keep] for c in range(3)]))
        A = np.stack(cols, axis=1)
        y = np.concatenate([r[keep, c] for c in range(3)])
        x, rnorm = scipy.optimize.nnls(A, y)
        rnorm = float(np.linalg.norm(y - A @ x))
        score = rnorm**2 / nv
        scores[f] = score
        if best is None or score < best["score"]:
            best = dict(score=score, f=f, x=x, rnorm=rnorm, ynorm=float(np.linalg.norm(y)), nv=nv)
    k = np.asarray(neighbourhoods).shape[1]
    if best is None:
        z = np.zeros(3)
        return dict(
            u0=0.0, neighbourhood=-1, members=np.full(k, -1), weights=np.zeros(k), diffuse=z,
            specular=z, lobe_weights=np.zeros(k), diffuse_colour=d0, specular_colour=s0,
            residual_rms=0.0, residual_relative=0.0, n_dropped=T, scores=scores, r_rms=0.0,
        )  # fmt: skip
    x = best["x"]
    uj = x[1:]
    su = uj.sum()
    return dict(
        u0=x[0],
        neighbourhood=best["f"],
        members=np.asarray(neighbourhoods)[best["f"]],
        weights=uj,
        diffuse=x[0] * d0,
        specular=su * s0,
        lobe_weights=uj / su if su > 0 else np.zeros(k),
        diffuse_colour=d0,
        specular_colour=s0,
        residual_rms=best["rnorm"] / np.sqrt(3 * best["nv"]),
        residual_relative=best["rnorm"] / best["ynorm"] if best["ynorm"] > 0 else 0.0,
        n_dropped=T - best["nv"],
        scores=scores,
        r_rms=best["ynorm"] / np.sqrt(3 * best["nv"]),
    )


def solve_pixels_naive(a, B, R, neighbourhoods, *, B_sat=None, R_sat=None, n_colour=10):
    """All pixels of ``R`` (P, T, 3): a list of :func:`solve_pixel_naive` dicts."""
    R = np.asarray(R)
    out = []
    for p in range(R.shape[0]):
        rs = None if R_sat is None else np.asarray(R_sat)[p]
        out.append(
            solve_pixel_naive(a, B, R[p], neighbourhoods, B_sat=B_sat, r_sat=rs, n_colour=n_colour)
        )
    return out


def bounded_scores_naive(
    a, B, r, neighbourhoods, *, overshoot, near, B_sat=None, r_sat=None, n_colour=10
):
    """The ``clipped="bound"`` objective of every candidate, by a generic convex solver.

    For neighbourhood F: minimise ``||y_VM - A_VM u||^2 + sum rho(y_C - A_C u)`` (rho(d) =
    d^2 above 0, ``overshoot`` d^2 below: the kernel's BOUND_OVERSHOOT, ``near`` its
    CLIP_NEAR) over
    u >= 0 with ``scipy.optimize.minimize`` (L-BFGS-B, analytic gradient, from the NNLS of the
    valid rows), V the valid components (as :func:`solve_pixel_naive`) and the measurements
    M, C the bounds: at each of the pixel's flagged t outside S_F whose brightest channel is
    finite and > 0, the channels within ``near`` of it are bounds (C), the others
    measurements (M, squared residual). Returns
    ``(scores (n_sets,), solutions list, (d0, s0), objective)``; scores are the objective over
    |V|, and ``objective(f, u)`` evaluates it (over |V|) for any u of neighbourhood f.
    """
    a, B, r, B_sat, r_sat, d0, s0 = _inputs(a, B, r, B_sat, r_sat, n_colour)
    scores = np.full(len(neighbourhoods), np.inf)
    sols = []
    funs = {}
    for f, F in enumerate(np.asarray(neighbourhoods)):
        s_f = B_sat[F].any(axis=0)
        keep = ~r_sat & ~s_f
        clip = r_sat & ~s_f
        nv = int(keep.sum())
        if nv == 0:
            sols.append(None)
            continue

        def design(rows, F=F):
            cols = [np.concatenate([d0[c] * a[rows] for c in range(3)])]
            for j in F:
                cols.append(np.concatenate([s0[c] * B[j, rows] for c in range(3)]))
            return np.stack(cols, axis=1)

        A, Ac = design(keep), design(clip)
        y = np.concatenate([r[keep, c] for c in range(3)])
        # a flagged t: channels within ``near`` of its brightest are bounds, the others
        # measurements; nothing if the brightest is not finite and > 0
        rc = r[clip]
        top = np.max(np.where(np.isnan(rc), -np.inf, rc), axis=1, keepdims=True)
        ok = np.isfinite(top) & (top > 0) & np.isfinite(rc)
        is_bound = ok & (rc >= near * top)
        is_meas = ok & ~is_bound
        yc = np.concatenate([rc[:, c] for c in range(3)])
        kb = np.concatenate([is_bound[:, c] for c in range(3)])
        km = np.concatenate([is_meas[:, c] for c in range(3)])
        Am, ym = Ac[km], yc[km]
        Ac, yc = Ac[kb], yc[kb]

        A = np.vstack([A, Am])  # the measurements join the valid rows
        y = np.concatenate([y, ym])

        def fun(u, A=A, y=y, Ac=Ac, yc=yc):  # bound now: ``objective`` calls it later
            e = A @ u - y
            d = yc - Ac @ u
            wd = np.where(d > 0, 1.0, overshoot) * d  # rho'(d) / 2
            return e @ e + d @ wd, 2 * (A.T @ e) - 2 * (Ac.T @ wd)

        u0 = scipy.optimize.nnls(A, y)[0]
        opt = scipy.optimize.minimize(
            fun, u0, jac=True, method="L-BFGS-B", bounds=[(0, None)] * A.shape[1],
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 20000, "maxcor": 30},
        )  # fmt: skip
        scores[f] = fun(opt.x)[0] / nv
        sols.append(opt.x)
        funs[f] = (fun, nv)

    def objective(f, u):
        fun, nv = funs[f]
        return fun(np.asarray(u, dtype=np.float64))[0] / nv

    return scores, sols, (d0, s0), objective
