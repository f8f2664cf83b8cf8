"""The chart-design report as a figure and a table (``pocketrefl-chart-design/1``)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .._shared.io import atomic_path

__all__ = ["plot_design", "counts_table"]


def counts_table(report: dict[str, Any]) -> list[tuple[float, int | None]]:
    """(threshold, number of representatives) rows of a design report."""
    return [(float(r["threshold"]), r["count"]) for r in report["counts"]]


def plot_design(report: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Two panels: every material's error (sorted, picks marked) and the count per threshold."""
    from matplotlib.figure import Figure

    mats = sorted(report["materials"], key=lambda m: -m["error"])
    err = np.array([m["error"] for m in mats])
    picked = np.array([m["pick"] is not None for m in mats])
    eligible = np.array([m["eligible"] for m in mats])
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    a, b = fig.subplots(1, 2, width_ratios=[2.2, 1])
    x = np.arange(len(mats))
    colour = np.where(picked, "#d62728", np.where(eligible, "#1f77b4", "#aaaaaa"))
    a.bar(x, 100 * err, color=colour, width=0.85)
    a.axhline(100 * report["threshold"], color="k", lw=0.8, ls="--")
    a.plot(x[picked], np.zeros(int(picked.sum())), "^", color="#d62728", ms=3, clip_on=False)
    a.set_xticks(x, [m["name"] for m in mats], rotation=90, fontsize=5)
    a.set_ylabel("local-linear reconstruction error (%)")
    a.set_title(
        f"{report['representatives']} representatives of {report['database_size']} materials "
        f"(red triangles: error 0; grey: not eligible), threshold {100 * report['threshold']:g} %",
        fontsize=9,
    )
    rows = [(t, c) for t, c in counts_table(report) if c is not None]
    if rows:
        t, c = np.array(rows, dtype=float).T
        b.plot(100 * t, c, "o-", color="#1f77b4")
        for ti, ci in zip(t, c, strict=True):
            b.annotate(f"{ci:.0f}", (100 * ti, ci), textcoords="offset points", xytext=(3, 3))
    b.set_xlabel("threshold on every member's error (%)")
    b.set_ylabel("representatives")
    b.set_title(f"k = {report['k']}, graph k = {report['graph_k']}", fontsize=9)
    b.grid(alpha=0.3)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=150)
