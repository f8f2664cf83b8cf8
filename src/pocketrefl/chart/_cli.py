"""``pocketrefl chart design`` and ``pocketrefl chart print``: make a BRDF chart."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly


@click.group()
def chart() -> None:
    """Design a BRDF chart from a material database, and print it (method.md §3)."""


@chart.command()
@click.option(
    "--database",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="A database JSON (docs/database.md) or a folder of MERL .binary files "
    "[default: the shipped database].",
)
@click.option(
    "--category",
    multiple=True,
    help="Only materials of this category (repeatable): a domain-specialized chart.",
)
@click.option(
    "--measured/--all-materials",
    "measured",
    default=None,
    help="Only fits to measurements (--measured) [default: all materials].",
)
@click.option(
    "--threshold",
    type=float,
    default=0.05,
    show_default=True,
    help="Stop when every material's reconstruction error is under this.",
)
@click.option("--max-tiles", type=int, default=None, help="At most this many specular tiles.")
@click.option("-k", type=int, default=8, show_default=True, help="Neighbourhood size (Eq. 3).")
@click.option(
    "--graph-k",
    type=int,
    default=8,
    show_default=True,
    help="k of the nearest-neighbour graph of the geodesic distance (0: direct Eq. 4 distance).",
)
@click.option(
    "--farthest",
    type=int,
    default=8,
    show_default=True,
    help="Picks (the first pair included) made by farthest-point sampling.",
)
@click.option(
    "--resolution",
    type=click.Choice(["coarse", "default", "fine"]),
    default="default",
    show_default=True,
    help="Quadrature of the Eq. 4 distance.",
)
@click.option(
    "--min-specular",
    type=float,
    default=0.0,
    show_default=True,
    help="Leave out materials whose mean specular albedo is under this.",
)
@click.option(
    "--min-specular-ratio",
    type=float,
    default=0.0,
    show_default=True,
    help="Leave out materials whose share s / (s + d) is under this.",
)
@click.option(
    "--replace",
    type=int,
    default=0,
    show_default=True,
    help="Then swap up to this many redundant picks (one of the two closest) for the "
    "worst-reconstructed material, while that lowers the largest error.",
)
@click.option(
    "--replace-min-specular",
    type=float,
    default=None,
    help="The swaps' newcomers need this mean specular albedo [default: --min-specular].",
)
@click.option(
    "--capture-swaps",
    type=int,
    default=0,
    show_default=True,
    help="Then make up to this many swaps judged over the (light, view) pairs the default "
    "capture observes: each the one that lowers the mean error most, while it lowers the "
    "largest (newcomers as --replace's).",
)
@click.option("--name", default=None, help="The chart's name [default: the file's stem].")
@click.option(
    "--window",
    type=(float, float),
    default=(100.0, 100.0),
    show_default=True,
    help="Target card window W H (mm).",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help="Chart file to write; the report goes beside it (NAME.design.json, NAME.design.png).",
)
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
@friendly
def design(
    database,
    category,
    measured,
    threshold,
    max_tiles,
    k,
    graph_k,
    farthest,
    resolution,
    min_specular,
    min_specular_ratio,
    replace,
    replace_min_specular,
    capture_swaps,
    name,
    window,
    out,
    no_progress,
):
    """Select representative BRDFs for a chart and lay it out with markers (chart.json)."""
    from .._shared.io import write_json_atomic
    from .._shared.progress import console
    from .design import design_chart, read_members
    from .report import counts_table, plot_design
    from .spec import chart_from_dict, save_chart

    mats = read_members(database, category=list(category) or None, measured=measured)
    doc, report = design_chart(
        mats,
        threshold=threshold,
        max_tiles=max_tiles,
        k=k,
        graph_k=graph_k or None,
        farthest=farthest,
        resolution=resolution,
        min_specular=min_specular,
        min_ratio=min_specular_ratio,
        replace=replace,
        replace_min_specular=replace_min_specular,
        capture_swaps=capture_swaps,
        name=name or out.stem,
        window_mm=window,
        base=out.parent,
        progress=not no_progress,
    )
    save_chart(chart_from_dict(doc, file=out, base=out.parent), out)
    stem = out.with_suffix("")
    write_json_atomic(stem.with_name(stem.name + ".design.json"), report)
    plot_design(report, stem.with_name(stem.name + ".design.png"))
    d = doc["design"]
    console.print(
        f"{d['representatives']} representatives of {d['eligible']} eligible materials "
        f"(max error {100 * d['max_error']:.1f} %, threshold {100 * threshold:g} %"
        f"{'' if d['converged'] else ', NOT reached'}); chart written to [bold]{out}[/]"
    )
    console.print(
        "count per threshold: "
        + ", ".join(f"{100 * t:g} %: {'-' if c is None else c}" for t, c in counts_table(report))
    )


@chart.command(name="print")
@click.argument("chart_file", metavar="CHART", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help="Folder for chart.svg/.pdf and target_card.svg/.pdf.",
)
@click.option(
    "--margin", type=float, default=10.0, show_default=True, help="White page margin (mm)."
)
@friendly
def print_(chart_file, out, margin):
    """Printable true-scale layout (SVG, PDF) of a chart and its target card."""
    from .._shared.progress import console
    from .printing import print_chart
    from .spec import load_chart

    for p in print_chart(load_chart(chart_file), out, margin_mm=margin):
        console.print(f"wrote {p}")
    console.print("Print at 100 % (actual size) and check the scale bar.")
