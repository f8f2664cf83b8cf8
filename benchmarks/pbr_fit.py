"""What the glTF PBR fit loses against the data-driven SVBRDF, and how long it takes.

A validation-like target (a grid of the demo's 8 database materials that are not on the chart)
is simulated (640 × 360, 450 frames) and reconstructed at 256 × 256 texels, once (cached in
``--work``). Then:

* the glTF fit (``fit_pbr``) at 256², its per-texel fit error against the reconstruction
  (mean / p95 / max, θ ≤ 80° and the whole hemisphere), and its time;
* per material, on up to 16 interior texels, the Ngan error against the simulator's truth of
  the data-driven reconstruction and of the glTF fit (coarse quadrature, integrated directly);
* the fit time at 1024²: the 256² maps upsampled bilinearly (lobe weights too, then the 8
  largest kept), so every texel has its own lobe mixture, as a real 1024² reconstruction.

    python benchmarks/pbr_fit.py [--work DIR] [--json FILE] [--skip-1024]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import cv2
import numpy as np

import pocketrefl
from pocketrefl.brdf.metrics import quadrature
from pocketrefl.chart import load_chart
from pocketrefl.demo import demo_materials
from pocketrefl.export import fit_pbr
from pocketrefl.svbrdf import SVBRDF
from pocketrefl.validate import load_ground_truth


def _target(work: Path) -> tuple[Path, SVBRDF]:
    from pocketrefl.pipeline import reconstruct
    from pocketrefl.simulate import simulate_capture

    cap, out = work / "capture", work / "svbrdf"
    if not (cap / "capture.json").exists():
        simulate_capture(cap, width=640, height=360, frames=450, target="grid",
                         materials=demo_materials(load_chart()), progress=False)  # fmt: skip
    if not (out / "svbrdf.json").exists():
        reconstruct(cap, out, resolution=256, progress=False)
    return cap, pocketrefl.load(out)


def _cpu() -> float:
    """CPU seconds of this process, all threads (less sensitive to a shared machine's load)."""
    t = os.times()
    return t.user + t.system


def _stats(e: np.ndarray) -> dict[str, float]:
    e = e[np.isfinite(e)]
    return {"mean": float(e.mean()), "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def _ngan(ref, est, a_max, q, keep):
    wc = (q.weights * q.wi[:, 2] ** 2)[keep]
    e2 = np.sum(wc * np.mean((ref[keep] - est[keep]) ** 2, axis=1)) / np.sum(wc)
    return math.sqrt(e2) / a_max


def _against_truth(cap: Path, sv: SVBRDF, fit, per_material: int = 16) -> dict[str, dict]:
    """Per material: mean error vs the truth of the reconstruction and of the glTF fit."""
    gt = load_ground_truth(cap)
    idx = gt.at_texels(sv.resolution, erode=2)
    q = quadrature("coarse")
    c80 = math.cos(math.radians(80))
    masks = {"theta80": (q.wi[:, 2] >= c80) & (q.wo[:, 2] >= c80), "whole": np.ones(len(q), bool)}
    rng = np.random.default_rng(0)
    ry, rx = sv.resolution
    out = {}
    for m, (name, brdf) in enumerate(zip(gt.names, gt.brdfs, strict=True)):
        cand = np.flatnonzero((idx.ravel() == m) & np.isfinite(sv.residual.ravel()))
        if not cand.size:
            continue
        truth = brdf.eval(q.wi, q.wo)
        a_max = pocketrefl.brdf.max_albedo(brdf, resolution="coarse")
        errs = {f"{w}_{k}": [] for w in ("svbrdf", "gltf") for k in masks}
        for p in rng.choice(cand, min(per_material, cand.size), replace=False):
            r, c = divmod(int(p), rx)
            uv = np.tile([(c + 0.5) / rx, (r + 0.5) / ry], (len(q), 1))
            for who, model in (("svbrdf", sv), ("gltf", fit)):
                est = model.eval(uv, q.wi, q.wo)
                for k, keep in masks.items():
                    errs[f"{who}_{k}"].append(_ngan(truth, est, a_max, q, keep))
        out[name] = {k: float(np.mean(v)) for k, v in errs.items()}
    return out


def upsample(sv: SVBRDF, size: int) -> SVBRDF:
    """The SVBRDF resampled bilinearly to size × size (lobe weights too; 8 largest kept)."""
    ry, rx = sv.resolution
    J, k = len(sv.chart.specular), sv.lobe_index.shape[2]
    dense = np.zeros((ry, rx, J), np.float32)
    np.put_along_axis(dense, sv.lobe_index.astype(np.int64), sv.lobe_weight, axis=2)

    def up(a):
        chans = [cv2.resize(np.ascontiguousarray(a[..., i]), (size, size),
                            interpolation=cv2.INTER_LINEAR) for i in range(a.shape[2])]  # fmt: skip
        return np.stack(chans, axis=2)

    w = up(dense)
    top = np.argsort(-w, axis=2)[..., :k]
    wt = np.take_along_axis(w, top, axis=2)
    wt /= np.maximum(wt.sum(axis=2, keepdims=True), 1e-12)
    res = cv2.resize(np.nan_to_num(sv.residual), (size, size), interpolation=cv2.INTER_NEAREST)
    return SVBRDF(sv.size_mm, up(sv.diffuse), up(sv.specular), top.astype(np.int16),
                  wt.astype(np.float32), res.astype(np.float32), sv.chart)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--work", default="benchmarks/.cache/pbr_fit", help="cached capture/SVBRDF")
    ap.add_argument("--json", default=None, help="also write the figures here")
    ap.add_argument("--skip-1024", action="store_true", help="leave out the 1024² timing")
    args = ap.parse_args()
    cap, sv = _target(Path(args.work))
    fit_pbr(upsample(sv, 8))  # warm the JIT (cached on disk after the first run)
    res: dict[str, object] = {"resolution": list(sv.resolution)}
    t, c = time.perf_counter(), _cpu()
    fit = fit_pbr(sv)
    res["fit_256"] = {"seconds": time.perf_counter() - t, "cpu_seconds": _cpu() - c, **fit.info,
                      "fit_error_theta80": _stats(fit.fit_error), "ior": fit.ior,
                      "metallic_fraction": float(np.mean(fit.metallic > 0.5))}  # fmt: skip
    whole = fit_pbr(sv, max_angle_deg=None)
    res["fit_256"]["fit_error_whole"] = _stats(whole.fit_error)
    res["materials"] = _against_truth(cap, sv, fit)
    if not args.skip_1024:
        big = upsample(sv, 1024)
        t, c = time.perf_counter(), _cpu()
        fbig = fit_pbr(big)
        res["fit_1024"] = {"seconds": time.perf_counter() - t, "cpu_seconds": _cpu() - c,
                           **fbig.info, "fit_error_theta80": _stats(fbig.fit_error)}  # fmt: skip
    f = res["fit_256"]
    print(f"glTF fit of a {sv.resolution[0]}x{sv.resolution[1]} reconstruction "
          f"({f['clusters']} lobe clusters): {f['seconds']:.1f} s wall, "
          f"{f['cpu_seconds']:.1f} s CPU; IOR {f['ior']:.3f}, "
          f"{100 * f['metallic_fraction']:.0f} % of the texels metallic > 0.5")  # fmt: skip
    for key, label in (("fit_error_theta80", "θ ≤ 80°"), ("fit_error_whole", "whole")):
        s = f[key]
        print(f"  fit error vs the SVBRDF, {label:8s}: mean {100 * s['mean']:.1f} %, "
              f"p95 {100 * s['p95']:.1f} %, max {100 * s['max']:.1f} %")  # fmt: skip
    print(f"{'material':24s} {'SVBRDF≤80':>10s} {'glTF≤80':>9s} {'SVBRDF':>8s} {'glTF':>8s}")
    for name, e in res["materials"].items():
        print(f"{name:24s} {100 * e['svbrdf_theta80']:9.1f}% {100 * e['gltf_theta80']:8.1f}% "
              f"{100 * e['svbrdf_whole']:7.1f}% {100 * e['gltf_whole']:7.1f}%")  # fmt: skip
    mean = {k: float(np.mean([e[k] for e in res["materials"].values()]))
            for k in next(iter(res["materials"].values()))}  # fmt: skip
    res["materials_mean"] = mean
    print(f"{'mean':24s} {100 * mean['svbrdf_theta80']:9.1f}% {100 * mean['gltf_theta80']:8.1f}% "
          f"{100 * mean['svbrdf_whole']:7.1f}% {100 * mean['gltf_whole']:7.1f}%")  # fmt: skip
    if "fit_1024" in res:
        b = res["fit_1024"]
        print(f"glTF fit at 1024x1024 ({b['clusters']} lobe clusters): {b['seconds']:.1f} s "
              f"wall, {b['cpu_seconds']:.1f} s CPU")  # fmt: skip
    print("(times on a shared machine: 2 cores shared by several jobs)")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
