"""The GPU path: how far its rounding moves the results, its compiled code, its speed.

    python benchmarks/gpu.py [--json FILE] [--capture DIR] [--pixels N] [--resolution R]
                             [--workloads LIST] [--ptx CC]

The GPU kernels are the CPU kernels' own source compiled for CUDA (:mod:`pocketrefl._shared.
gpu`); they differ from the CPU path only in rounding: NVVM fuses ``a * b + c`` into one
multiply-add (its default; numba-cuda has no switch for it), the CPU path never does.

1. **Rounding, emulated on the CPU** (always runs; no GPU needed): the same kernels compiled by
   numba for the CPU with LLVM's ``contract`` flag (fused multiply-adds where the expression
   allows, as NVVM does) on ``--pixels`` real texel sequences of the capture (the default:
   the speed benchmark's 1280 x 720 x 900 capture, map ``--resolution`` 64): the full-search
   DTW of each texel (the GPU kernel's flow: ``dtw_core``, ``backtrace``, ``warp_apply``) and
   the per-pixel solve (``solve_pixels_kernel``) against the plain CPU path: share of texels
   with the same path, largest relative cost change, same neighbourhood, largest change of
   the weights and colours.
2. **The GPU, when one is usable** (``pocketrefl._shared.gpu.gpu_status``; CUDA's simulator
   does not count): the same comparison against the GPU's results, then timings of
   ``align_batch`` (full search), ``solve_pixels`` and ``nnls_gram_batch`` on the device
   against the CPU on the same inputs (cells/s, us per pixel, best of ``--repeat``), and the
   whole pipeline with ``device="gpu"`` on ``--workloads`` (256, 512, full: the speed
   benchmark's) with its stage times. One warm-up call compiles the kernels first.
3. ``--ptx CC`` (e.g. ``9.0``; needs ``pip install "pocketrefl[gpu]"``, no GPU): compile every
   GPU kernel to PTX for that compute capability with NVVM and report its size and its fused
   multiply-adds, then assemble it with ``ptxas -v`` (the wheels' own) and report registers,
   stack frame and spills: a check that the kernels build for a real device, where CI's
   simulator only runs them as Python.

JSON (``--json``): ``gpu`` (status), ``emulated`` (section 1), ``device`` (section 2, or null),
``ptx`` (section 3, or null), ``environment``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import subprocess
import tempfile
import time
import types
from pathlib import Path

import numba
import numpy as np

from pocketrefl._shared import gpu
from pocketrefl._shared.environment import environment
from pocketrefl.align import _band_kernels as band_kernels
from pocketrefl.align import _kernels as align_kernels
from pocketrefl.align import dtw
from pocketrefl.align.dtw import AlignResult, align_batch
from pocketrefl.pipeline import reconstruct
from pocketrefl.reconstruct import _kernels as solve_kernels
from pocketrefl.reconstruct.nnls import nnls_gram_batch
from pocketrefl.reconstruct.solve import solve_pixels

HERE = Path(__file__).resolve().parent
WORKLOADS = {"256": 256, "512": 512, "full": None}


def _load_pipeline_bench():
    """benchmarks/pipeline.py as a module: its capture cache and timing helper."""
    spec = importlib.util.spec_from_file_location("_bench_pipeline", HERE / "pipeline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


# ----------------------------------------------------------------- 1. rounding, emulated


def contracted(modules: tuple[types.ModuleType, ...], names: tuple[str, ...]) -> dict:
    """CPU twins of the kernels ``names`` of ``modules`` (their namespaces merged) with LLVM's
    ``contract`` flag: fused multiply-adds allowed, as NVVM does on the GPU. The twins call
    each other's twins; the first is compiled ``parallel`` (its ``prange``)."""
    glob: dict = {}
    for module in modules:
        glob.update(vars(module))
    out = {}
    for name in names:
        f = glob[name].py_func
        fn = types.FunctionType(f.__code__, glob, f.__name__, f.__defaults__, f.__closure__)
        opts = {"fastmath": {"contract"}, "error_model": "numpy", "nogil": True}
        out[name] = numba.njit(parallel=name == names[0], **opts)(fn)
    glob.update(out)
    return out


