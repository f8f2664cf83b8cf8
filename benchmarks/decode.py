"""Video decoding throughput: frames per second and peak memory of reading a capture's video.

The floor of a video run: the pipeline cannot beat decoding the frames once. Reads the video
with pocketrefl's own reader (PyAV, frames upright as RGB arrays, in decoding order).

    python benchmarks/decode.py VIDEO [--json FILE]

Make a video with ``pocketrefl simulate --video -o CAP`` (CAP/capture.mp4).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

from pocketrefl.capture.frames import VideoFrames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("video")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    src = VideoFrames(args.video)
    t0 = time.perf_counter()
    n = 0
    shape = None
    for _, rgb in src:
        n += 1
        shape = rgb.shape
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {
        "video": args.video,
        "frames": n,
        "shape": list(shape or ()),
        "bits": src.bits,
        "seconds": dt,
        "fps": n / dt,
        "peak_mem_mb": peak,
    }
    print(
        f"{n} frames {shape} ({src.bits}-bit) in {dt:.1f} s: {n / dt:.1f} frames/s, "
        f"peak {peak:.0f} MB"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
