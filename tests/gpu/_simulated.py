"""The GPU path under numba's CUDA simulator, against the CPU path, bit for bit.

Run by ``test_gpu.py`` in a child process (``NUMBA_ENABLE_CUDASIM=1`` must be set before numba
is imported): ``python _simulated.py CASE [TMPDIR]``; exits non-zero with the mismatch on
failure. The simulator runs the CUDA kernels as Python threads, with the twins of the CPU
kernels as plain Python (:mod:`pocketrefl._shared.gpu`); Python's float arithmetic rounds every
operation as the CPU kernels do, so any difference is a bug in the GPU kernels (wrong slice,
scratch layout, argument order, a missed re-run), not rounding.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np


def _same(name: str, x, y) -> None:
    x, y = np.asarray(x), np.asarray(y)
    assert x.dtype == y.dtype and x.shape == y.shape, (name, x.dtype, y.dtype, x.shape, y.shape)
    assert np.array_equal(x, y, equal_nan=True), (name, x, y)


def _same_fields(label: str, a, b) -> None:
    """Every field of two results (dataclasses) equal, bit for bit."""
    for f in dataclasses.fields(a):
        _same(f"{label} {f.name}", getattr(a, f.name), getattr(b, f.name))


def align() -> None:
    from pocketrefl.align import _cuda
    from pocketrefl.align.dtw import align_batch

    rng = np.random.default_rng(0)
    n, m, P = 30, 34, 70  # P > gpu.THREADS: two blocks, the last one part-filled
    t, s = np.linspace(0, 1, n), np.linspace(0, 1, m)
    ref = np.exp(-(((t - 0.5) / 0.1) ** 2))
    shift = rng.uniform(-0.1, 0.1, P)
    src = np.exp(-(((s[None] - 0.5 - shift[:, None]) / 0.1) ** 2))
    src = np.clip(src + 0.02 * rng.standard_normal((P, m)), 0, 1)
    src[3] = 1.0  # every sample match-only: no admissible path, the relaxed re-run
    cal = rng.uniform(0, 1, (P, m, 3)).astype(np.float32)
    flags = rng.uniform(size=(P, m)) < 0.1
    for band in (None, 6):
        a = align_batch(ref, src, cal, flags=flags, band=band)
        b = align_batch(ref, src, cal, flags=flags, band=band, device="gpu")
        assert a.relaxed[3] and a.relaxed.sum() == 1
        _same_fields(f"band {band}", a, b)
    # batches of 16: the scratch of the first batch serves the later ones, each one reported
    batch, _cuda.MAX_BATCH = _cuda.MAX_BATCH, 16
    done: list[int] = []
    try:
        b = align_batch(ref, src, cal, flags=flags, device="gpu", progress=done.append)
    finally:
        _cuda.MAX_BATCH = batch
    assert done == [16, 16, 16, 16, 6], done
    _same_fields("batches of 16", align_batch(ref, src, cal, flags=flags), b)


def nnls() -> None:
    from pocketrefl.reconstruct.nnls import nnls_gram_batch

    rng = np.random.default_rng(1)
    N, m, n = 70, 40, 7
    A = rng.standard_normal((N, m, n))
    A[:, :, 3] = A[:, :, 2]  # dependent columns: the skip rule
    y = rng.standard_normal((N, m))
    G = np.einsum("pmi,pmj->pij", A, A)
    h = np.einsum("pmi,pm->pi", A, y)
    yty = (y * y).sum(1)
    x0, r0 = nnls_gram_batch(G, h, yty)
    x1, r1 = nnls_gram_batch(G, h, yty, device="gpu")
    assert 0 < np.count_nonzero(x0) < x0.size  # some bounds active, some not
    _same("x", x0, x1)
    _same("res", r0, r1)


def solve() -> None:
    from pocketrefl.reconstruct import solve as solve_module
    from pocketrefl.reconstruct.neighbourhoods import candidate_neighbourhoods
    from pocketrefl.reconstruct.solve import solve_pixels

    rng = np.random.default_rng(3)
    T, J, P = 40, 9, 70
    t = np.linspace(0, 1, T)
    B = np.stack([np.exp(-(((t - 0.5) / w) ** 2)) for w in np.linspace(0.03, 0.3, J)])
    B_sat = B > 0.97  # the sharpest references saturate: the S_F masks and frame groups
    a = np.ones(T)
    u = rng.uniform(0, 1, (P, J)) * (rng.uniform(size=(P, J)) < 0.3)
    col = rng.uniform(0.3, 1, (P, 3))
    R = 0.2 * col[:, None, :] + (u @ B)[:, :, None] * rng.uniform(0.5, 1, (P, 1, 3))
    R = R + 0.01 * rng.standard_normal(R.shape)
    R_sat = R.mean(2) > 0.9
    R = np.minimum(R, 0.95).astype(np.float32)  # clipped, as recorded
    R_sat[5] = True  # a pixel with no valid sample
    nb = candidate_neighbourhoods(np.where(B_sat, 0, B), k=4, samples=40, seed=0)
    results = {}
    for clipped in ("drop", "bound"):
        for prune in (True, False):
            kw = dict(B_sat=B_sat, R_sat=R_sat, neighbourhoods=nb, clipped=clipped, prune=prune)
            r0 = solve_pixels(a, B, R, **kw)
            r1 = solve_pixels(a, B, R, device="gpu", **kw)
            _same_fields(f"{clipped} {prune}", r0, r1)
            results[clipped] = r0
    # no saturated reference: empty S_F lists and frame groups
    kw = dict(R_sat=R_sat, neighbourhoods=nb, clipped="drop")
    r0 = solve_pixels(a, np.minimum(B, 0.97), R, **kw)
    r1 = solve_pixels(a, np.minimum(B, 0.97), R, device="gpu", **kw)
    _same_fields("unsaturated", r0, r1)
    # chunks of 32: the chart side and the scratch of the first chunk serve the later ones
    kw = dict(B_sat=B_sat, R_sat=R_sat, neighbourhoods=nb, clipped="bound")
    chunk, solve_module.GPU_CHUNK = solve_module.GPU_CHUNK, 32
    try:
        r1 = solve_pixels(a, B, R, device="gpu", **kw)
    finally:
        solve_module.GPU_CHUNK = chunk
    _same_fields("chunks of 32", solve_pixels(a, B, R, **kw), r1)
    # the cases exercised what they should: bounds moved some pixels, one had nothing valid
    assert np.any(results["drop"].u0 != results["bound"].u0)
    assert results["drop"].neighbourhood[5] == -1


def pipeline(tmp: Path) -> None:
    from pocketrefl.brdf import get_material
    from pocketrefl.pipeline import reconstruct
    from pocketrefl.simulate import simulate_capture

    names = ("silver-polished", "white-paint", "blue-rubber", "gold-polished")
    cap = simulate_capture(
        tmp / "capture", materials=[get_material(n) for n in names], progress=False,
        width=160, height=90, frames=40, seed=2, target="grid",
    )  # fmt: skip
    a = reconstruct(cap, None, resolution=8, search="full", progress=False)
    b = reconstruct(cap, tmp / "svbrdf", resolution=8, device="gpu", progress=False)
    assert b.svbrdf.metadata["method"]["device"] == "gpu"
    assert a.svbrdf.metadata["method"]["device"] == "cpu"
    assert b.svbrdf.metadata["method"]["search"] == "full"  # the GPU's search, not "grid"
    assert (tmp / "svbrdf" / "svbrdf.json").is_file()
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight", "residual"):
        _same(name, getattr(a.svbrdf, name), getattr(b.svbrdf, name))
    _same("dropped", a.svbrdf.extra_maps["dropped"], b.svbrdf.extra_maps["dropped"])
    assert np.any(a.svbrdf.extra_maps["dropped"] > 0)  # something clipped: the flagged path
    # tiled (the tile tasks carry the device): 4 tiles of 8 x 8, against the CPU's tiled run
    kw = dict(resolution=16, tile_size=8, progress=False)
    c = reconstruct(cap, tmp / "cpu-tiled", search="full", **kw)
    d = reconstruct(cap, tmp / "gpu-tiled", device="gpu", **kw)
    assert d.svbrdf.metadata["method"]["device"] == "gpu"
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight", "residual"):
        _same(f"tiled {name}", getattr(c.svbrdf, name), getattr(d.svbrdf, name))


CASES = {"align": align, "nnls": nnls, "solve": solve, "pipeline": pipeline}

if __name__ == "__main__":
    from pocketrefl._shared import gpu

    assert gpu.simulated(), "set NUMBA_ENABLE_CUDASIM=1"
    case = CASES[sys.argv[1]]
    case(Path(sys.argv[2])) if case is pipeline else case()
    print("ok", sys.argv[1])
