"""Speed and scale: the pipeline on fixed workloads, its kernels, and bare decoding (the floor).

    python benchmarks/speed.py [--quick] [--json FILE] [--capture DIR] [--workloads LIST]
                               [--runs N]

1. Capture: the default simulated capture, 1280 x 720 px, 900 frames (``--quick``: 640 x 360,
   300 frames), cached in ``benchmarks/.cache/`` (simulated once, in a child process, ~200 s
   on a quiet 2-core machine for the full one; its time is reported apart).
2. Workloads (``--workloads``, default ``256,512,full``; ``--quick``: ``256,512``): the target
   reconstructed at 256 x 256, 512 x 512 and full-frame 1280 x 720 texels
   (``reconstruct(capture, None, resolution=..., progress=False)``, default tiling: in memory
   when the samples fit in 800 MiB, else tiles of 128 through the disk store), **each in its own
   child process** after a JIT warm-up, so each peak memory is that workload's alone: the
   process's resident-set high-water mark (VmHWM after a reset, cross-checked by a 10 ms
   VmRSS sampler; benchmarks/pipeline.py's helpers). Per stage: seconds and pixels per second.
   ``--runs N`` runs each workload N times, alternating the workloads (a VM's speed drifts by
   up to 1.3x within an hour): the run of median total is reported (the lower middle one for
   an even N), with every run's total, their minimum and median; the bare decoding is timed
   before each round and its median run kept.
3. Kernels, on ``--pixels`` real calibrated sequences of the 256 x 256 workload
   (benchmarks/pipeline.py's ``_kernels``): the DTW kernel (full search, 1 numba thread and all
   threads) against dtaidistance's C DTW per cell (same sequences, no band), and the batched
   NNLS stage against a loop over ``scipy.optimize.nnls``.
4. The floor: bare decoding of every frame of the same capture with the frame reader the
   pipeline uses (same thread pool, nothing done per frame), of the rows the sampling reads
   (``decode_s``: a PNG is decoded only down to the chart's and target's last row,
   ``capture/png.py``) and of whole frames (``decode_whole_s``); each workload's
   ``ratio_to_decode`` is its total over ``decode_s``.

JSON (``--json``): ``workloads`` -> ``"256x256x900"`` (cols x rows x frames of the passes)
-> ``total_s``, ``stages_s``, ``stage_pixels_per_s``, ``pixels_per_s``, ``peak_mem_mb``,
``ratio_to_decode``, ``tiles`` (with ``--runs``: ``runs_total_s``, ``total_s_min``,
``total_s_median``); ``dtw_cells_per_s`` (1 thread), ``dtw_parallel_cells_per_s``,
``dtaidistance_cells_per_s``, ``nnls_us_per_pixel`` (and ``nnls_unpruned_us_per_pixel``: every
candidate solved), ``scipy_nnls_us_per_pixel``, ``decode_s``.
Timings on a shared machine are contended: the load average is recorded with them.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from pocketrefl._shared.environment import environment

HERE = Path(__file__).resolve().parent


def _load_pipeline_bench():
    """benchmarks/pipeline.py as a module: its capture cache, memory probes and kernels."""
    spec = importlib.util.spec_from_file_location("_bench_pipeline", HERE / "pipeline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


bench = _load_pipeline_bench()

#: Workload name -> (rows, cols) of the target map ("full": the frame's 720 x 1280).
SIZES = {"256": (256, 256), "512": (512, 512), "full": (720, 1280)}


def _peak(fn):
    """``fn()`` with the resident-set high-water mark over it (MB) and the RSS before."""
    before = (bench._status_kb("VmRSS") or 0) / 1024.0
    reset = bench._reset_hwm()
    with bench.RSSSampler() as sampler:
        result = fn()
    hwm = (bench._status_kb("VmHWM") or 0) / 1024.0 if reset else None
    return result, max(hwm or 0.0, sampler.max_kb / 1024.0), hwm, before


def _child_workload(args) -> dict:
    """One workload in this (child) process: warm the JIT, then time and measure one run."""
    from pocketrefl.pipeline import reconstruct

    ww, wh, wf, wres = bench.WARM
    warm, _ = bench._cached_capture(args.cache, ww, wh, wf)
    reconstruct(warm, None, resolution=wres, progress=False)
    rows, cols = SIZES[args.child]
    result, peak, hwm, before = _peak(
        lambda: reconstruct(
            args.capture, None, resolution=(rows, cols), tile_size=args.tile_size, progress=False
        )
    )
    td = result.timings.as_dict()
    total = result.timings.total
    out = {
        "resolution": [rows, cols],
        "frames_used": int(result.diagnostics["frames"]),
        "total_s": total,
        "stages_s": dict(result.timings.stages),
        "stage_pixels_per_s": {
            k: rows * cols / v for k, v in result.timings.stages.items() if k != "load" and v > 0
        },
        "stage_rates": td["rates"],
        "pixels": rows * cols,
        "pixels_per_s": rows * cols / total,
        "peak_mem_mb": peak,
        "peak_mem_vmhwm_mb": hwm,
        "rss_before_mb": before,
        "tiles": int(result.diagnostics.get("tiles", 1)),
        "reference": result.reference,
    }
    if args.kernels and "calibrated" in result.diagnostics:  # in-memory runs keep them
        out["kernels"] = bench._kernels(
            result.diagnostics, args.pixels, args.scipy_pixels, args.repeat
        )
    return out


def _child_decode(args) -> dict:
    """Bare decoding of every frame with the pipeline's reader and thread pool (the floor):
    of the rows the sampling reads (``decode_s``; PNG frames are decoded only that far), and
    of whole frames (``decode_whole_s``)."""
    from pocketrefl.capture.frames import open_frames
    from pocketrefl.capture.sample import frame_rows
    from pocketrefl.capture.spec import load_capture

    cap = load_capture(args.capture)
    src = open_frames(cap)
    rows = frame_rows(cap, resolution=256)
    out = {"frames": len(src), "frame_rows": rows, "frame_height": src.shape[0]}
    for key, r in (("decode_s", rows), ("decode_whole_s", None)):
        t0 = time.perf_counter()
        n = sum(1 for _ in src.map(lambda i, img: img.shape[0], range(len(src)), rows=r))
        out[key] = time.perf_counter() - t0
        assert n == len(src)
    return out


def _run_child(args, extra: list[str]) -> dict:
    cmd = [sys.executable, __file__, "--capture", str(args.capture), "--cache", str(args.cache)]
    cmd += ["--pixels", str(args.pixels), "--scipy-pixels", str(args.scipy_pixels)]
    cmd += ["--repeat", str(args.repeat)]
    if args.tile_size is not None:
        cmd += ["--tile-size", str(args.tile_size)]
    p = subprocess.run(cmd + extra, capture_output=True, text=True)
    if p.returncode:
        sys.stderr.write(p.stderr)
        raise SystemExit(f"child {extra} failed with exit status {p.returncode}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="640 x 360 x 300 capture, 256 and 512")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--capture", type=Path, default=None, help="reuse this capture folder")
    ap.add_argument("--cache", type=Path, default=HERE / ".cache", help="simulated captures")
    ap.add_argument("--workloads", default=None, help="comma list of 256, 512, full")
    ap.add_argument("--tile-size", type=int, default=None, help="force this tile size")
    ap.add_argument("--pixels", type=int, default=256, help="real pixels of the kernel timings")
    ap.add_argument("--scipy-pixels", type=int, default=32, help="pixels of the scipy loop")
    ap.add_argument("--repeat", type=int, default=3, help="kernel timings: best of R")
    ap.add_argument("--runs", type=int, default=1, help="runs of each workload (median kept)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--kernels", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--decode", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None or args.decode:
        print(json.dumps(_child_decode(args) if args.decode else _child_workload(args)))
        return {}

    if args.runs < 1:
        ap.error(f"--runs must be at least 1, got {args.runs}")
    width, height, n_frames = (640, 360, 300) if args.quick else (1280, 720, 900)
    names = (args.workloads or ("256,512" if args.quick else "256,512,full")).split(",")
    if unknown := [n for n in names if n not in SIZES]:
        ap.error(f"unknown workloads {unknown}; valid: {', '.join(SIZES)}")
    sim_s = None
    if args.capture is None:
        args.capture, sim_s = bench._cached_capture(args.cache, width, height, n_frames)
    bench._cached_capture(args.cache, *bench.WARM[:3])  # the children's warm-up capture

    load0 = os.getloadavg()
    t_all = time.perf_counter()
    decodes, runs, kernels = [], {n: [] for n in names}, None
    for r in range(args.runs):  # rounds: every workload once, then again
        decodes.append(_run_child(args, ["--decode"]))
        for name in names:
            kern = name == "256" and r == 0
            w = _run_child(args, ["--child", name] + (["--kernels"] if kern else []))
            kernels = w.pop("kernels", kernels)
            runs[name].append(w)
    decode = sorted(decodes, key=lambda d: d["decode_s"])[(len(decodes) - 1) // 2]
    workloads = {}
    for name in names:
        totals = [w["total_s"] for w in runs[name]]
        w = sorted(runs[name], key=lambda w: w["total_s"])[(len(totals) - 1) // 2]
        if args.runs > 1:
            w.update(
                runs_total_s=totals,
                total_s_min=min(totals),
                total_s_median=statistics.median(totals),
            )
        rows, cols = w["resolution"]
        w["ratio_to_decode"] = w["total_s"] / decode["decode_s"]
        workloads[f"{cols}x{rows}x{w['frames_used']}"] = w
    load1 = os.getloadavg()
    kern = kernels or {}
    out = {
        "workloads": workloads,
        **{k: v for k, v in kern.items() if k != "kernels"},
        "kernels": kern.get("kernels"),
        "decode_s": decode["decode_s"],
        **({"decode_runs_s": [d["decode_s"] for d in decodes]} if args.runs > 1 else {}),
        "decode_whole_s": decode["decode_whole_s"],
        "frame_rows": [decode["frame_rows"], decode["frame_height"]],
        "capture": {
            "path": str(args.capture),
            "frames": decode["frames"],
            "simulated_now": sim_s is not None,
            "simulate_s": sim_s,
        },
        "machine": {
            "cpu_count": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            # CPU model, vector extensions, package versions (the DTW's speed depends on them)
            "environment": environment(),
            "load_average_before": list(load0),
            "load_average_after": list(load1),
        },
        "benchmark_s": time.perf_counter() - t_all,
        "note": "wall-clock; on a shared machine the timings are contended (see the load)",
    }
    _print(out)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return out


def _print(out: dict) -> None:
    m = out["machine"]
    print(
        f"capture {out['capture']['path']}: {out['capture']['frames']} frames; "
        f"{m['cpu_count']} CPUs, load {m['load_average_before'][0]:.2f} -> "
        f"{m['load_average_after'][0]:.2f}"
    )
    r, h = out["frame_rows"]
    print(
        f"bare decoding (the floor): {out['decode_s']:.2f} s of the {r} of {h} rows the "
        f"sampling reads; whole frames {out['decode_whole_s']:.2f} s"
    )
    for key, w in out["workloads"].items():
        tiles = "in memory" if w["tiles"] == 1 else f"{w['tiles']} tiles"
        print(
            f"{key} ({tiles}): {w['total_s']:.1f} s, {w['pixels_per_s']:,.0f} px/s, peak "
            f"{w['peak_mem_mb']:,.0f} MB, {w['ratio_to_decode']:.1f} x decoding"
        )
        if "runs_total_s" in w:
            runs = ", ".join(f"{t:.1f}" for t in w["runs_total_s"])
            lo, mid = w["total_s_min"], w["total_s_median"]
            print(f"    runs: {runs} s (min {lo:.1f}, median {mid:.1f})")
        for k, v in w["stages_s"].items():
            rate = w["stage_pixels_per_s"].get(k)
            print(f"    {k:<12s}{v:9.2f} s" + (f"  {rate:14,.0f} px/s" if rate else ""))
    if out.get("kernels"):
        print(
            f"DTW {out['dtw_cells_per_s'] / 1e9:.2f} G cells/s (1 thread), "
            f"{out['dtw_parallel_cells_per_s'] / 1e9:.2f} (all threads); dtaidistance "
            f"{out['dtaidistance_cells_per_s'] / 1e9:.2f}: {out['dtw_ratio']:.1f} x / "
            f"{out['dtw_parallel_ratio']:.1f} x"
        )
        print(
            f"NNLS {out['nnls_us_per_pixel']:.1f} µs/px "
            f"({out['nnls_unpruned_us_per_pixel']:.1f} solving every candidate); scipy loop "
            f"{out['scipy_nnls_us_per_pixel']:.0f} µs/px: {out['nnls_ratio']:.0f} x"
        )
    print(f"({out['note']}; {out['benchmark_s']:.0f} s in all)")


if __name__ == "__main__":
    main()
