"""Command line of the capture stage: ``pocketrefl inspect``."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.progress import console

__all__ = ["inspect"]


@click.command()
@click.argument("capture", type=click.Path(path_type=Path))
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="Folder to write."
)
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def inspect(capture: Path, out: Path, no_progress: bool) -> None:
    """Preview a capture (folder, capture.json or video): chart, target and markers found,
    the tiles' sequences over time, and warnings for captures that will reconstruct badly."""
    from .inspect import inspect_capture

    report = inspect_capture(capture, out, progress=not no_progress)
    p = report.passes
    console.print(
        f"{report.n_frames} frames, light-off frame {report.light_off_frame}, "
        f"{len(p)} pass(es): "
        + ", ".join(f"{q['first_frame']}-{q['last_frame']} along {q['light_motion']}" for q in p)
    )
    for w in report.warnings:
        console.print(f"[bold yellow]warning:[/] {w}", soft_wrap=True)
    if not report.warnings:
        console.print("no warnings")
    console.print(f"preview, plots and report written to [bold]{out}[/]")
