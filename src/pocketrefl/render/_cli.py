"""``pocketrefl render``: a picture of a reconstructed SVBRDF on a surface under a light."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.errors import InputError
from .._shared.progress import console, progress_bar
from .scene import MAPPINGS, SURFACES

LIGHTS = ("point", "tube", "env")


def _vec3(value: str | None, name: str):
    if value is None:
        return None
    try:
        v = tuple(float(x) for x in value.split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        raise InputError(f"{name} must be three comma-separated numbers", value=value)
    return v


@click.command("render")
@click.argument("svbrdf", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--out",
    type=click.Path(path_type=Path),
    required=True,
    help="Image to write: .png (sRGB) or .exr (linear).",
)
@click.option("--surface", type=click.Choice(SURFACES), default="plane", show_default=True)
@click.option(
    "--mapping",
    type=click.Choice(MAPPINGS),
    default="true",
    show_default=True,
    help="'true': the texture's mm scale, repeated; 'stretch': spans the surface once.",
)
@click.option("--radius", type=float, default=None, help="Cylinder/sphere radius, mm.")
@click.option("--light", type=click.Choice(LIGHTS), default="point", show_default=True)
@click.option("--light-pos", default=None, help="Point light position or tube centre, 'x,y,z' mm.")
@click.option(
    "--intensity",
    type=float,
    default=None,
    help="Point light intensity I, or the tube's I0 per mm.",
)
@click.option("--tube-length", type=float, default=600.0, show_default=True, help="mm.")
@click.option("--tube-axis", default="1,0,0", show_default=True, help="Tube axis 'x,y,z'.")
@click.option(
    "--env",
    "env_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Equirectangular .exr/.hdr (default: a procedural sky).",
)
@click.option(
    "--samples",
    type=int,
    default=64,
    show_default=True,
    help="Environment: directions per pixel for the specular part.",
)
@click.option("--width", type=int, default=1024, show_default=True)
@click.option("--height", type=int, default=1024, show_default=True)
@click.option(
    "--eye", default=None, help="Camera position 'x,y,z' mm (default: the capture's view)."
)
@click.option("--look-at", default="0,0,0", show_default=True, help="'x,y,z' mm.")
@click.option("--fov", type=float, default=30.0, show_default=True, help="Vertical, degrees.")
@click.option(
    "--exposure",
    type=float,
    default=None,
    help="PNG exposure in stops (default: the 99th percentile maps to white).",
)
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
@friendly
def render_cmd(
    svbrdf,
    out,
    surface,
    mapping,
    radius,
    light,
    light_pos,
    intensity,
    tube_length,
    tube_axis,
    env_file,
    samples,
    width,
    height,
    eye,
    look_at,
    fov,
    exposure,
    no_progress,
):
    """Render the SVBRDF folder on a plane, cylinder or sphere (Eq. 3, data-driven lobes)."""
    import time

    from ..svbrdf import load
    from .lights import Environment, PointLight, TubeLight, load_environment, sky
    from .renderer import render, write_image
    from .scene import Camera

    sv = load(svbrdf)
    pos = _vec3(light_pos, "--light-pos")
    if light == "point":
        kw = {"position_mm": pos} if pos else {}
        src = PointLight(**kw, **({"intensity": intensity} if intensity else {}))
    elif light == "tube":
        kw = {"center_mm": pos} if pos else {}
        src = TubeLight(
            **kw,
            axis=_vec3(tube_axis, "--tube-axis"),
            length_mm=tube_length,
            **({"intensity": intensity} if intensity else {}),
        )
    elif env_file is not None:
        src = load_environment(env_file, samples=samples)
    else:
        src = Environment.from_image(sky(), samples=samples)
    cam = None
    if eye is not None:
        cam = Camera(_vec3(eye, "--eye"), _vec3(look_at, "--look-at"), width, height, fov)
    t0 = time.perf_counter()
    with progress_bar(not no_progress) as bar:
        task = bar.add_task("render", total=width * height)
        img = render(
            sv,
            surface=surface,
            mapping=mapping,
            light=src,
            camera=cam,
            width=width,
            height=height,
            radius_mm=radius,
            progress=lambda n: bar.update(task, advance=n),
        )
    dt = time.perf_counter() - t0
    write_image(out, img, exposure=exposure)
    console.print(
        f"{width}x{height} {surface} under the {light} light in {dt:.2f} s: [bold]{out}[/]"
    )
