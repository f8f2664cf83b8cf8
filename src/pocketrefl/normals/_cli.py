"""``pocketrefl normals``: simulate a bumpy two-sweep capture, reconstruct it with its normals."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.progress import console

__all__ = ["normals"]


@click.group()
def normals() -> None:
    """Bumpy surfaces: normal maps from the spherical caps and two sweeps (method.md §7)."""


@normals.command("simulate")
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="Capture folder to write."
)
@click.option(
    "--bumpy",
    "kind",
    type=click.Choice(["embossing", "weave", "hammered"]),
    default="embossing",
    show_default=True,
    help="Height field of the target.",
)
@click.option(
    "--material",
    type=click.Choice(["diffuse", "metallic"]),
    default="diffuse",
    show_default=True,
    help="Material of the target.",
)
@click.option("--width", default=960, show_default=True, help="Image width, pixels.")
@click.option("--height", default=540, show_default=True, help="Image height, pixels.")
@click.option("--frames-per-pass", default=450, show_default=True, help="Frames of each sweep.")
@click.option("--seed", default=0, show_default=True, help="Seed (height field, light, noise).")
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def simulate(out, kind, material, width, height, frames_per_pass, seed, no_progress):
    """Simulate a capture of a bumpy target, a sweep along Y then one along X."""
    from ..simulate.bumpy import simulate_bumpy_capture

    path = simulate_bumpy_capture(
        out,
        kind=kind,
        material=material,
        width=width,
        height=height,
        frames_per_pass=frames_per_pass,
        seed=seed,
        progress=not no_progress,
    )
    console.print(f"capture written to [bold]{path}[/]")


@normals.command("reconstruct")
@click.argument("capture", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="SVBRDF folder to write."
)
@click.option("--resolution", type=int, default=None, help="Rectified map size (longer side).")
@click.option(
    "--no-subsample",
    is_flag=True,
    help="The paper's step 3: each normal is its Eq. 18 cap sample's (no sub-sample step).",
)
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def reconstruct(capture, out, resolution, no_subsample, no_progress):
    """Recover the normal map of a two-sweep capture, then its SVBRDF with the normals known."""
    from ..pipeline import reconstruct as run
    from .stage import recovery_options

    with recovery_options(subsample=not no_subsample):
        result = run(capture, out, resolution=resolution, normals=True, progress=not no_progress)
    console.print(result.timings.table())
    console.print(f"SVBRDF with its normal map written to [bold]{result.path}[/]")
