"""Make the shipped default chart (``src/pocketrefl/data/default_chart.json``).

A thin caller of :func:`pocketrefl.chart.design.design_chart` with the settings the shipped
chart was made with: the 100 measured (MERL) materials whose specular part is strong enough for
a tile (mean s >= 0.008 and s / (s + d) >= 0.05: 60 of them), Eq. 4 on the coarse quadrature,
**direct** Eq. 4 distances for the first pair and the farthest points (``graph_k=None``; the
paper's kNN-graph geodesic, ``pocketrefl chart design``'s default, picks 21 of the same 23),
12 farthest-point picks, then maximum-error picks up to 23 specular references, then one
replacement (design step 5: the more redundant of the two closest references, pink-fabric2 beside
green-fabric, gives its tile to the worst-reconstructed material once the near-mirror
dielectrics, mean s >= 0.004, may enter: green-plastic), then one swap judged over the (light,
view) pairs the simulator's default capture observes (design step 6: specular-black-phenolic, a
second near mirror, takes ss440's tile); the layout and the ArUco markers of
:mod:`pocketrefl.chart.layout`. Deterministic: running it rewrites the
committed file unchanged.

    python tools/make_default_chart.py [--out FILE] [--report FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pocketrefl._shared.io import write_json_atomic
from pocketrefl.brdf import load_database
from pocketrefl.chart import chart_from_dict, save_chart
from pocketrefl.chart.design import DEFAULT_CHART_SETTINGS, design_chart

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "pocketrefl" / "data" / "default_chart.json"
SETTINGS = DEFAULT_CHART_SETTINGS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--report", type=Path, default=None, help="also write the design report")
    args = ap.parse_args()
    chart, report = design_chart(load_database(measured=True), name="default-24", **SETTINGS)
    chart["design"]["method"] = (
        "Ren et al. 2011 §3 with direct Eq. 4 distances (graph_k null): farthest points, "
        "then max reconstruction error, 23 picks, then 1 replacement of a redundant pick, "
        "then 1 swap judged over the default capture's observed pairs "
        "(tools/make_default_chart.py)"
    )
    save_chart(chart_from_dict(chart), args.out)
    design = chart["design"]
    print(
        f"wrote {args.out}: {len(chart['tiles'])} tiles, {chart['size_mm'][0]:g} x "
        f"{chart['size_mm'][1]:g} mm; error of the other {design['database_size'] - 23} measured "
        f"materials: mean {design['mean_error_non_chart']:.3f}, "
        f"max {design['max_error_non_chart']:.3f}"
    )
    if args.report:
        write_json_atomic(args.report, report)


if __name__ == "__main__":
    main()
