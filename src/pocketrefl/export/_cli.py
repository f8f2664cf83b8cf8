"""``pocketrefl export``: the SVBRDF as a standard PBR material (glTF, MaterialX, textures)."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.progress import console
from ..brdf.metrics import RESOLUTIONS
from .bundle import TARGETS


@click.command("export")
@click.argument("svbrdf", type=click.Path(path_type=Path))
@click.option(
    "--to", "to", type=click.Choice(TARGETS), required=True, help="What to write (docs/export.md)."
)
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True, help="Folder to write."
)
@click.option("--name", default=None, help="Base name of the files (default: the folder's name).")
@click.option(
    "--bits", type=click.Choice(["8", "16"]), default="16", show_default=True,
    help="PNG bit depth of the texture set (the .glb always holds 8-bit PNGs).",
)  # fmt: skip
@click.option(
    "--quadrature", type=click.Choice(list(RESOLUTIONS)), default="coarse", show_default=True,
    help="Direction-pair quadrature of the fit's error integral.",
)  # fmt: skip
@click.option(
    "--max-angle", type=click.FloatRange(0, 90, min_open=True), default=80.0, show_default=True,
    help="Fit over light and view directions within this angle of the normal (90: all).",
)  # fmt: skip
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def export(svbrdf, to, out, name, bits, quadrature, max_angle, no_progress):
    """Fit glTF PBR parameters to every texel of SVBRDF and write them as a glTF, MaterialX or
    texture-set folder, with the per-texel fit error (what the standard model loses)."""
    import json

    from .bundle import export as run

    path = run(
        svbrdf, to, out, name=name, bits=int(bits), quadrature=quadrature,
        max_angle_deg=None if max_angle >= 90 else max_angle, progress=not no_progress,
    )  # fmt: skip
    s = json.loads((path / "pbr_fit.json").read_text())["summary"]
    pct = {k: 100 * (s[f"fit_error_{k}"] or float("nan")) for k in ("mean", "p95", "max")}
    console.print(
        f"PBR fit error (θ ≤ {max_angle:g}°): mean {pct['mean']:.1f} %, p95 {pct['p95']:.1f} %, "
        f"max {pct['max']:.1f} % over {s['texels']} texels, {s['time_s']:.1f} s"
    )
    console.print(f"{to} written to [bold]{path}[/]")