def _align_emulated(p, q, x, f) -> AlignResult:
    """align_batch's full search with the GPU kernel's flow per texel (``_band_kernels.
    full_pixels_kernel``: ``dtw_core``, the relaxed re-run, ``backtrace``, ``warp_apply``, as
    ``align/_cuda.py``), contracted."""
    names = (
        "full_pixels_kernel", "_finish_pixel", "_prepare_source", "dtw_core", "backtrace",
        "warp_apply",
    )  # fmt: skip
    run = contracted((align_kernels, band_kernels), names)["full_pixels_kernel"]
    p, q, x, f, _ = dtw._batch_inputs(p, q, x, f)
    P, m = q.shape
    lam, use_tau, tau, _ = dtw._options(p, m, None, 0.5, None)
    outs = dtw._batch_outputs(P, p.shape[0], x.shape[2])
    run(np.arange(P), dtw._cubed(p), q, use_tau, tau, lam, x, f, *outs)
    return AlignResult(*outs)


def _solve_emulated(*args, **kwargs):
    """solve_pixels with every kernel of the per-pixel solve contracted."""
    from pocketrefl.reconstruct import _cuda  # the list of the solve's kernels (no CUDA use)

    names = ("solve_pixels_kernel",) + tuple(_cuda.SOLVE_KERNELS)
    tw = contracted((solve_kernels,), names)
    orig = solve_kernels.solve_pixels_kernel
    solve_kernels.solve_pixels_kernel = tw["solve_pixels_kernel"]
    try:
        return solve_pixels(*args, **kwargs)
    finally:
        solve_kernels.solve_pixels_kernel = orig


def _compare_align(a, b) -> dict:
    same_path = np.all(a.positions == b.positions, axis=1)
    rel = np.abs(a.cost - b.cost) / np.maximum(np.abs(a.cost), 1e-300)
    return {
        "texels": int(len(a.cost)),
        "same_path_share": float(same_path.mean()),
        "bit_identical_share": float(
            np.mean(same_path & (a.cost == b.cost) & np.all(a.warped == b.warped, axis=(1, 2)))
        ),
        "max_cost_rel_diff": float(rel.max()),
        "median_cost_rel_diff": float(np.median(rel)),
        "max_warped_abs_diff": float(np.abs(a.warped - b.warped).max()),
        "max_position_abs_diff": float(np.abs(a.positions - b.positions).max()),
        "relaxed_same": bool(np.array_equal(a.relaxed, b.relaxed)),
    }


def _compare_solve(a, b, n_references: int) -> dict:
    """Where two solves differ. Candidate neighbourhoods often tie (members the fit gives no
    weight), so the winner may change with rounding while the fit does not: the fit is compared
    as what it renders, the weights of every reference (dense) and the colours."""
    same_nb = a.neighbourhood == b.neighbourhood
    wa = a.dense_lobe_weights(n_references)
    wb = b.dense_lobe_weights(n_references)
    spec = np.abs(a.specular).max()
    return {
        "pixels": int(len(a.neighbourhood)),
        "same_neighbourhood_share": float(same_nb.mean()),
        "bit_identical_share": float(
            np.mean(same_nb & np.all(a.weights == b.weights, axis=1) & (a.u0 == b.u0))
        ),
        "max_specular_diff_rel_to_max": float(np.abs(a.specular - b.specular).max() / spec),
        "max_diffuse_diff_rel_to_max": float(
            np.abs(a.diffuse - b.diffuse).max() / np.abs(a.diffuse).max()
        ),
        "max_dense_lobe_weight_diff": float(np.abs(wa - wb).max()),
        "share_dense_lobe_weights_within_1e-6": float(np.mean(np.all(np.abs(wa - wb) <= 1e-6, 1))),
        "max_residual_rel_diff": float(
            np.max(np.abs(a.residual_rms - b.residual_rms) / np.maximum(a.residual_rms, 1e-300))
        ),
    }


