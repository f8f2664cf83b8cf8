"""Bumpy surfaces (method.md §7): normal error and BRDF error with and without the extension.

Simulates two-sweep captures (a sweep along Y, then one along X) of bumpy targets beside the
chart with caps (``pocketrefl.simulate.bumpy``), recovers their normal maps and SVBRDFs with
``reconstruct(..., normals=True)`` and reports, per target:

* the angular error of the recovered normals against the ground-truth normal map (box-averaged
  to the map's resolution), median and 95th percentile over the texels (a 2-texel border left
  out), with the same figures for a flat map (every normal +z);
* the BRDF error of the SVBRDF with the extension (normals recovered, step 6) and without it
  (the plain method on the Y sweep, flat normals): per texel the cosine-weighted relative RMS
  difference of ``eval`` against the true SVBRDF (normal map applied) over 256 random (light,
  view) pairs of the geometric frame within 60° of its normal; median and 95th percentile;
* the time of the normal-recovery stage (cap sampling, normals, step 6 normalization) on a
  256 × 256 map of the metallic target (every texel refined), against the paper's ~4 hours
  for its bumpy example (on 8 cores, including its reconstruction).

Ran on a shared 2-core machine: timings are wall-clock under load.

    python benchmarks/normals.py [--quick] [--json FILE] [--work DIR (captures kept, reused)]
        [--pictures DIR (true | recovered | error PNG per target)]
        [--no-subsample (the paper's step 3: no sub-sample step after Eq. 18)]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from pocketrefl.normals.stage import recovery_options
from pocketrefl.pipeline import reconstruct
from pocketrefl.simulate.bumpy import simulate_bumpy_capture
from pocketrefl.svbrdf import load

CASES = [
    ("hammered", "metallic"),
    ("weave", "diffuse"),
    ("embossing", "diffuse"),
    ("weave", "metallic"),
]
QUICK_CASES = [("hammered", "metallic"), ("weave", "diffuse")]


def angular_errors(n, truth, border: int = 2):
    """Angles (degrees) between two (R, R, 3) normal maps, a border left out."""
    c = np.clip(np.sum(np.asarray(n, float) * truth, axis=-1), -1.0, 1.0)
    e = np.degrees(np.arccos(c))
    return e[border:-border, border:-border] if border else e


def truth_at(gt_normal, res: int):
    """The ground-truth normal map box-averaged to ``res`` × ``res`` (renormalized)."""
    r = gt_normal.shape[0]
    if r % res:
        raise SystemExit(f"the ground truth ({r}) is not a multiple of the resolution ({res})")
    g = gt_normal.reshape(res, r // res, res, r // res, 3).mean(axis=(1, 3))
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def _directions(n: int, max_deg: float, rng):
    ct = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    st = np.sqrt(1 - ct**2)
    return np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=1)


def brdf_errors(est, truth, *, pairs: int = 256, max_deg: float = 60.0, seed: int = 0):
    """Per-texel cosine-weighted relative RMS of ``est.eval`` against ``truth.eval``."""
    rng = np.random.default_rng(seed)
    wi = _directions(pairs, max_deg, rng)
    wo = _directions(pairs, max_deg, rng)
    ry, rx = est.resolution
    uv = np.stack(
        np.meshgrid((np.arange(rx) + 0.5) / rx, (np.arange(ry) + 0.5) / ry), axis=-1
    ).reshape(-1, 2)
    num = np.zeros(len(uv))
    den = np.zeros(len(uv))
    for k in range(pairs):
        a = np.repeat(wi[k : k + 1], len(uv), axis=0)
        b = np.repeat(wo[k : k + 1], len(uv), axis=0)
        t = truth.eval(uv, a, b)
        d = est.eval(uv, a, b) - t
        num += (d**2).sum(axis=1) * wi[k, 2]
        den += (t**2).sum(axis=1) * wi[k, 2]
    return np.sqrt(num / np.maximum(den, 1e-30)).reshape(ry, rx)[2:-2, 2:-2]


#: Angle (degrees) shown white-hot in the error panel of :func:`normal_picture`.
PICTURE_MAX_DEG = 10.0


def normal_picture(path: Path, est, truth, title: str, scale: int = 2) -> None:
    """PNG of three panels: true normal map | recovered | angular error (0 to 10 deg).

    The normal panels show the tilt, (n_x, n_y) as red and green about mid-grey, stretched so
    the true map's 99th-percentile tilt reaches 0.45 of the range (bumps of a few degrees
    would be invisible as (n + 1) / 2); the error panel uses the inferno colour map, black
    0 deg, white ``PICTURE_MAX_DEG``.
    """
    import cv2

    from pocketrefl.svbrdf.images import write_png

    gain = 0.45 / max(float(np.percentile(np.abs(truth[..., :2]), 99)), 1e-6)

    def rgb(n):
        n = np.asarray(n, float)
        img = np.full(n.shape, 0.5)
        img[..., :2] = 0.5 + gain * n[..., :2]
        return np.clip(img * 255, 0, 255).astype(np.uint8)

    err = angular_errors(est, truth, border=0)
    e8 = np.clip(err / PICTURE_MAX_DEG * 255, 0, 255).astype(np.uint8)
    heat = cv2.cvtColor(cv2.applyColorMap(e8, cv2.COLORMAP_INFERNO), cv2.COLOR_BGR2RGB)
    gap = np.full((truth.shape[0], 4, 3), 255, np.uint8)
    row = np.concatenate([rgb(truth), gap, rgb(est), gap, heat], axis=1)
    row = np.repeat(np.repeat(row, scale, axis=0), scale, axis=1)
    w = (row.shape[1] - 8 * scale) // 3
    labels = ("true tilt", "recovered tilt", f"error, 0-{PICTURE_MAX_DEG:g} deg")
    band = np.full((46, row.shape[1], 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(band, title, (4, 17), font, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
    for k, label in enumerate(labels):
        x = k * (w + 4 * scale) + 4
        cv2.putText(band, label, (x, 39), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    write_png(path, np.concatenate([band, row], axis=0))


def y_only(capture: Path) -> Path:
    """A capture.json beside ``capture``'s naming only its Y sweep (the plain method)."""
    doc = json.loads((capture / "capture.json").read_text())
    doc["passes"] = [p for p in doc["passes"] if p["light_motion"] == "y"]
    path = capture / "capture-y.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def stats(e) -> dict[str, float]:
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95))}


