"""Render time of a 1024 x 1024 image per light type (warm JIT first), and the viewer's frame time.

    python benchmarks/render.py [SVBRDF_FOLDER] [--size 1024] [--surface plane]
    python benchmarks/render.py [SVBRDF_FOLDER] --viewer [--frames 30]

``--viewer`` serves the SVBRDF, opens the page in headless Chromium (/usr/bin/chromium, software
GL: SwiftShader, no GPU) with a ``size`` × ``size`` canvas and reports the mean time per frame of
a requestAnimationFrame loop (performance.now(); each frame finished by a one-pixel readPixels)
under the point light and under the 16 sky lights.

Without a folder: a synthetic 128 x 128 SVBRDF over the shipped chart, k = 8 lobes per texel
with random weights, a normal map (the worst case: eight lobes everywhere). Times are the best
of ``--repeat`` runs and include the camera rays and the surface intersection.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pocketrefl.chart import load_chart
from pocketrefl.render import Environment, PointLight, TubeLight, render, sky
from pocketrefl.svbrdf import SVBRDF, load


def synthetic(res: int = 128, k: int = 8, seed: int = 0) -> SVBRDF:
    """A random SVBRDF: smooth-ish maps, k random chart lobes per texel, a bumpy normal map."""
    chart = load_chart()
    rng = np.random.default_rng(seed)
    J = len(chart.specular)
    idx = np.argsort(rng.random((res, res, J)), axis=2)[..., :k]
    w = rng.random((res, res, k))
    w /= w.sum(axis=2, keepdims=True)
    n = np.dstack([rng.normal(0, 0.1, (res, res, 2)), np.ones((res, res, 1))])
    return SVBRDF(
        size_mm=np.array([100.0, 100.0]),
        diffuse=(rng.random((res, res, 3)) * 0.5).astype(np.float32),
        specular=(rng.random((res, res, 3)) * 0.2).astype(np.float32),
        lobe_index=idx.astype(np.int16),
        lobe_weight=w.astype(np.float32),
        residual=np.zeros((res, res), np.float32),
        chart=chart,
        normal=(n / np.linalg.norm(n, axis=2, keepdims=True)).astype(np.float32),
    )


def viewer_frame_time(sv: SVBRDF, size: int, frames: int) -> dict[str, float]:
    """Mean ms per frame of the viewer page in headless Chromium, per light mode."""
    import threading

    from pocketrefl.viewer import serve
    from pocketrefl.viewer.browser import headless_context

    server = serve(sv, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    out = {}
    try:
        with headless_context(viewport={"width": size + 400, "height": size + 100}) as ctx:
            page = ctx.new_page()
            page.goto(f"{server.url}?size={size}")
            page.evaluate("window.viewer.ready")
            for mode, name in ((0, "point light"), (1, "16 sky lights")):
                page.evaluate(f"window.viewer.state.lightMode = {mode}")
                page.evaluate("window.viewer.measure(3)")  # warm-up
                out[name] = page.evaluate(f"window.viewer.measure({frames})")
    finally:
        server.shutdown()
        server.server_close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("svbrdf", nargs="?")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--surface", default="plane")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--viewer", action="store_true", help="Time the WebGL viewer instead.")
    ap.add_argument("--frames", type=int, default=30)
    a = ap.parse_args()
    sv = load(a.svbrdf) if a.svbrdf else synthetic()
    if a.viewer:
        print(
            f"viewer, {a.size} x {a.size} canvas, maps {sv.resolution}, "
            f"k = {sv.lobe_index.shape[2]}, headless Chromium, software GL (SwiftShader)"
        )
        print(f"cores: {os.cpu_count()} (shared machine: other jobs may be running)")
        for name, ms in viewer_frame_time(sv, a.size, a.frames).items():
            print(f"{name:<22s} {ms:8.1f} ms / frame")
        return
    lights = {
        "point": PointLight(),
        "tube": TubeLight(),
        f"env ({a.samples} samples)": Environment.from_image(sky(), samples=a.samples),
    }
    print(f"{a.size} x {a.size}, {a.surface}, maps {sv.resolution}, k = {sv.lobe_index.shape[2]}")
    print(f"cores: {os.cpu_count()} (shared machine: other jobs may be running)")
    for name, light in lights.items():
        render(sv, surface=a.surface, light=light, width=16, height=16)  # JIT warm-up
        best = np.inf
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            render(sv, surface=a.surface, light=light, width=a.size, height=a.size)
            best = min(best, time.perf_counter() - t0)
        print(f"{name:<22s} {best:8.2f} s")


if __name__ == "__main__":
    main()
