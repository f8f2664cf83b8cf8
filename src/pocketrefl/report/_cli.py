"""``pocketrefl report``: one self-contained HTML page about an SVBRDF folder."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.progress import console


@click.command("report")
@click.argument("svbrdf", type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(path_type=Path), required=True, help="HTML file.")
@click.option(
    "--capture",
    type=click.Path(path_type=Path),
    default=None,
    help="Simulated capture folder for the ground-truth errors (default: svbrdf.json's).",
)
@friendly
def report(svbrdf: Path, out: Path, capture: Path | None) -> None:
    """Maps, alignment, residuals, neighbourhoods, timings and (simulated) errors in one page."""
    from .page import write_report

    path = write_report(svbrdf, out, capture=capture)
    console.print(f"report written to [bold]{path}[/]")
