"""Cells per second of the adapted DTW (method.md section 5) against dtaidistance's C DTW.

    python benchmarks/dtw.py [--quick] [--pixels P] [--json FILE]
    python benchmarks/dtw.py --grid [--capture DIR] [--resolution R] [--band W] [--step S]

Ours: the full paper kernel per pixel (cube-difference cost + sustained insertion / deletion
counters + match-only rule + uint8 predecessors + back-trace + Eq. 10 warp of 3 channels),
through :func:`pocketrefl.align.align_batch`, serial (1 numba thread) and parallel (all
threads). dtaidistance (C library, no band): ``distance_fast`` (plain squared-difference DTW,
cost only, two rolling rows), ``warping_path_fast`` (same cost, full matrix + back-trace: the
like-for-like comparison) and ``distance_matrix_fast(parallel=True)`` (cost only, OpenMP).
A "cell" is one (i, j) of the n x m grid. The JIT is warmed before timing; each figure is the
best of ``--repeat`` runs.

``--grid``: :func:`pocketrefl.align.align_grid` (full search on a coarse sub-grid, banded DTW
about the neighbours' warps elsewhere, full-search fallback) against ``align_batch`` on the
target texels of a real capture (``--capture``, default /tmp/demo1/capture, sampled at
``--resolution`` and calibrated as the pipeline does, aligned to its canonical reference), or
on a synthetic grid of smoothly shifting peaks if the capture is missing. Reports effective
cells/s (P * n * m full-search-equivalent cells per second), the speed-up, the fallback
fraction and the texels whose result differs from align_batch (with max |delta warped|).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

from pocketrefl._shared.environment import environment
from pocketrefl.align import align_batch, align_grid


def _signals(P: int, n: int, seed: int = 0):
    """A reference and P sources: Gaussian specular peaks, shifted and time-scaled, plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64)
    p = np.exp(-0.5 * ((t - 0.5 * n) / 40.0) ** 2) + 0.05 * t / n
    shift = rng.uniform(-60, 60, (P, 1))
    scale = rng.uniform(0.8, 1.25, (P, 1))
    q = np.exp(-0.5 * ((t[None, :] - 0.5 * n - shift) / (40.0 * scale)) ** 2)
    q += 0.05 * t[None, :] / n + 0.01 * rng.random((P, n))
    q = (q - q.min(1, keepdims=True)) / np.ptp(q, axis=1, keepdims=True)
    p = (p - p.min()) / np.ptp(p)
    calibrated = (q[:, :, None] * np.array([0.3, 0.5, 0.7])).astype(np.float32)
    return p, q.astype(np.float32), calibrated


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _grid_inputs(capture: str, resolution: int):
    """(reference, sources, calibrated, flags, grid_shape, label) of a capture's target texels."""
    from pathlib import Path

    if Path(capture).exists():
        from pocketrefl.calibrate.calibrate import calibrate
        from pocketrefl.capture.sample import sample_capture
        from pocketrefl.capture.spec import load_capture
        from pocketrefl.pipeline import choose_reference

        samples = sample_capture(load_capture(capture), resolution=resolution, progress=False)
        cal = calibrate(samples)
        ref = cal.tiles_match[choose_reference(cal)]
        P = cal.target_match.shape[0]
        ry = rx = int(round(P**0.5))
        if ry * rx != P:
            raise SystemExit(f"--grid needs a square resolution, got {P} texels")
        label = f"{capture} at {ry} x {rx}"
        return ref, cal.target_match, cal.target, ~cal.target_valid, (ry, rx), label
    ry = rx = resolution
    rng = np.random.default_rng(0)
    n = 900
    t = np.arange(n, dtype=np.float64)
    y, x = np.mgrid[0:ry, 0:rx]
    shift = (-60 + 120 * x / (rx - 1) + 30 * np.sin(3 * y / ry)).ravel()[:, None]
    q = np.exp(-0.5 * ((t[None, :] - 0.5 * n - shift) / 40.0) ** 2) + 0.05 * t[None, :] / n
    q += 0.01 * rng.random(q.shape)
    q = (q - q.min(1, keepdims=True)) / np.ptp(q, axis=1, keepdims=True)
    p = np.exp(-0.5 * ((t - 0.5 * n) / 40.0) ** 2) + 0.05 * t / n
    p = (p - p.min()) / np.ptp(p)
    cal = (q[:, :, None] * np.array([0.3, 0.5, 0.7])).astype(np.float32)
    flags = np.zeros(q.shape, bool)
    return p, q.astype(np.float32), cal, flags, (ry, rx), f"synthetic {ry} x {rx}"


