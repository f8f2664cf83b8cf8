"""Command line of the scale stage: the tiling options of ``reconstruct`` and ``batch``."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import clipped_option, device_option, friendly, neighbourhoods_option
from .._shared.progress import console

__all__ = ["scale_options", "scale_kwargs", "batch"]


def scale_options(fn):
    """Add ``--tile-size``, ``--workers``, ``--scheduler`` and ``--no-resume`` to a command."""
    opts = [
        click.option(
            "--tile-size",
            type=int,
            default=None,
            help="Process the map in tiles of this many texels (a multiple of 8; default: "
            "tiles of 128 when the samples would not fit in 800 MiB). Same maps either way.",
        ),
        click.option(
            "--workers",
            type=int,
            default=None,
            help="Run the tiles on a local Dask cluster of N worker processes.",
        ),
        click.option(
            "--scheduler",
            default=None,
            metavar="ADDRESS",
            help="Run the tiles on the dask.distributed scheduler at ADDRESS "
            "(tcp://host:8786); workers must see the capture and output paths.",
        ),
        click.option(
            "--no-resume",
            is_flag=True,
            help="Start a tiled run afresh instead of finishing an interrupted one.",
        ),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def scale_kwargs(tile_size, workers, scheduler, no_resume) -> dict:
    """The keywords of :func:`pocketrefl.pipeline.reconstruct` from :func:`scale_options`."""
    return {
        "tile_size": tile_size,
        "workers": workers,
        "scheduler": scheduler,
        "resume": not no_resume,
    }


@click.command()
@click.argument("captures", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="Folder of the SVBRDFs."
)
@click.option("--resolution", type=int, default=None, help="Rectified map size (longer side).")
@click.option("-k", "--neighbours", "k", default=8, show_default=True, help="k of Eq. 3.")
@click.option("--search", type=click.Choice(["grid", "full"]), default="grid", show_default=True)
@click.option(
    "--references",
    type=click.Choice(["chart", "local"]),
    default="chart",
    show_default=True,
    help="As `pocketrefl reconstruct --references`.",
)
@clipped_option("drop")
@neighbourhoods_option("drawn")
@device_option
@scale_options
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def batch(
    captures,
    out,
    resolution,
    k,
    search,
    references,
    clipped,
    neighbourhoods,
    device,
    tile_size,
    workers,
    scheduler,
    no_resume,
    no_progress,
):
    """Reconstruct many captures into OUT/<capture name>, skipping those already done."""
    from .batch import batch_reconstruct

    items = batch_reconstruct(
        captures,
        out,
        resolution=resolution,
        k=k,
        search=search,
        references=references,
        clipped=clipped,
        neighbourhoods=neighbourhoods,
        device=device,
        progress=not no_progress,
        **scale_kwargs(tile_size, workers, scheduler, no_resume),
    )
    done = sum(it.status == "done" for it in items)
    console.print(f"{done} reconstructed, {len(items) - done} skipped, into [bold]{out}[/]")
