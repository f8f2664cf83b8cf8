"""How well can the chart's references represent a material at all? (the span limit)

For every material, the best non-negative combination d/π + Σ_j u_j b_j of the chart's
references, fitted over the whole hemisphere (or θ ≤ 80°) with the Ngan et al. 2005 metric's
weights, and its error: a floor under any reconstruction from that chart, since the capture
only ever sees a slice of the BRDF.

    python benchmarks/chart_span.py [--chart CHART] [--materials a,b,...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from pocketrefl.brdf import get_material, load_database
from pocketrefl.chart import load_chart
from pocketrefl.validate.errors import span_errors


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--chart", default=None)
    ap.add_argument("--materials", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    chart = load_chart(args.chart)
    on_chart = set(chart.names)
    mats = (
        [get_material(n) for n in args.materials.split(",")] if args.materials else load_database()
    )
    brdfs = {m.name: m.brdf() for m in mats}
    full = span_errors(chart, brdfs)
    e80 = span_errors(chart, brdfs, max_angle_deg=80)
    print(f"{'material':28s} {'whole %':>9s} {'θ≤80° %':>9s}  on chart")
    for mat in mats:
        print(
            f"{mat.name:28s} {100 * full[mat.name]:9.1f} {100 * e80[mat.name]:9.1f}  "
            f"{'yes' if mat.name in on_chart else ''}"
        )
    off = [n for n in full if n not in on_chart]
    for label, d in (("whole hemisphere", full), ("θ ≤ 80°", e80)):
        v = np.array([d[n] for n in off])
        print(
            f"off-chart materials, {label}: median {100 * np.median(v):.1f} %, mean "
            f"{100 * v.mean():.1f} %, worst {100 * v.max():.1f} %"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"whole": full, "theta80": e80, "on_chart": sorted(on_chart)}, fh, indent=1)


if __name__ == "__main__":
    main()