def main_grid(args) -> dict:
    p, q, x, f, shape, label = _grid_inputs(args.capture, args.resolution)
    repeat = args.repeat or (1 if args.quick else 3)
    P, m = q.shape
    n = p.shape[0]
    # Warm the JIT on a small problem.
    align_grid(p[:50], q[:64, :50], x[:64, :50], grid_shape=(8, 8), band=4, step=4)
    align_batch(p[:50], q[:40, :50], x[:40, :50])
    out = {}

    def run_batch():
        out["b"] = align_batch(p, q, x, flags=f)

    def run_grid():
        out["g"] = align_grid(p, q, x, grid_shape=shape, flags=f, band=args.band, step=args.step)

    t_batch = _best(run_batch, repeat)
    t_grid = _best(run_grid, repeat)
    b, g = out["b"], out["g"]
    wb = b.warped.reshape(P, n, -1)
    wg = g.warped.reshape(P, n, -1)
    same = (
        np.all(wg == wb, axis=(1, 2))
        & np.all(g.positions == b.positions, axis=1)
        & np.all(g.flags == b.flags, axis=1)
        & (g.cost == b.cost)
        & (g.relaxed == b.relaxed)
    )
    differ = ~same
    full = P * n * m
    reasons = np.bincount(g.fallback_reason, minlength=5)
    res = {
        "input": label,
        "n": n,
        "m": m,
        "pixels": P,
        "band": args.band,
        "step": args.step,
        "threads": numba.get_num_threads(),
        "load_average": list(os.getloadavg()),
        "align_batch_s": t_batch,
        "align_grid_s": t_grid,
        "align_batch_cells_per_s": full / t_batch,
        "align_grid_effective_cells_per_s": full / t_grid,
        "speedup": t_batch / t_grid,
        "cells_fraction": g.cells / g.full_cells,
        "coarse_fraction": float(np.mean(g.coarse)),
        "fallback_fraction": g.fallback_fraction,
        "fallback_edge": int(reasons[1]),
        "fallback_no_path": int(reasons[2]),
        "fallback_cost": int(reasons[3]),
        "differ_fraction": float(np.mean(differ)),
        "differ_pixels": int(differ.sum()),
        "max_abs_delta_warped": float(np.max(np.abs(wg - wb))),
        "max_abs_delta_positions": float(np.max(np.abs(g.positions - b.positions))),
        "max_rel_delta_cost": float(np.max(np.abs(g.cost - b.cost) / np.maximum(b.cost, 1e-300))),
    }
    print(f"align_grid vs align_batch: {label}, n = {n}, m = {m}, {P} texels")
    print(
        f"  band {args.band}, step {args.step}, {res['threads']} threads, "
        f"load average {res['load_average'][0]:.2f}"
    )
    print(f"  align_batch  {t_batch:8.3f} s  {res['align_batch_cells_per_s'] / 1e9:7.3f} G cells/s")
    print(
        f"  align_grid   {t_grid:8.3f} s  {res['align_grid_effective_cells_per_s'] / 1e9:7.3f} "
        "G cells/s effective (full-search-equivalent)"
    )
    print(
        f"  speed-up {res['speedup']:.2f} x; cells filled {res['cells_fraction']:.1%} of the "
        f"full search; coarse texels {res['coarse_fraction']:.1%}"
    )
    print(
        f"  fallback {g.n_fallback} texels ({res['fallback_fraction']:.2%} of the banded): "
        f"edge {reasons[1]}, no path {reasons[2]}, cost {reasons[3]}"
    )
    print(
        f"  differ from align_batch: {res['differ_pixels']} texels "
        f"({res['differ_fraction']:.2%}); max |delta warped| {res['max_abs_delta_warped']:.3g}, "
        f"max |delta positions| {res['max_abs_delta_positions']:.3g}, "
        f"max relative |delta cost| {res['max_rel_delta_cost']:.3g}"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few pixels, one repeat")
    ap.add_argument(
        "--pixels",
        type=int,
        default=None,
        help="pixels P (default 128 = two lane groups of 64, so both threads work)",
    )
    ap.add_argument("--length", type=int, default=900, help="n = m frames (default 900)")
    ap.add_argument("--repeat", type=int, default=None, help="best of R runs (default 3)")
    ap.add_argument("--json", type=str, default=None, help="write the figures to this file")
    ap.add_argument("--grid", action="store_true", help="align_grid against align_batch")
    ap.add_argument("--capture", default="/tmp/demo1/capture", help="capture for --grid")
    ap.add_argument("--resolution", type=int, default=64, help="--grid texels per side")
    ap.add_argument("--band", type=int, default=48, help="--grid band half-width")
    ap.add_argument("--step", type=int, default=8, help="--grid coarse sub-grid spacing")
    args = ap.parse_args(argv)
    if args.grid:
        return main_grid(args)
    P = args.pixels or 128
    repeat = args.repeat or (1 if args.quick else 3)
    n = args.length
    p, q, x = _signals(P, n)
    cells = P * n * n
    threads = numba.get_num_threads()

    # Warm the JIT (and the numba cache) on a small problem.
    align_batch(p[:50], q[:40, :50], x[:40, :50])

    def run_ours():
        return align_batch(p, q, x)

    numba.set_num_threads(1)
    t_serial = _best(run_ours, repeat)
    numba.set_num_threads(threads)
    t_par = _best(run_ours, repeat)

    from dtaidistance import dtw

    p64 = np.ascontiguousarray(p, dtype=np.float64)
    q64 = np.ascontiguousarray(q, dtype=np.float64)
    k_pairs = min(P, 16 if args.quick else 32)
    dtw.distance_fast(p64, q64[0])
    dtw.warping_path_fast(p64, q64[0])

    def run_dist():
        for k in range(k_pairs):
            dtw.distance_fast(p64, q64[k])

    def run_path():
        for k in range(k_pairs // 2):
            dtw.warping_path_fast(p64, q64[k])

    t_dist = _best(run_dist, repeat)
    t_path = _best(run_path, repeat)
    series = np.vstack([p64[None, :], q64])
    block = ((0, 1), (1, P + 1))  # reference against every source

    def run_matrix():
        dtw.distance_matrix_fast(series, block=block, parallel=True, compact=True)

    run_matrix()
    t_matrix = _best(run_matrix, repeat)

    res = {
        "n": n,
        "m": n,
        "pixels": P,
        "threads": threads,
        "cpu_count": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "environment": environment(),
        "load_average": list(os.getloadavg()),
        "dtw_serial_cells_per_s": cells / t_serial,
        "dtw_parallel_cells_per_s": cells / t_par,
        "dtw_cells_per_s": cells / t_par,
        "dtaidistance_distance_fast_cells_per_s": k_pairs * n * n / t_dist,
        "dtaidistance_warping_path_fast_cells_per_s": (k_pairs // 2) * n * n / t_path,
        "dtaidistance_matrix_parallel_cells_per_s": cells / t_matrix,
    }
    # Headline: like-for-like serial comparison with a back-trace (the paper's kernel needs one).
    res["dtaidistance_cells_per_s"] = res["dtaidistance_warping_path_fast_cells_per_s"]
    res["ratio_serial_vs_dtaidistance_path"] = (
        res["dtw_serial_cells_per_s"] / res["dtaidistance_warping_path_fast_cells_per_s"]
    )
    res["ratio_serial_vs_dtaidistance_distance"] = (
        res["dtw_serial_cells_per_s"] / res["dtaidistance_distance_fast_cells_per_s"]
    )
    res["ratio_parallel_vs_dtaidistance_matrix_parallel"] = (
        res["dtw_parallel_cells_per_s"] / res["dtaidistance_matrix_parallel_cells_per_s"]
    )
    res["ratio"] = res["ratio_serial_vs_dtaidistance_path"]

    rows = [
        ("pocketrefl align_batch, 1 thread (cost+counters+path+warp)", "dtw_serial_cells_per_s"),
        (f"pocketrefl align_batch, {threads} threads", "dtw_parallel_cells_per_s"),
        ("dtaidistance distance_fast (cost only)", "dtaidistance_distance_fast_cells_per_s"),
        (
            "dtaidistance warping_path_fast (cost+path)",
            "dtaidistance_warping_path_fast_cells_per_s",
        ),
        ("dtaidistance distance_matrix_fast parallel", "dtaidistance_matrix_parallel_cells_per_s"),
    ]
    print(f"DTW {n} x {n}, {P} pixels, load average {res['load_average'][0]:.2f}")
    for label, key in rows:
        print(f"  {label:<62s} {res[key] / 1e9:7.3f} G cells/s")
    for label, key in (
        ("serial / dtaidistance warping_path_fast", "ratio"),
        ("serial / dtaidistance distance_fast", "ratio_serial_vs_dtaidistance_distance"),
        (
            "parallel / dtaidistance matrix parallel",
            "ratio_parallel_vs_dtaidistance_matrix_parallel",
        ),
    ):
        print(f"  ratio {label:<56s} {res[key]:7.2f} x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


if __name__ == "__main__":
    main()
