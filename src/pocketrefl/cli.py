"""The ``pocketrefl`` command-line program: thin wrappers over the public API."""

from __future__ import annotations

from pathlib import Path

import click

from ._shared.cli import clipped_option, device_option, exposure_option, neighbourhoods_option
from ._shared.cli import friendly as _friendly
from ._shared.progress import console
from .scale._cli import scale_kwargs, scale_options


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="pocketrefl")
def main() -> None:
    """Pocket reflectometry: a spatially varying BRDF from a hand-held linear-light sweep.

    The method of Ren, Wang, Snyder, Tong, Guo, "Pocket Reflectometry", SIGGRAPH 2011.
    """


@main.command()
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=Path("demo-out"),
    show_default=True,
    help="Folder for the capture, the SVBRDF and the pictures.",
)
@click.option("--seed", default=0, show_default=True, help="Seed of the simulated capture.")
@click.option(
    "--quick", is_flag=True, help="A small capture (for smoke tests): 640x360, 450 frames."
)
@click.option("--resolution", type=int, default=None, help="Rectified map size (default 128).")
@click.option(
    "--references",
    type=click.Choice(["local", "chart"]),
    default="local",
    show_default=True,
    help="'local': the chart's references rendered at every texel with the camera and light "
    "estimated from the capture; 'chart': the paper's DTW-aligned tile responses.",
)
@clipped_option("bound")
@neighbourhoods_option("cover")
@exposure_option
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@_friendly
def demo(
    out: Path,
    seed: int,
    quick: bool,
    resolution: int | None,
    references: str,
    clipped: str,
    neighbourhoods: str,
    exposure_ev: float,
    no_progress: bool,
) -> None:
    """Simulate a capture of materials not on the chart, reconstruct it, report the error."""
    from .demo import run_demo

    run_demo(
        out,
        seed=seed,
        quick=quick,
        resolution=resolution,
        references=references,
        clipped=clipped,
        neighbourhoods=neighbourhoods,
        exposure_ev=exposure_ev,
        progress=not no_progress,
    )


@main.command()
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="Capture folder to write."
)
@click.option("--width", default=1280, show_default=True, help="Image width, pixels.")
@click.option("--height", default=720, show_default=True, help="Image height, pixels.")
@click.option("--frames", default=900, show_default=True, help="Frames of the light sweep.")
@click.option("--seed", default=0, show_default=True, help="Seed (light path, noise, texture).")
@click.option(
    "--target",
    default="procedural",
    show_default=True,
    help="Target SVBRDF: 'procedural' (a texture of database materials), 'grid' "
    "(tiles of database materials) or the path of an SVBRDF folder.",
)
@click.option(
    "--materials", default=None, help="Comma-separated database material names for the target."
)
@click.option(
    "--chart",
    type=click.Path(path_type=Path),
    default=None,
    help="chart.json to simulate (default: the shipped chart).",
)
@exposure_option
@click.option("--video", is_flag=True, help="Also encode capture.mp4 (H.264) with PyAV.")
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@_friendly
def simulate(
    out, width, height, frames, seed, target, materials, chart, exposure_ev, video, no_progress
):
    """Simulate a capture: LDR frames of the target and chart under a hand-carried tube light."""
    from .chart import load_chart
    from .simulate import simulate_capture
    from .simulate.sensor import Sensor

    mats = None
    if materials:
        from .brdf import get_material

        mats = [get_material(n.strip()) for n in materials.split(",") if n.strip()]
    path = simulate_capture(
        out,
        width=width,
        height=height,
        frames=frames,
        seed=seed,
        target=target,
        materials=mats,
        chart=load_chart(chart) if chart else None,
        sensor=Sensor(exposure_compensation=exposure_ev),
        video=video,
        progress=not no_progress,
    )
    console.print(f"capture written to [bold]{path}[/]")


@main.command()
@click.argument("capture", type=click.Path(path_type=Path))
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="SVBRDF folder to write."
)
@click.option(
    "--resolution",
    type=int,
    default=None,
    help="Rectified map size along the longer side (default: native sampling).",
)
@click.option(
    "-k",
    "--neighbours",
    "k",
    default=8,
    show_default=True,
    help="References per local neighbourhood (k of Eq. 3).",
)
@click.option("--no-align", is_flag=True, help="Skip DTW alignment (the paper's Fig. 10 ablation).")
@click.option("--no-repair", is_flag=True, help="Skip the Gaussian repair of clipped samples.")
@click.option(
    "--search",
    type=click.Choice(["grid", "full"]),
    default="grid",
    show_default=True,
    help="DTW search: 'full' searches every texel (the paper); 'grid' searches a band about "
    "the neighbouring texels' warps, in full where that band binds.",
)
@click.option(
    "--references",
    type=click.Choice(["chart", "local"]),
    default="chart",
    show_default=True,
    help="'chart': the chart tiles' DTW-aligned responses (the paper); 'local': the chart's "
    "references rendered at every texel with the camera and light path estimated from the "
    "capture (more accurate under a local light and view; falls back to 'chart' where the "
    "estimate is unreliable).",
)
@clipped_option("drop")
@neighbourhoods_option("drawn")
@device_option
@scale_options
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@_friendly
def reconstruct(
    capture,
    out,
    resolution,
    k,
    no_align,
    no_repair,
    search,
    references,
    clipped,
    neighbourhoods,
    device,
    no_progress,
    **scale,
):
    """Reconstruct an SVBRDF from a capture folder (capture.json, formats.md) or a video
    (the chart and the target found from their markers; docs/capture.md)."""
    from .pipeline import reconstruct as run

    result = run(
        capture,
        out,
        resolution=resolution,
        k=k,
        align=not no_align,
        repair=not no_repair,
        search=search,
        references=references,
        clipped=clipped,
        neighbourhoods=neighbourhoods,
        device=device,
        progress=not no_progress,
        **scale_kwargs(**scale),
    )
    console.print(result.timings.table())
    console.print(f"SVBRDF written to [bold]{result.path}[/]")


# Commands that live beside their stage (one line each; keep them sorted).
from .capture._cli import inspect  # noqa: E402

main.add_command(inspect)
from .chart._cli import chart  # noqa: E402

main.add_command(chart)
from .export._cli import export  # noqa: E402

main.add_command(export)
from .normals._cli import normals  # noqa: E402

main.add_command(normals)
from .render._cli import render_cmd  # noqa: E402

main.add_command(render_cmd)
from .report._cli import report  # noqa: E402

main.add_command(report)
from .scale._cli import batch  # noqa: E402

main.add_command(batch)
from .validate._cli import validate  # noqa: E402

main.add_command(validate)
from .viewer._cli import view  # noqa: E402

main.add_command(view)

if __name__ == "__main__":  # pragma: no cover
    main()
