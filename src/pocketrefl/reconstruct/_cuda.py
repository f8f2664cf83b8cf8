"""The reconstruction's solves on the GPU (the ``device`` of :func:`~pocketrefl.reconstruct.
solve.solve_pixels` and :func:`~pocketrefl.reconstruct.nnls.nnls_gram_batch`).

One thread per pixel (per problem) runs :func:`~pocketrefl.reconstruct._kernels.solve_pixel`
(:func:`~pocketrefl.reconstruct._kernels.nnls_gram_core`) compiled for CUDA from the CPU
kernel's own source (:func:`pocketrefl._shared.gpu.cuda_twins`): the colours, every candidate
neighbourhood's Gram system and lower bound, the pruned NNLS and the bounded fit of clipped
components are the CPU's, line for line. Per-thread scratch is laid out with the thread index
last, so a warp's accesses to it are coalesced.

This module imports ``numba.cuda``: it is imported only when the GPU is asked for.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import cuda  # a module global: CUDA's simulator swaps it in the kernels' globals

from pocketrefl._shared import gpu

from . import _kernels

__all__ = ["nnls_gram_batch_gpu", "SolvePixelsGPU"]

#: The kernels :func:`~pocketrefl.reconstruct._kernels.solve_pixel` calls (all of them twinned).
SOLVE_KERNELS = (
    "solve_pixel", "pixel_colours", "_select_extremes", "_colour_gram", "ls_lower_bound",
    "schur_lower_bound", "nnls_gram_core", "_cholesky_solve", "gram_residual", "_bounded_fit",
    "_hinge", "_bounded_update", "_code_weight", "_add_outer",
)  # fmt: skip

#: Leading arguments of ``solve_pixels_kernel`` that describe the chart, not the pixels
#: (``XT`` ... ``fgidx``): the same for every chunk of a solve.
CHART_ARGS = 15
#: Most problems per batch.
MAX_BATCH = 1 << 18


@functools.cache
def _kernel():
    core, _, _ = gpu.cuda_twins(_kernels, "nnls_gram_core", "_cholesky_solve", "gram_residual")

    @cuda.jit
    def nnls_batch(G, h, yty, x, res, L, z, w, sd, flags, pidx):
        p = cuda.grid(1)
        if p >= G.shape[0]:
            return
        res[p] = core(
            G[p], h[p], yty[p], x[p], L[:, :, p], z[:, p], w[:, p], sd[:, p], flags[:, p],
            pidx[:, p],
        )  # fmt: skip

    return nnls_batch


def nnls_gram_batch_gpu(G, h, yty, x, res):
    """The arguments of ``_kernels.nnls_gram_batch`` (validated), on the GPU.

    Inputs are host arrays; the solutions and residuals are written into ``x`` and ``res``.
    """
    kernel = _kernel()
    N, n = h.shape
    B = max(1, min(N, MAX_BATCH))
    L = cuda.device_array((n, n, B), np.float64)
    z, w, sd = (cuda.device_array((n, B), np.float64) for _ in range(3))
    flags, pidx = (cuda.device_array((n, B), np.int64) for _ in range(2))
    for a in range(0, N, B):
        b = min(a + B, N)
        d_x = cuda.device_array((b - a, n), np.float64)
        d_res = cuda.device_array(b - a, np.float64)
        kernel[-(-(b - a) // gpu.THREADS), gpu.THREADS](
            cuda.to_device(G[a:b]), cuda.to_device(h[a:b]), cuda.to_device(yty[a:b]),
            d_x, d_res, L, z, w, sd, flags, pidx,
        )  # fmt: skip
        x[a:b] = d_x.copy_to_host()
        res[a:b] = d_res.copy_to_host()


@functools.cache
def _solve_kernel():
    solve = gpu.cuda_twins(_kernels, *SOLVE_KERNELS)[0]

    @cuda.jit
    def solve_batch(
        XT, members, MF, LC, LCinv, W, Wsq, fast, smask, sptr, sidx, gptr, gidx, fgptr, fgidx,
        R, Rsat, Q, n_colour, prune, Yc, Yk, bounded,
        out_u, out_nb, out_dcol, out_scol, out_res, out_yty, out_nvalid,
        lum, lo_idx, hi_idx, lo_val, hi_val, satlist, Delta, Mloc, qloc, Pgrp, ygrp, Gs, hs,
        ytys, nvs, bound, order, x, L, z, w, sd, flags, pidx, rows, dcol, scol, act, prev,
        Gb, hb, xb, built, vsc,
    ):  # fmt: skip
        t = cuda.grid(1)
        if t >= R.shape[0]:
            return
        solve(
            t, XT, members, MF, LC, LCinv, W, Wsq, fast, smask, sptr, sidx, gptr, gidx, fgptr,
            fgidx, R, Rsat, Q, n_colour, prune, Yc, Yk, bounded,
            out_u, out_nb, out_dcol, out_scol, out_res, out_yty, out_nvalid,
            lum[:, t], lo_idx[:, t], hi_idx[:, t], lo_val[:, t], hi_val[:, t], satlist[:, t],
            Delta[:, :, t], Mloc[:, :, t], qloc[:, :, t], Pgrp[:, :, :, t], ygrp[:, t],
            Gs[:, :, :, t], hs[:, :, t], ytys[:, t], nvs[:, t], bound[:, t], order[:, t],
            x[:, t], L[:, :, t], z[:, t], w[:, t], sd[:, t], flags[:, t], pidx[:, t],
            rows[:, t], dcol[:, t], scol[:, t], act[:, t], prev[:, t], Gb[:, :, t], hb[:, t],
            xb[:, t], built[:, t], vsc[:, t],
        )  # fmt: skip

    return solve_batch


def _solve_scratch(P, T, J1, S, n, ngrp, n_colour):
    """The per-thread scratch of ``solve_pixels_kernel`` for P threads, thread index last, on
    the device (a kernel launched for fewer pixels leaves the last columns unused)."""
    f8, i8, u1 = np.float64, np.int64, np.uint8
    shapes = (
        ((T,), f8), ((n_colour,), i8), ((n_colour,), i8), ((n_colour,), f8), ((n_colour,), f8),
        ((T,), i8), ((J1, J1), f8), ((n, n), f8), ((n, 3), f8), ((max(ngrp, 1), J1, 3), f8),
        ((max(ngrp, 1),), f8), ((S, n, n), f8), ((S, n), f8), ((S,), f8), ((S,), i8),
        ((S,), f8), ((S,), i8), ((n,), f8), ((n, n), f8), ((n,), f8), ((n,), f8), ((n,), f8),
        ((n,), i8), ((n,), i8), ((n,), i8), ((3,), f8), ((3,), f8), ((3 * T,), u1),
        ((3 * T,), u1), ((n, n), f8), ((n,), f8), ((n,), f8), ((S,), u1), ((n,), f8),
    )  # fmt: skip
    return [cuda.device_array(shape + (P,), dt) for shape, dt in shapes]


def _nonempty(a):
    """``a`` contiguous; an empty one (no clipped values, no saturated reference) as one zero
    row: the kernel reads it only within its ranges, and no zero-size device array is made."""
    a = np.ascontiguousarray(a)
    return a if a.size else np.zeros((1,) + a.shape[1:], a.dtype)


class SolvePixelsGPU:
    """``_kernels.solve_pixels_kernel`` on the GPU, called with the same arguments (validated
    host arrays) for each chunk of one :func:`~pocketrefl.reconstruct.solve.solve_pixels` call.

    The chart side (the first :data:`CHART_ARGS` arguments: the same arrays for every chunk) is
    copied to the device on the first call, and the scratch is allocated for the first chunk,
    the largest; later chunks copy only their pixels' inputs and outputs. The outputs (the last
    seven arguments) are written into the host arrays given.
    """

    def __init__(self) -> None:
        self._chart: list | None = None
        self._scratch: list = []
        self._capacity = 0  # pixels the scratch holds

    def __call__(self, *args) -> None:
        kernel = _solve_kernel()
        if self._chart is None:
            self._chart = [cuda.to_device(_nonempty(a)) for a in args[:CHART_ARGS]]
        XT, members, gptr, R, n_colour = args[0], args[1], args[11], args[15], args[18]
        P, T = R.shape[:2]
        if P > self._capacity:
            S, k = members.shape
            self._scratch = _solve_scratch(P, T, XT.shape[1], S, k + 1, gptr.shape[0] - 1, n_colour)
            self._capacity = P
        pixel = [a if np.isscalar(a) else cuda.to_device(_nonempty(a)) for a in args[CHART_ARGS:]]
        kernel[-(-P // gpu.THREADS), gpu.THREADS](*self._chart, *pixel, *self._scratch)
        for host, d in zip(args[-7:], pixel[-7:], strict=True):
            host[...] = d.copy_to_host()