def _inputs(diag: dict, n_px: int) -> dict:
    """``n_px`` texels' sequences from a pipeline run (benchmarks/pipeline.py's, as the speed
    benchmark's kernels take them) and the chart side of their solve."""
    _, p, q, x, f = _load_pipeline_bench()._texel_sequences(diag, n_px)
    return {
        "p": p,
        "q": q,
        "x": x,
        "f": f,
        "a": diag["a"],
        "B": np.where(diag["B_sat"], 0.0, diag["B"]),
        "B_sat": diag["B_sat"],
        "nb": diag["neighbourhoods"],
    }


def _solve_args(inp: dict, al) -> tuple[tuple, dict]:
    kw = {"B_sat": inp["B_sat"], "R_sat": al.flags, "neighbourhoods": inp["nb"]}
    return (inp["a"], inp["B"], al.warped), kw


def emulated(inp: dict) -> dict:
    p, q, x, f = inp["p"], inp["q"], inp["x"], inp["f"]
    plain = align_batch(p, q, x, flags=f)
    fused = _align_emulated(p, q, x, f)
    args, kw = _solve_args(inp, plain)
    s_plain = solve_pixels(*args, **kw)
    s_fused = _solve_emulated(*args, **kw)
    J = inp["B"].shape[0]
    return {"align": _compare_align(plain, fused), "solve": _compare_solve(s_plain, s_fused, J)}


# ----------------------------------------------------------------- 2. the GPU


def on_device(inp: dict, capture: Path, workloads: list[str], repeat: int) -> dict:
    _best = _load_pipeline_bench()._best
    p, q, x, f = inp["p"], inp["q"], inp["x"], inp["f"]
    cells = q.shape[0] * p.shape[0] * q.shape[1]
    cpu = align_batch(p, q, x, flags=f)
    dev = align_batch(p, q, x, flags=f, device="gpu")  # compiles the kernel
    args, kw = _solve_args(inp, cpu)
    s_cpu = solve_pixels(*args, **kw)
    s_dev = solve_pixels(*args, device="gpu", **kw)
    J = inp["B"].shape[0]
    out = {"align": _compare_align(cpu, dev), "solve": _compare_solve(s_cpu, s_dev, J)}
    t_align_cpu = _best(lambda: align_batch(p, q, x, flags=f), repeat)
    t_align_gpu = _best(lambda: align_batch(p, q, x, flags=f, device="gpu"), repeat)
    t_solve_cpu = _best(lambda: solve_pixels(*args, **kw), repeat)
    t_solve_gpu = _best(lambda: solve_pixels(*args, device="gpu", **kw), repeat)
    # batched NNLS on random well-posed problems of the reconstruction's size (k + 1 = 9)
    rng = np.random.default_rng(0)
    A = rng.random((q.shape[0], 64, 9))
    y = rng.random((q.shape[0], 64))
    G, h, yy = np.einsum("pti,ptj->pij", A, A), np.einsum("pti,pt->pi", A, y), (y * y).sum(1)
    nnls_gram_batch(G, h, yy, device="gpu")
    t_nnls_cpu = _best(lambda: nnls_gram_batch(G, h, yy), repeat)
    t_nnls_gpu = _best(lambda: nnls_gram_batch(G, h, yy, device="gpu"), repeat)
    P = q.shape[0]
    out["kernels"] = {
        "pixels": int(P),
        "dtw_cpu_cells_per_s": cells / t_align_cpu,
        "dtw_gpu_cells_per_s": cells / t_align_gpu,
        "solve_cpu_us_per_pixel": t_solve_cpu / P * 1e6,
        "solve_gpu_us_per_pixel": t_solve_gpu / P * 1e6,
        "nnls_cpu_us_per_problem": t_nnls_cpu / P * 1e6,
        "nnls_gpu_us_per_problem": t_nnls_gpu / P * 1e6,
        "repeat": repeat,
        "note": "host-device copies included (the functions' own cost)",
    }
    out["workloads"] = {}
    for name in workloads:
        res = reconstruct(capture, None, resolution=WORKLOADS[name], device="gpu", progress=False)
        ry, rx = res.svbrdf.diffuse.shape[:2]
        out["workloads"][f"{ry}x{rx}x{res.diagnostics['frames']}"] = {
            "total_s": res.timings.total,
            "stages_s": dict(res.timings.stages),
            "pixels_per_s": ry * rx / res.timings.total,
        }
    return out


