"""End-to-end reconstruction speed: a simulated capture → SVBRDF, per stage, with peak memory.

    python benchmarks/pipeline.py [--quick] [--capture DIR] [--json FILE]

1. Capture: a simulated default capture (procedural target, default chart, camera, light;
   1280 x 720, 900 frames; ``--quick``: 640 x 360, 300 frames), written once to
   ``benchmarks/.cache/`` (``--cache``) and reused; or ``--capture DIR``. It is simulated in a
   child process, so its memory does not raise this process's baseline; its time is reported
   apart (``simulate_s``), never in the pipeline figure.
2. The JIT is warmed by a tiny reconstruction of a tiny simulated capture (also cached).
3. ``reconstruct(capture, None, resolution=256, progress=False)`` (``--quick``: 64), timed by
   its own ``result.timings`` (load, sample, calibrate, align, reconstruct); peak memory is
   the process's resident-set high-water mark over that call (``VmHWM`` of
   ``/proc/self/status`` after resetting it through ``/proc/self/clear_refs``, cross-checked by
   a thread sampling ``VmRSS`` every 10 ms).
4. In the same run, on the real calibrated sequences of ``--pixels`` target texels spread over
   the map (default 256): the paper's DTW kernel (:func:`pocketrefl.align.align_batch`, full
   search, 1 numba thread and all threads) against dtaidistance's C ``warping_path_fast`` (cost
   matrix + back-trace, no band, one call per pixel, same reference and sources) in cells/s;
   and the batched solver (:func:`pocketrefl.reconstruct.solve.solve_pixels`, all threads, the
   pipeline's a, B, neighbourhoods) against the dense loop over ``scipy.optimize.nnls`` of
   ``benchmarks/nnls.py`` on the first ``--scipy-pixels`` of them, in µs per pixel.

Timings on a shared machine are contended: the load average is recorded with them.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

import numba
import numpy as np

from pocketrefl._shared.environment import environment
from pocketrefl._shared.memory import reuse_freed_memory
from pocketrefl.align.dtw import align_batch
from pocketrefl.pipeline import reconstruct
from pocketrefl.reconstruct.solve import solve_pixels

HERE = Path(__file__).resolve().parent
#: Tiny capture of the JIT warm-up: (width, height, frames, resolution).
WARM = (320, 180, 60, 16)


# --------------------------------------------------------------------------- capture cache


def _simulate(folder: Path, width: int, height: int, frames: int, seed: int) -> float:
    """Simulate a default capture into ``folder`` in a child process; its wall seconds."""
    code = (
        "import sys, time; from pocketrefl.simulate.simulate import simulate_capture; "
        "t0 = time.perf_counter(); "
        f"simulate_capture({str(folder)!r}, width={width}, height={height}, frames={frames}, "
        f"seed={seed}, progress=False); "
        "print(time.perf_counter() - t0)"
    )
    folder.parent.mkdir(parents=True, exist_ok=True)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def _cached_capture(cache: Path, width: int, height: int, frames: int, seed: int = 0):
    """(folder, seconds simulated now or None if reused) of a default simulated capture."""
    folder = cache / f"capture-{width}x{height}x{frames}-seed{seed}"
    if (folder / "capture.json").is_file():  # written atomically: present means complete
        return folder, None
    return folder, _simulate(folder, width, height, frames, seed)


# --------------------------------------------------------------------------- memory


def _status_kb(field: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_hwm() -> bool:
    """Reset the resident-set high-water mark (VmHWM) to the current RSS (Linux >= 4.0)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class RSSSampler:
    """Background thread recording the maximum VmRSS (kB) every ``interval`` seconds."""

    def __init__(self, interval: float = 0.01) -> None:
        self.interval = interval
        self.max_kb = _status_kb("VmRSS") or 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            v = _status_kb("VmRSS")
            if v is not None and v > self.max_kb:
                self.max_kb = v
            self._stop.wait(self.interval)

    def __enter__(self) -> RSSSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


