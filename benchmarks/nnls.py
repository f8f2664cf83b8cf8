"""Benchmark: batched reconstruction kernel vs a loop over ``scipy.optimize.nnls``.

``python benchmarks/nnls.py [--quick] [--json FILE]``

Synthetic chart (J = 23 smooth lobes, T = 900), candidate neighbourhoods for k = 8 (about 20-30),
P pixels (4096 with ``--quick``, 65,536 otherwise) built as ``d a + s sum_j u_j b_j`` plus noise
with 2% saturated components. Times :func:`pocketrefl.reconstruct.solve.solve_pixels` on all
pixels (JIT warmed first, best of ``--repeat``) and the literal dense Eq. 16 with one
``scipy.optimize.nnls`` per neighbourhood on a subset of pixels (scaled to per pixel).
Also the bounded fit (``clipped="bound"``) against the paper's drop on the same pixels with
their highlights clipped (at 70 % of each pixel's peak: the flagged components hold the clip
level, a run of frames per pixel as in a capture).
Timings on a shared machine are contended: report them with that caveat.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import scipy.optimize

from pocketrefl.reconstruct.neighbourhoods import candidate_neighbourhoods
from pocketrefl.reconstruct.solve import solve_pixels


def synthetic_chart(J: int, T: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth, peaked random lobes aligned near the middle of the sequence: shape (J, T)."""
    t = np.arange(T)
    c = T / 2 + rng.normal(0.0, T / 60, J)
    w = np.exp(rng.uniform(np.log(T / 150), np.log(T / 6), J))
    p = rng.uniform(1.0, 2.0, J)
    B = np.exp(-0.5 * np.abs((t[None] - c[:, None]) / w[:, None]) ** (2 * p[:, None]))
    return B / (B.sum(axis=1, keepdims=True) / (T / 9))


def synthetic_pixels(a, B, nb, P, rng, sat_frac=0.02, noise=0.01):
    J, T = B.shape
    k = nb.shape[1]
    F = nb[rng.integers(0, nb.shape[0], P)]
    u = rng.uniform(0.0, 1.0, (P, k)) * (rng.random((P, k)) < 0.5)
    u[:, 0] += 0.1
    lobe = np.einsum("pk,pkt->pt", u / u.sum(1, keepdims=True), B[F])
    d = rng.uniform(0.05, 0.8, (P, 3))
    s = rng.uniform(0.05, 1.0, (P, 3))
    R = d[:, None, :] * a[None, :, None] + s[:, None, :] * lobe[:, :, None]
    R += noise * rng.normal(size=R.shape)
    R_sat = rng.random((P, T)) < sat_frac
    return R.astype(np.float32), R_sat


def clip_highlights(R, frac=0.7):
    """``R`` with each pixel clipped at ``frac`` of its brightest sample: (clipped R, flags)."""
    level = frac * R.max(axis=(1, 2))[:, None, None]
    return np.minimum(R, level), (R > level).any(axis=2)


def best_time(fn, repeat):
    """Best wall-clock seconds of ``repeat`` calls of ``fn()``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def scipy_loop(a, B, R, R_sat, nb, n_colour=10) -> float:
    """Dense Eq. 16 per pixel and neighbourhood with scipy.optimize.nnls (same colours).

    Returns the seconds spent inside ``scipy.optimize.nnls`` alone (the caller times the whole
    loop, stacking included).
    """
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "naive"))
    from nnls_naive import colours_naive

    inside = 0.0
    for p in range(R.shape[0]):
        r = R[p].astype(np.float64)
        keep = ~R_sat[p]
        d0, s0 = colours_naive(r, keep, n_colour)
        y = np.concatenate([r[keep, c] for c in range(3)])
        best = np.inf
        for F in nb:
            A = np.empty((y.size, nb.shape[1] + 1))
            A[:, 0] = np.concatenate([d0[c] * a[keep] for c in range(3)])
            for i, j in enumerate(F):
                A[:, i + 1] = np.concatenate([s0[c] * B[j, keep] for c in range(3)])
            t0 = time.perf_counter()
            _, rn = scipy.optimize.nnls(A, y)
            inside += time.perf_counter() - t0
            best = min(best, rn)
    return inside


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4096 pixels instead of 65,536")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    ap.add_argument("--pixels", type=int, default=None)
    ap.add_argument("--scipy-pixels", type=int, default=None, help="subset timed with scipy")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    P = args.pixels or (4096 if args.quick else 65_536)
    Ps = args.scipy_pixels or (16 if args.quick else 48)
    T, J, k = 900, 23, 8
    rng = np.random.default_rng(0)
    B = synthetic_chart(J, T, rng)
    a = np.full(T, 1.0 / 0.8)
    nb = candidate_neighbourhoods(B, k=k, samples=10_000, seed=0)
    R, R_sat = synthetic_pixels(a, B, nb, P, rng)

    # warm the JIT (and the cache) on a few pixels
    solve_pixels(a, B, R[:64], R_sat=R_sat[:64], neighbourhoods=nb)
    best, times = best_time(
        lambda: solve_pixels(a, B, R, R_sat=R_sat, neighbourhoods=nb), args.repeat
    )
    ours = best / P * 1e6

    Rc, Rc_sat = clip_highlights(R)
    solve_pixels(a, B, Rc[:64], R_sat=Rc_sat[:64], neighbourhoods=nb, clipped="bound")
    kw = dict(R_sat=Rc_sat, neighbourhoods=nb)
    drop_s, _ = best_time(lambda: solve_pixels(a, B, Rc, **kw), args.repeat)
    bound_s, _ = best_time(lambda: solve_pixels(a, B, Rc, clipped="bound", **kw), args.repeat)

    t0 = time.perf_counter()
    inside = scipy_loop(a, B, R[:Ps], R_sat[:Ps], nb)
    theirs = (time.perf_counter() - t0) / Ps * 1e6
    theirs_nnls_only = inside / Ps * 1e6

    import numba

    out = {
        "nnls_us_per_pixel": ours,
        "scipy_nnls_us_per_pixel": theirs,
        "ratio": theirs / ours,
        "scipy_nnls_only_us_per_pixel": theirs_nnls_only,
        "ratio_nnls_only": theirs_nnls_only / ours,
        "clipped_drop_us_per_pixel": drop_s / P * 1e6,
        "clipped_bound_us_per_pixel": bound_s / P * 1e6,
        "clipped_frames_per_pixel": float(Rc_sat.sum(axis=1).mean()),
        "pixels": P,
        "scipy_pixels": Ps,
        "T": T,
        "J": J,
        "k": k,
        "n_neighbourhoods": int(nb.shape[0]),
        "numba_threads": int(numba.get_num_threads()),
        "cpu_count": os.cpu_count(),
        "solve_seconds_all": times,
        "note": "wall-clock on a shared machine; contended timings",
    }
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
