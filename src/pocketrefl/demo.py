"""``pocketrefl demo``: simulate a capture, reconstruct it, measure the error, draw pictures.

The target is a procedural texture of database materials that are **not** on the chart, so the
reconstruction has to interpolate between the chart's references, as with a real sample.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
from rich.table import Table

from ._shared.io import write_json_atomic
from ._shared.progress import Timings, console
from .brdf import get_material
from .chart import load_chart

__all__ = ["DEMO_MATERIALS", "demo_materials", "run_demo"]

#: Candidate target materials, one or two per family; those on the chart are skipped.
DEMO_MATERIALS = (
    "blue-acrylic",
    "brass",
    "red-metallic-paint",
    "yellow-phenolic",
    "white-paint",
    "blue-rubber",
    "colonial-maple-223",
    "silver-metallic-paint",
    "green-plastic",
    "steel",
    "delrin",
    "pearl-paint",
)


def demo_materials(chart=None, n: int = 8):
    """The first ``n`` of :data:`DEMO_MATERIALS` that are not on the chart."""
    chart = chart or load_chart()
    on_chart = set(chart.names)
    mats = [get_material(m) for m in DEMO_MATERIALS if m not in on_chart]
    return mats[:n]


def run_demo(
    out: str | os.PathLike[str] = "demo-out",
    *,
    seed: int = 0,
    quick: bool = False,
    resolution: int | None = None,
    progress: bool = True,
    capture_size: tuple[int, int, int] | None = None,
    references: str = "local",
    clipped: str = "bound",
    neighbourhoods: str = "cover",
    exposure_ev: float = 0.0,
) -> dict:
    """Run the whole demo and return its summary (also written to ``out/summary.json``).

    ``references``: ``"local"`` (default; the chart's references rendered at every texel with
    the camera and light path estimated from the capture) or ``"chart"`` (the paper's
    DTW-aligned tile responses); see :func:`pocketrefl.pipeline.reconstruct_samples`.
    ``clipped``: ``"bound"`` (default; clipped samples are lower bounds on the fit) or
    ``"drop"`` (left out, the paper); see :func:`pocketrefl.pipeline.reconstruct`.
    ``neighbourhoods``: ``"cover"`` (default; every reference of the chart in some candidate
    neighbourhood) or ``"drawn"`` (the paper's); see :func:`pocketrefl.pipeline.reconstruct`.

    ``exposure_ev``: the simulated camera's exposure compensation in stops
    (:class:`pocketrefl.simulate.Sensor`; the capture guide's is -1, the default 0).

    ``capture_size`` = (width, height, frames) overrides the capture's size (default
    1280 × 720 × 900, or 640 × 360 × 450 with ``quick``); the tests use a tiny one.
    """
    from .pipeline import reconstruct
    from .render import render_map, side_by_side
    from .simulate import Sensor, simulate_capture
    from .svbrdf.images import write_png
    from .validate import load_ground_truth, material_errors
    from .validate.errors import observed_errors

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    chart = load_chart()
    mats = demo_materials(chart)
    w, h, frames = capture_size or ((640, 360, 450) if quick else (1280, 720, 900))
    res = resolution or (64 if quick else 128)
    timings = Timings()
    console.print(
        f"[bold]1/3 simulate[/] {w}x{h}, {frames} frames, target of "
        f"{len(mats)} materials not on the chart: {', '.join(m.name for m in mats)}"
    )
    with timings.stage("simulate", frames, "frames"):
        cap = simulate_capture(
            out / "capture",
            width=w,
            height=h,
            frames=frames,
            seed=seed,
            target="procedural",
            materials=mats,
            sensor=Sensor(exposure_compensation=exposure_ev),
            progress=progress,
        )
    console.print(
        f"[bold]2/3 reconstruct[/] at {res}x{res} texels, {references} references, "
        f"clipped samples: {clipped}, neighbourhoods: {neighbourhoods}"
    )
    t0 = time.perf_counter()
    result = reconstruct(
        cap,
        out / "svbrdf",
        resolution=res,
        references=references,
        clipped=clipped,
        neighbourhoods=neighbourhoods,
        progress=progress,
    )
    ran = result.diagnostics.get("references", "chart")
    timings.stages["reconstruct"] = time.perf_counter() - t0
    timings.items["reconstruct"] = (res * res, "px")
    console.print(result.timings.table("reconstruction: time per stage"))
    console.print("[bold]3/3 evaluate[/] against the simulator's ground truth")
    with timings.stage("evaluate"):
        gt = load_ground_truth(cap)
        errs = material_errors(result.svbrdf, gt)
        errs80 = {e.name: e.mean for e in material_errors(result.svbrdf, gt, max_angle_deg=80)}
        errs_obs = observed_errors(result.svbrdf, gt, cap)
        packed = gt.packed()
        idx_full = gt.at_texels(result.svbrdf.resolution, erode=0)

        from .brdf._kernels import PART_FULL, eval_packed_indexed

        def truth(uv, wi, wo):
            return eval_packed_indexed(packed, idx_full.ravel().astype(np.int64), wi, wo, PART_FULL)

        size = result.svbrdf.size_mm
        img_t = render_map(truth, size, result.svbrdf.resolution)
        img_e = render_map(result.svbrdf.eval, size, result.svbrdf.resolution)
        write_png(out / "side_by_side.png", side_by_side(img_t, img_e))
    table = Table(
        title="error per material, Ngan et al. 2005 metric (%): whole hemisphere, θ ≤ 80°, "
        "over the directions the capture observed",
        title_justify="left",
    )
    table.add_column("material", no_wrap=True)
    for col in ("texels", "whole", "θ≤80°", "observed", "d true/est", "s true/est"):
        table.add_column(col, justify="right", no_wrap=True)
    for e in errs:
        table.add_row(
            e.name,
            str(e.texels),
            f"{100 * e.mean:.1f}",
            f"{100 * errs80[e.name]:.1f}",
            f"{100 * errs_obs.get(e.name, np.nan):.1f}",
            f"{e.diffuse_true.mean():.3f}/{e.diffuse_est.mean():.3f}",
            f"{e.specular_true.mean():.3f}/{e.specular_est.mean():.3f}",
        )
    width = console.width
    console.width = max(width, 110)  # a non-terminal reports 80: keep the table readable
    console.print(table)
    console.width = width
    means = np.array([e.mean for e in errs])

    def _part(d):
        v = np.array(list(d.values()))
        return {"mean": float(v.mean()), "worst": float(v.max()), "materials": d}

    summary = {
        "materials": {
            e.name: {
                "mean": e.mean,
                "median": e.median,
                "p95": e.p95,
                "of_mean": e.of_mean,
                "theta80": errs80[e.name],
                "observed": errs_obs.get(e.name),
                "texels": e.texels,
                "diffuse_true": e.diffuse_true.tolist(),
                "diffuse_est": e.diffuse_est.tolist(),
                "specular_true": e.specular_true.tolist(),
                "specular_est": e.specular_est.tolist(),
            }
            for e in errs
        },
        "mean_error": float(means.mean()),
        "worst_error": float(means.max()),
        "theta80": _part(errs80),
        "observed": _part(errs_obs),
        "capture": {
            "width": w,
            "height": h,
            "frames": frames,
            "seed": seed,
            "exposure_ev": exposure_ev,
        },
        "resolution": res,
        "reference": result.reference,
        "references": ran,
        "clipped": clipped,
        "neighbourhoods": neighbourhoods,
        "timings": {"demo": timings.as_dict(), "reconstruct": result.timings.as_dict()},
    }
    write_json_atomic(out / "summary.json", summary)
    console.print(timings.table("demo: time per stage"))
    console.print(f"maps in {out / 'svbrdf'}, picture {out / 'side_by_side.png'}")
    console.print(f"references: {ran}" + (" (fallback)" if ran != references else ""))
    for label, part in (
        ("over the observed directions", summary["observed"]),
        ("over θ_i, θ_o ≤ 80°", summary["theta80"]),
    ):
        console.print(
            f"{label}: mean error {100 * part['mean']:.1f} %, worst {100 * part['worst']:.1f} %"
        )
    console.print("whole hemisphere (Ngan et al. 2005 metric):")
    print(f"mean error {100 * means.mean():.1f} %, worst {100 * means.max():.1f} %", flush=True)
    return summary