# --------------------------------------------------------------------------- kernels


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _load_nnls_bench():
    spec = importlib.util.spec_from_file_location("_bench_nnls", HERE / "nnls.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _kernels(diag: dict, n_px: int, n_scipy: int, repeat: int) -> dict:
    """DTW and NNLS figures on ``n_px`` real target sequences of the pipeline's run.

    Timed, ours and the peers alike, under the memory setting ``reconstruct`` runs its kernels
    in (:func:`pocketrefl._shared.memory.reuse_freed_memory`): freed memory stays with malloc
    for the next call. Otherwise every call of ``align_batch`` faults its predecessor scratch
    (~65 MB per thread) in again, which the pipeline never does; on 256 texels that is ~25 %
    of the call (measured on the AVX2 VM: 0.67-0.71 against 0.88-0.93 G cells/s, 2 threads).
    """
    with reuse_freed_memory():
        return _kernels_timed(diag, n_px, n_scipy, repeat)


def _texel_sequences(diag: dict, n_px: int):
    """``(idx, p, q, x, f)``: ``n_px`` texels spread over the map of a pipeline run (its
    ``diagnostics``), the canonical reference's matching signal p, the texels' matching signals
    q, calibrated sequences x and flags f, contiguous (the inputs of ``align_batch``)."""
    cal = diag["calibrated"]
    ref = cal.tile_names.index(diag["reference"])
    P = cal.target_match.shape[0]
    idx = np.unique(np.linspace(0, P - 1, min(n_px, P)).round().astype(np.int64))
    p = np.ascontiguousarray(cal.tiles_match[ref])
    q = np.ascontiguousarray(cal.target_match[idx])
    x = np.ascontiguousarray(cal.target[idx])
    f = np.ascontiguousarray(~cal.target_valid[idx])
    return idx, p, q, x, f


def _kernels_timed(diag: dict, n_px: int, n_scipy: int, repeat: int) -> dict:
    idx, p, q, x, f = _texel_sequences(diag, n_px)
    n, m = p.shape[0], q.shape[1]
    cells = len(idx) * n * m

    def ours():
        return align_batch(p, q, x, flags=f)

    threads = numba.get_num_threads()
    al = ours()  # warm (already compiled by the pipeline) and keep the aligned pixels
    try:
        numba.set_num_threads(1)
        t_serial = _best(ours, repeat)
    finally:
        numba.set_num_threads(threads)
    t_par = _best(ours, repeat)

    from dtaidistance import dtw as dtai

    p64 = p.astype(np.float64)
    q64 = q.astype(np.float64)
    dtai.warping_path_fast(p64, q64[0])

    def theirs():
        for k in range(len(idx)):
            dtai.warping_path_fast(p64, q64[k])

    t_dtai = _best(theirs, repeat)

    # NNLS on the same pixels, aligned as in the pipeline.
    a, B_sat, nb = diag["a"], diag["B_sat"], diag["neighbourhoods"]
    B = np.where(B_sat, 0.0, diag["B"])
    R, R_sat = al.warped, al.flags

    def solve(prune=True):
        return solve_pixels(a, B, R, B_sat=B_sat, R_sat=R_sat, neighbourhoods=nb, prune=prune)

    solve()
    t_solve = _best(solve, repeat)
    t_every = _best(lambda: solve(prune=False), repeat)  # every candidate solved (the paper)
    Ps = min(n_scipy, len(idx))
    # scipy loop: components saturated in the pixel or in any reference dropped (solve_pixels
    # drops those of the neighbourhood's references only: about the same work per nnls call).
    R_sat_s = R_sat[:Ps] | B_sat.any(axis=0)[None, :]
    bench_nnls = _load_nnls_bench()
    t0 = time.perf_counter()
    bench_nnls.scipy_loop(a, B, R[:Ps], R_sat_s, nb)
    t_scipy = time.perf_counter() - t0

    ours_us = t_solve / len(idx) * 1e6
    scipy_us = t_scipy / Ps * 1e6
    return {
        "dtw_cells_per_s": cells / t_serial,
        "dtw_parallel_cells_per_s": cells / t_par,
        "dtaidistance_cells_per_s": cells / t_dtai,
        "dtw_ratio": t_dtai / t_serial,
        "dtw_parallel_ratio": t_dtai / t_par,
        "nnls_us_per_pixel": ours_us,
        "nnls_unpruned_us_per_pixel": t_every / len(idx) * 1e6,
        "scipy_nnls_us_per_pixel": scipy_us,
        "nnls_ratio": scipy_us / ours_us,
        "kernels": {
            "pixels": int(len(idx)),
            "n": int(n),
            "m": int(m),
            "reference": diag["reference"],
            "scipy_pixels": int(Ps),
            "n_neighbourhoods": int(len(nb)),
            "repeat": repeat,
            "dtw_serial_s": t_serial,
            "dtw_parallel_s": t_par,
            "dtaidistance_s": t_dtai,
            "nnls_s": t_solve,
            "scipy_nnls_s": t_scipy,
            "memory": "reuse_freed_memory",
        },
    }


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="640 x 360, 300 frames, 64 x 64 map")
    ap.add_argument("--capture", type=Path, default=None, help="reuse this capture folder")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--resolution", type=int, default=None, help="map size (256; quick 64)")
    ap.add_argument(
        "--cache", type=Path, default=HERE / ".cache", help="simulated captures (benchmarks/.cache)"
    )
    ap.add_argument("--pixels", type=int, default=256, help="real pixels of the kernel timings")
    ap.add_argument("--scipy-pixels", type=int, default=None, help="scipy subset (32; quick 16)")
    ap.add_argument("--repeat", type=int, default=3, help="kernel timings: best of R (3)")
    args = ap.parse_args(argv)
    width, height, frames = (640, 360, 300) if args.quick else (1280, 720, 900)
    res = args.resolution or (64 if args.quick else 256)
    repeat = args.repeat
    n_scipy = args.scipy_pixels or (16 if args.quick else 32)

    sim_s = None
    if args.capture is not None:
        capture = args.capture
    else:
        capture, sim_s = _cached_capture(args.cache, width, height, frames)

    # Warm the JIT (numba's on-disk cache loads, or first compilation) on a tiny capture.
    ww, wh, wf, wres = WARM
    warm_cap, warm_sim_s = _cached_capture(args.cache, ww, wh, wf)
    t0 = time.perf_counter()
    reconstruct(warm_cap, None, resolution=wres, progress=False)
    warm_s = time.perf_counter() - t0

    rss_before = (_status_kb("VmRSS") or 0) / 1024.0
    hwm_reset = _reset_hwm()
    load0 = os.getloadavg()
    with RSSSampler() as sampler:
        result = reconstruct(capture, None, resolution=res, progress=False)
    hwm = (_status_kb("VmHWM") or 0) / 1024.0 if hwm_reset else None
    sampled = sampler.max_kb / 1024.0
    peak = max(hwm or 0.0, sampled)

    td = result.timings.as_dict()
    ry, rx = result.svbrdf.diffuse.shape[:2]
    n_frames = int(result.diagnostics["frames"])
    total = result.timings.total
    key = f"{ry}x{rx}x{n_frames}"
    workload = {
        "total_s": total,
        "stages_s": dict(result.timings.stages),
        "stage_rates": td["rates"],
        "pixels": int(ry * rx),
        "pixels_per_s": ry * rx / total,
        "peak_mem_mb": peak,
        "peak_mem_vmhwm_mb": hwm,
        "peak_mem_sampled_mb": sampled,
        "rss_before_mb": rss_before,
        "peak_mem_above_baseline_mb": peak - rss_before,
        "n_neighbourhoods": int(result.diagnostics["n_neighbourhoods"]),
        "reference": result.reference,
    }

    kern = _kernels(result.diagnostics, args.pixels, n_scipy, repeat)
    load1 = os.getloadavg()

    out = {
        "workloads": {key: workload},
        **{k: v for k, v in kern.items() if k != "kernels"},
        "kernels": kern["kernels"],
        "capture": {
            "path": str(capture),
            "simulated_now": sim_s is not None,
            "simulate_s": sim_s,
            "size": [width, height, frames] if args.capture is None else None,
        },
        "warmup": {"capture": str(warm_cap), "reconstruct_s": warm_s, "simulate_s": warm_sim_s},
        "machine": {
            "cpu_count": os.cpu_count(),
            "numba_threads": int(numba.get_num_threads()),
            "numba_threading_layer": _threading_layer(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "load_average_before": list(load0),
            "load_average_after": list(load1),
            "process_ru_maxrss_mb": _maxrss_mb(),
            # CPU model, vector extensions, package versions (the DTW's speed depends on them)
            "environment": environment(),
        },
        "note": "wall-clock on a shared machine: contended timings",
    }
    _print(out, key)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return out


def _threading_layer() -> str:
    try:
        return str(numba.threading_layer())
    except ValueError:  # no parallel region run yet
        return "unknown"


def _print(out: dict, key: str) -> None:
    w = out["workloads"][key]
    m = out["machine"]
    cap = out["capture"]
    sim = "reused" if cap["simulate_s"] is None else f"simulated in {cap['simulate_s']:.1f} s"
    print(f"pipeline {key} (rows x cols x frames), capture {cap['path']} ({sim})")
    print(
        f"  {m['cpu_count']} CPUs, {m['numba_threads']} numba threads, "
        f"load average {m['load_average_before'][0]:.2f} -> {m['load_average_after'][0]:.2f}"
    )
    rates = w["stage_rates"]
    print(f"  {'stage':<14s}{'seconds':>10s}{'share':>8s}   throughput")
    for k, v in w["stages_s"].items():
        r = f"{rates[k]:,.0f} /s" if k in rates else ""
        print(f"  {k:<14s}{v:10.2f}{100 * v / w['total_s']:7.1f}%   {r}")
    print(f"  {'total':<14s}{w['total_s']:10.2f}{100.0:7.1f}%   {w['pixels_per_s']:,.0f} px/s")
    hwm = w["peak_mem_vmhwm_mb"]
    print(
        f"  peak memory {w['peak_mem_mb']:,.0f} MB (VmHWM "
        f"{'n/a' if hwm is None else f'{hwm:,.0f}'}, sampled {w['peak_mem_sampled_mb']:,.0f}; "
        f"{w['rss_before_mb']:,.0f} MB before the call)"
    )
    kk = out["kernels"]
    print(f"kernels on {kk['pixels']} real pixels, {kk['n']} x {kk['m']} cells each")
    rows = [
        ("DTW align_batch, 1 thread", out["dtw_cells_per_s"] / 1e9, "G cells/s"),
        (
            f"DTW align_batch, {m['numba_threads']} threads",
            out["dtw_parallel_cells_per_s"] / 1e9,
            "G cells/s",
        ),
        ("dtaidistance warping_path_fast", out["dtaidistance_cells_per_s"] / 1e9, "G cells/s"),
        ("ratio (1 thread / dtaidistance)", out["dtw_ratio"], "x"),
        ("solve_pixels", out["nnls_us_per_pixel"], "µs/pixel"),
        ("solve_pixels, every candidate solved", out["nnls_unpruned_us_per_pixel"], "µs/pixel"),
        (
            f"scipy.optimize.nnls loop ({kk['scipy_pixels']} px)",
            out["scipy_nnls_us_per_pixel"],
            "µs/pixel",
        ),
        ("ratio (scipy / solve_pixels)", out["nnls_ratio"], "x"),
    ]
    for label, v, unit in rows:
        print(f"  {label:<38s}{v:10.3f} {unit}")
    print(f"  ({out['note']})")


if __name__ == "__main__":
    main()