# ----------------------------------------------------------------- 3. PTX


def ptx(cc: tuple[int, int]) -> dict:
    """Compile every GPU kernel for compute capability ``cc`` with NVVM (no GPU needed)."""
    import numba.cuda.dispatcher as dispatcher
    from numba import cuda
    from numba import types as nt

    from pocketrefl.align import _cuda as align_cuda
    from pocketrefl.reconstruct import _cuda as solve_cuda

    class _Device:  # device functions compile for the current device's cc: stand one in
        compute_capability = cc

    dispatcher.get_current_device = lambda: _Device()

    f8, f4, i8, u1, b1 = nt.float64, nt.float32, nt.int64, nt.uint8, nt.boolean

    def A(dt, nd):
        return nt.Array(dt, nd, "C")

    align_sig = (
        A(f8, 1), A(f4, 2), b1, f8, f8, i8, A(f4, 3), A(b1, 2), A(f4, 3), A(b1, 2), A(f4, 2),
        A(f8, 1), A(b1, 1), A(f8, 2), A(u1, 2), A(f8, 2), A(i8, 2), A(u1, 2), A(u1, 3),
        A(i8, 2), A(i8, 2), A(f8, 3),
    )  # fmt: skip
    nnls_sig = (
        A(f8, 3), A(f8, 2), A(f8, 1), A(f8, 2), A(f8, 1), A(f8, 3), A(f8, 2), A(f8, 2),
        A(f8, 2), A(i8, 2), A(i8, 2),
    )  # fmt: skip
    solve_in = (
        A(f8, 2), A(i8, 2), A(f8, 3), A(f8, 3), A(f8, 2), A(f8, 2), A(f8, 1), A(u1, 1),
        A(u1, 2), A(i8, 1), A(i8, 1), A(i8, 1), A(i8, 1), A(i8, 1), A(i8, 1), A(f8, 3),
        A(u1, 2), A(f8, 3), i8, b1, A(f8, 3), A(u1, 3), b1, A(f8, 2), A(i8, 1), A(f8, 2),
        A(f8, 2), A(f8, 1), A(f8, 1), A(i8, 1),
    )  # fmt: skip
    # the scratch of solve_cuda._solve_scratch: (ndim of one thread's part, dtype)
    scratch = (
        (1, f8), (1, i8), (1, i8), (1, f8), (1, f8), (1, i8), (2, f8), (2, f8), (2, f8),
        (3, f8), (1, f8), (3, f8), (2, f8), (1, f8), (1, i8), (1, f8), (1, i8), (1, f8),
        (2, f8), (1, f8), (1, f8), (1, f8), (1, i8), (1, i8), (1, i8), (1, f8), (1, f8),
        (1, u1), (1, u1), (2, f8), (1, f8), (1, f8), (1, u1), (1, f8),
    )  # fmt: skip
    solve_sig = solve_in + tuple(A(dt, nd + 1) for nd, dt in scratch)
    out = {"compute_capability": f"{cc[0]}.{cc[1]}", "implementation": cuda.implementation}
    for name, kernel, sig in (
        ("align_full", align_cuda._kernel(), align_sig),
        ("nnls_batch", solve_cuda._kernel(), nnls_sig),
        ("solve_batch", solve_cuda._solve_kernel(), solve_sig),
    ):
        t0 = time.perf_counter()
        code, _ = cuda.compile_ptx(kernel.py_func, sig, cc=cc)
        lines = code.splitlines()
        out[name] = {
            "compile_s": time.perf_counter() - t0,
            "ptx_lines": len(lines),
            "fma_f64": sum("fma.rn.f64" in ln for ln in lines),
            "local_memory_decls": sum(".local" in ln for ln in lines),
            **_assemble(code, cc),
        }
    return out


