"""``pocketrefl validate``: the paper's validation protocol (§8) as a benchmark."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly


@click.command()
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=Path("validation-out"),
    show_default=True,
    help="Folder for the captures and reconstructions (cached: a rerun resumes), "
    "validation.json and the plots.",
)
@click.option(
    "--quick", is_flag=True, help="Smoke version (320x180, 240 frames, 17 materials): minutes."
)
@click.option(
    "--parts",
    default="main,ablations,exposure,locality,robustness,holdout,designed",
    show_default=True,
    help="Comma-separated parts of the full protocol to run.",
)
@click.option(
    "--variants",
    default=None,
    help="Comma-separated variants to keep in every case (e.g. paper,local+bound) "
    "[default: each case's own].",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(path_type=Path),
    default=None,
    help="Also write the figures' JSON here.",
)
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def validate(
    out: Path,
    quick: bool,
    parts: str,
    variants: str | None,
    json_path: Path | None,
    no_progress: bool,
) -> None:
    """Simulate the paper's validation target, reconstruct it, measure every material's error.

    Every database material as a tile of a 10 cm target beside the chart, the default camera
    and light, LDR frames with noise, auto-exposure and clipping; errors with the metric of
    Ngan et al. 2005 over the whole hemisphere and over the directions the capture observed;
    ablations, locality and robustness sweeps, a hold-out chart.
    """
    from .protocol import run_validation

    keep = None if variants is None else [v.strip() for v in variants.split(",") if v.strip()]
    run_validation(
        out,
        quick=quick,
        parts=[p.strip() for p in parts.split(",") if p.strip()],
        variants=keep,
        progress=not no_progress,
        json_path=json_path,
    )
