"""The full-search batch alignment on the GPU (:func:`pocketrefl.align.align_batch`, ``device``).

One thread per pixel runs :func:`~pocketrefl.align._kernels.dtw_core`,
:func:`~pocketrefl.align._kernels.backtrace` and :func:`~pocketrefl.align._kernels.warp_apply`
compiled for CUDA from the CPU kernels' own source (:func:`pocketrefl._shared.gpu.cuda_twins`),
with the same relaxed re-run where no path obeys the match-only rule (``_finish_pixel``).

Scratch is laid out with the pixel index last, ``(..., B)``: thread t works on column t, so
the 32 threads of a warp touch 32 consecutive bytes (or words) of the predecessor matrix, the
rolling rows E and C_ins and the path -- the CPU lane kernels' structure of arrays, which on
the GPU makes every scratch access coalesced. The predecessors take n m bytes per pixel (0.81 MB
at 900 x 900), so pixels run in batches sized to the free device memory.

This module imports ``numba.cuda``: it is imported only when the GPU is asked for.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import cuda  # a module global: CUDA's simulator swaps it in the kernels' globals

from pocketrefl._shared import gpu

from . import _kernels

__all__ = ["align_batch_gpu", "scratch_bytes"]

#: Share of the free device memory the scratch of one batch may take.
MEMORY_SHARE = 0.5
#: Most pixels per batch (the CPU path's chunks are 4096).
MAX_BATCH = 16384


def scratch_bytes(n: int, m: int, C: int) -> int:
    """Device scratch of one pixel: predecessors, rolling rows, path and warp sums."""
    return n * m + m * (8 + 8 + 8 + 1) + (n + m) * 16 + n * (C + 2) * 8


@functools.cache
def _kernel():
    dtw_core, backtrace, warp_apply, prepare = gpu.cuda_twins(
        _kernels, "dtw_core", "backtrace", "warp_apply", "_prepare_source"
    )

    @cuda.jit
    def align_full(
        p3, Q, use_tau, tau, lam, width, X, F, warped, out_flags, pos, cost, relaxed,
        q3, mo, E, ins, pred_flat, pred, path_i, path_j, acc,
    ):  # fmt: skip
        t = cuda.grid(1)
        if t >= Q.shape[0]:
            return
        q3t = q3[:, t]
        mot = mo[:, t]
        Et = E[:, t]
        inst = ins[:, t]
        pft = pred_flat[:, t]
        prepare(Q[t], use_tau, tau, q3t, mot)
        c = dtw_core(p3, q3t, mot, lam, width, Et, inst, pft)
        rel = False
        if not (c < np.inf):  # no admissible path: again without the match-only rule
            prepare(Q[t], False, tau, q3t, mot)
            c = dtw_core(p3, q3t, mot, lam, width, Et, inst, pft)
            rel = True
        pit = path_i[:, t]
        pjt = path_j[:, t]
        h = backtrace(pred, t, pit, pjt)
        warp_apply(pit, pjt, h, X[t], F[t], warped[t], out_flags[t], pos[t], acc[:, :, t])
        cost[t] = c
        relaxed[t] = rel

    return align_full


def _batch_size(P: int, n: int, m: int, C: int) -> int:
    if gpu.simulated():
        free = 1 << 30
    else:
        free, _ = cuda.current_context().get_memory_info()
    per = scratch_bytes(n, m, C) + m * (C * 4 + 5) + n * (C * 4 + 5) + 16
    return int(max(1, min(P, MAX_BATCH, MEMORY_SHARE * free // per)))


def align_batch_gpu(
    p3, q, use_tau, tau, lam, width, x, f, warped, out_flags, pos, cost, relaxed, progress=None
):
    """The arguments of ``_kernels.align_batch_kernel`` (validated), on the GPU.

    Inputs are host arrays; the outputs are written into the host arrays given. The scratch
    is allocated once, for the largest batch; ``progress`` (optional) is called with the
    number of pixels done after each batch.
    """
    kernel = _kernel()
    P, m = q.shape
    n = p3.shape[0]
    C = x.shape[2]
    B = _batch_size(P, n, m, C)
    d_p3 = cuda.to_device(p3)
    q3 = cuda.device_array((m, B), np.float64)
    mo = cuda.device_array((m, B), np.uint8)
    E = cuda.device_array((m, B), np.float64)
    ins = cuda.device_array((m, B), np.int64)
    pred_flat = cuda.device_array((n * m, B), np.uint8)
    pred = pred_flat.reshape((n, m, B))
    path_i = cuda.device_array((n + m, B), np.int64)
    path_j = cuda.device_array((n + m, B), np.int64)
    acc = cuda.device_array((n, C + 2, B), np.float64)
    for a in range(0, P, B):
        b = min(a + B, P)
        k = b - a
        outs = [cuda.device_array_like(o[a:b]) for o in (warped, out_flags, pos, cost, relaxed)]
        blocks = -(-k // gpu.THREADS)
        kernel[blocks, gpu.THREADS](
            d_p3, cuda.to_device(np.ascontiguousarray(q[a:b])), use_tau, tau, lam, width,
            cuda.to_device(np.ascontiguousarray(x[a:b])),
            cuda.to_device(np.ascontiguousarray(f[a:b])),
            *outs, q3, mo, E, ins, pred_flat, pred, path_i, path_j, acc,
        )  # fmt: skip
        for host, dev in zip((warped, out_flags, pos, cost, relaxed), outs, strict=True):
            host[a:b] = dev.copy_to_host()
        if progress is not None:
            progress(k)