def _ptxas() -> str | None:
    """ptxas of the CUDA wheels (nvidia-cuda-nvcc), or one on the PATH."""
    try:
        import nvidia.cuda_nvcc as nvcc

        exe = Path(next(iter(nvcc.__path__))) / "bin" / "ptxas"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("ptxas")


def _assemble(code: str, cc: tuple[int, int]) -> dict:
    """ptxas -v of one kernel's PTX for ``cc``: registers, stack, spills (or its error)."""
    exe = _ptxas()
    if exe is None:
        return {"ptxas": "not found"}
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "kernel.ptx"
        src.write_text(code)
        arch = f"sm_{cc[0]}{cc[1]}"
        proc = subprocess.run(
            [exe, f"-arch={arch}", "-v", str(src), "-o", str(Path(tmp) / "kernel.cubin")],
            capture_output=True,
            text=True,
        )
    log = proc.stdout + proc.stderr
    if proc.returncode != 0:
        return {"ptxas": "failed", "ptxas_log": log[-2000:]}
    regs = re.search(r"Used (\d+) registers", log)
    spill = re.search(
        r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads", log
    )
    return {
        "ptxas": arch,
        "registers": int(regs.group(1)) if regs else None,
        "stack_frame_bytes": int(spill.group(1)) if spill else None,
        "spill_store_bytes": int(spill.group(2)) if spill else None,
        "spill_load_bytes": int(spill.group(3)) if spill else None,
    }


# ----------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--capture", type=Path, default=None, help="capture folder (default: cached)")
    ap.add_argument("--cache", type=Path, default=HERE / ".cache", help="simulated captures")
    ap.add_argument("--resolution", type=int, default=64, help="map of the texels compared")
    ap.add_argument("--pixels", type=int, default=1024, help="texels compared and timed")
    ap.add_argument("--repeat", type=int, default=3, help="device timings: best of R")
    ap.add_argument("--workloads", default="256,512,full", help="GPU pipeline runs ('' none)")
    ap.add_argument("--ptx", default=None, help="compile the kernels for this cc, e.g. 9.0")
    args = ap.parse_args(argv)

    status = gpu.gpu_status()
    report: dict = {"gpu": {"usable": status[0], "found": status[1]}, "environment": environment()}
    report["ptx"] = None
    if args.ptx:
        major, minor = (int(v) for v in args.ptx.split("."))
        report["ptx"] = ptx((major, minor))
        print(json.dumps(report["ptx"], indent=1))
    capture = args.capture
    if capture is None:
        capture, _ = _load_pipeline_bench()._cached_capture(args.cache, 1280, 720, 900)
    base = reconstruct(capture, None, resolution=args.resolution, search="full", progress=False)
    inp = _inputs(base.diagnostics, args.pixels)
    report["emulated"] = emulated(inp)
    print("rounding of fused multiply-adds, emulated on the CPU:")
    print(json.dumps(report["emulated"], indent=1))
    report["device"] = None
    if status[0] and not gpu.simulated():
        wl = [w for w in args.workloads.split(",") if w]
        report["device"] = on_device(inp, capture, wl, args.repeat)
        print(json.dumps(report["device"], indent=1))
    else:
        print(f"no GPU run: {status[1]}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1, default=float))
    return report


if __name__ == "__main__":
    main()