def _capture_name(kind: str, material: str, args) -> str:
    """The cached capture's folder: target, size and seed (``--work`` reuses it only for them)."""
    w, h, f = args.size
    return f"{kind}-{material}-{w}x{h}x{f}-seed{args.seed}"


def run_case(kind, material, args, work: Path) -> dict:
    cap = work / _capture_name(kind, material, args)
    t0 = time.perf_counter()
    if not (cap / "capture.json").is_file():
        simulate_bumpy_capture(
            cap,
            kind=kind,
            material=material,
            width=args.size[0],
            height=args.size[1],
            frames_per_pass=args.size[2],
            seed=args.seed,
            progress=False,
        )
    t_sim = time.perf_counter() - t0
    gt = load(cap / "ground_truth" / "target_svbrdf")
    g = truth_at(gt.normal, args.resolution)
    with_n = reconstruct(cap, None, resolution=args.resolution, normals=True, progress=False)
    plain = reconstruct(y_only(cap), None, resolution=args.resolution, progress=False)
    # the ground truth at the estimate's resolution (nearest texel: the maps are uniform)
    from pocketrefl.simulate.bumpy import bumpy_target

    truth = bumpy_target(kind, material, seed=args.seed, resolution=args.resolution)
    truth.normal = g.astype(np.float32)
    out = {
        "kind": kind,
        "material": material,
        "normal_error_deg": stats(angular_errors(with_n.svbrdf.normal, g)),
        "flat_normal_error_deg": stats(angular_errors(np.broadcast_to([0, 0, 1.0], g.shape), g)),
        "brdf_error_with_normals": stats(brdf_errors(with_n.svbrdf, truth)),
        "brdf_error_without": stats(brdf_errors(plain.svbrdf, truth)),
        "timings_s": with_n.timings.as_dict()["stages_s"],
        "simulate_s": t_sim,
    }
    if args.pictures:
        args.pictures.mkdir(parents=True, exist_ok=True)
        ne = out["normal_error_deg"]
        normal_picture(
            args.pictures / f"normals_{kind}_{material}.png",
            with_n.svbrdf.normal,
            g,
            f"{kind} {material}: median {ne['median']:.2f}, p95 {ne['p95']:.2f} deg",
        )
    return out


