"""How many representatives does the §3 chart design need? (the paper: 24 from 100 at 5 %)

For the shipped database's 100 measured (MERL) materials and for all 130 materials: the Eq. 4
Gram matrix of their normalized lobes, then the design of method.md §3 (kNN-graph geodesic
pair, farthest points, max-error picks, k = 8 neighbours) run once to the smallest threshold;
the pick order does not depend on the threshold, so one run gives the count at every threshold.
Also with direct Eq. 4 distances (``graph_k=None``) and, for the 100, with the fine quadrature
(does the count depend on the integration?).

    python benchmarks/chart_design.py [--json FILE] [--png FILE] [--no-fine]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pocketrefl.brdf import load_database, split
from pocketrefl.chart.design import THRESHOLDS, lobe_gram, select_representatives

ROOT = Path(__file__).resolve().parents[1]


def counts(gram, graph_k):
    run = select_representatives(gram, threshold=min(THRESHOLDS), k=8, graph_k=graph_k)
    return {t: run.count_at(t) for t in THRESHOLDS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "images" / "chart_design.png")
    ap.add_argument("--no-fine", action="store_true", help="skip the fine-quadrature check")
    args = ap.parse_args()
    sets = {"100 measured": load_database(measured=True), "130 (all)": load_database()}
    columns, timings = {}, {}
    for label, mats in sets.items():
        lobes = [split(m.brdf()).lobe for m in mats]
        resolutions = ["default"] if args.no_fine or len(mats) != 100 else ["default", "fine"]
        for res in resolutions:
            t0 = time.perf_counter()
            gram = lobe_gram(lobes, resolution=res)
            timings[f"{label}, gram {res}"] = time.perf_counter() - t0
            for graph_k in (8, None):
                if res == "fine" and graph_k is None:
                    continue
                t0 = time.perf_counter()
                name = f"{label}, {'geodesic k=8' if graph_k else 'direct'}, {res}"
                columns[name] = counts(gram, graph_k)
                timings[f"{name}, design"] = time.perf_counter() - t0
    print("representatives needed so that every member's error is under the threshold")
    print(f"{'threshold':>9s} " + " ".join(f"{c:>30s}" for c in columns))
    for t in THRESHOLDS:
        print(f"{100 * t:8g}% " + " ".join(f"{str(columns[c][t]):>30s}" for c in columns))
    for k, v in timings.items():
        print(f"  {k}: {v:.1f} s (shared 2-core machine)")
    _plot(columns, args.png)
    print(f"figure: {args.png}")
    if args.json:
        doc = {
            "thresholds": list(THRESHOLDS),
            "counts": {c: [columns[c][t] for t in THRESHOLDS] for c in columns},
            "timings_s": timings,
            "paper": {"materials": 100, "threshold": 0.05, "representatives": 24},
        }
        args.json.write_text(json.dumps(doc, indent=1) + "\n")


def _plot(columns, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.subplots()
    for c, col in columns.items():
        t = np.array([t for t in THRESHOLDS if col[t] is not None])
        ax.plot(100 * t, [col[x] for x in t], "o-", ms=3, label=c)
    ax.plot([5], [24], "k*", ms=10, label="paper: 24 from 100 at 5 %")
    ax.set_xlabel("threshold on every member's reconstruction error (%)")
    ax.set_ylabel("representatives")
    ax.set_title("Chart design (method.md §3) on the shipped database", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    main()
