"""Video vs PNG frames, end to end: the error of the three input paths of one capture.

The quick demo's capture (640 x 360 x 450, the demo's 8 materials not on the chart, the
shipped chart with its markers) is simulated once with ``video=True`` and reconstructed at
64 x 64 three ways:

* ``png``: the PNG frames with the true corners (``capture.json``);
* ``h264``: the H.264 video (crf 12) with the true corners (``capture-video.json``);
* ``bare``: ``capture.mp4`` alone beside ``chart.json``: markers, light-off frame and passes
  found from the video (:func:`pocketrefl.capture.autodetect.resolve_capture`).

Per path: the mean and worst over the materials of the Ngan et al. error over the directions
the capture observed (the demo's "observed" figure) and over theta <= 80 deg, and each one's
ratio to the PNG path (issue 6 asks for the video within 1.5x of the PNG frames).

    python benchmarks/video_path.py [--json FILE] [--work DIR (capture kept, reused)]
        [--size 640x360x450] [--resolution 64] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from pocketrefl.demo import demo_materials
from pocketrefl.pipeline import reconstruct
from pocketrefl.simulate import simulate_capture
from pocketrefl.validate import load_ground_truth, material_errors
from pocketrefl.validate.errors import observed_errors


def _capture(work: Path, size: tuple[int, int, int], seed: int) -> Path:
    cap = work / f"capture-{size[0]}x{size[1]}x{size[2]}-seed{seed}"
    if not (cap / "capture-video.json").is_file():
        w, h, frames = size
        simulate_capture(
            cap,
            width=w,
            height=h,
            frames=frames,
            seed=seed,
            target="procedural",
            materials=demo_materials(),
            video=True,
            progress=False,
        )
    bare = work / f"bare-{cap.name}"
    if not (bare / "capture.mp4").is_file():
        bare.mkdir(parents=True, exist_ok=True)
        shutil.copy(cap / "chart.json", bare)
        shutil.copy(cap / "capture.mp4", bare)
    return cap


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--work", type=Path, help="keep the capture here (reused)")
    ap.add_argument("--size", default="640x360x450", help="WxHxFRAMES")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    work = args.work or Path(tempfile.mkdtemp(prefix="pocketrefl-video-"))
    t0 = time.perf_counter()
    cap = _capture(work, size, args.seed)
    sim_s = time.perf_counter() - t0
    gt = load_ground_truth(cap)
    inputs = {
        "png": cap / "capture.json",
        "h264": cap / "capture-video.json",
        "bare": work / f"bare-{cap.name}" / "capture.mp4",
    }
    out: dict = {"capture": str(cap), "simulate_s": round(sim_s, 1), "paths": {}}
    for name, src in inputs.items():
        t = time.perf_counter()
        r = reconstruct(src, None, resolution=args.resolution, progress=False)
        obs = np.array(list(observed_errors(r.svbrdf, gt, cap).values()))
        e80 = np.array([e.mean for e in material_errors(r.svbrdf, gt, max_angle_deg=80)])
        out["paths"][name] = {
            "observed_mean": float(obs.mean()),
            "observed_worst": float(obs.max()),
            "theta80_mean": float(e80.mean()),
            "theta80_worst": float(e80.max()),
            "seconds": round(time.perf_counter() - t, 1),
        }
    png = out["paths"]["png"]
    for p in out["paths"].values():
        p["observed_ratio"] = p["observed_mean"] / png["observed_mean"]
        p["theta80_ratio"] = p["theta80_mean"] / png["theta80_mean"]
    print("input   observed mean / worst   ratio   theta<=80 mean / worst   ratio")
    for name, p in out["paths"].items():
        print(
            f"{name:6s} {100 * p['observed_mean']:9.1f} % / {100 * p['observed_worst']:5.1f} %"
            f" {p['observed_ratio']:6.2f} {100 * p['theta80_mean']:8.1f} % /"
            f" {100 * p['theta80_worst']:5.1f} % {p['theta80_ratio']:6.2f}"
        )
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