def stage_time(cap: Path, resolution: int) -> dict[str, float]:
    """Seconds of the normal-recovery stages of ``reconstruct(normals=True)`` at ``resolution``."""
    st = reconstruct(cap, None, resolution=resolution, normals=True, progress=False)
    return {
        k: v
        for k, v in st.timings.as_dict()["stages_s"].items()
        if k in ("caps", "normals", "normalize")
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="2 targets, 480 x 270, 150 + 150 frames")
    ap.add_argument("--size", type=int, nargs=3, default=None, help="width height frames/pass")
    ap.add_argument("--resolution", type=int, default=None)
    ap.add_argument("--stage-resolution", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", type=Path, default=None, help="keep the captures here (reused)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--pictures", type=Path, default=None, help="write true | recovered | error PNGs here"
    )
    ap.add_argument(
        "--no-subsample", action="store_true", help="the paper's step 3 (no sub-sample step)"
    )
    args = ap.parse_args()
    with recovery_options(subsample=not args.no_subsample):
        run(args)


def run(args) -> None:
    """Every case, the stage time, the summary (printed, and written to ``--json``)."""
    if args.size is None:
        args.size = [480, 270, 150] if args.quick else [640, 360, 300]
    if args.resolution is None:
        args.resolution = 64 if args.quick else 128
    if args.work is None:
        tmp = tempfile.TemporaryDirectory()
        args.work = Path(tmp.name)
    args.work.mkdir(parents=True, exist_ok=True)
    cases = QUICK_CASES if args.quick else CASES
    results = []
    for kind, material in cases:
        r = run_case(kind, material, args, args.work)
        results.append(r)
        ne, b1, b0 = r["normal_error_deg"], r["brdf_error_with_normals"], r["brdf_error_without"]
        print(
            f"{kind:9s} {material:8s} normals median {ne['median']:.2f} p95 {ne['p95']:.2f} deg "
            f"(flat {r['flat_normal_error_deg']['median']:.2f} / "
            f"{r['flat_normal_error_deg']['p95']:.2f}); BRDF error median with "
            f"{100 * b1['median']:.1f} % / without {100 * b0['median']:.1f} %",
            flush=True,
        )
        if (kind, material) == ("hammered", "metallic"):  # every texel refined: the slowest
            stage = stage_time(
                args.work / _capture_name(kind, material, args), args.stage_resolution
            )
            stage_s = float(sum(stage.values()))
            print(
                f"normal-recovery stage at {args.stage_resolution}^2: {stage_s:.1f} s {stage} "
                "(paper: ~4 h for its bumpy example)",
                flush=True,
            )
    ne_all = np.array(
        [[r["normal_error_deg"]["median"], r["normal_error_deg"]["p95"]] for r in results]
    )
    summary = {
        "benchmark": "normals",
        "machine": "shared 2-core development machine (wall-clock under load)",
        "size": args.size,
        "resolution": args.resolution,
        "median_deg": float(ne_all[:, 0].max()),
        "p95_deg": float(ne_all[:, 1].max()),
        "note": "median_deg / p95_deg: the worst over the targets",
        "cases": results,
        "stage_resolution": args.stage_resolution,
        "stage_s": stage_s,
        "stage_timings_s": stage,
        "paper_bumpy_example_s": 4 * 3600,
        "subsample": not args.no_subsample,
    }
    print(
        f"worst over the targets: median {summary['median_deg']:.2f} deg, "
        f"p95 {summary['p95_deg']:.2f} deg"
    )
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
