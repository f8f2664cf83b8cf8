"""The README's *Current figures* table from a validation JSON (`pocketrefl validate --json`).

usage: readme_table.py VALIDATION.json

The column of the database's 100 MERL measurements (the paper's own set) reads each material's
`measured` flag, or the database's where an older JSON has none.
"""

import json
import sys

import numpy as np

from pocketrefl.brdf import load_database

WHITE = ("silver-polished", "aluminium-polished")
MEASURED = {m.name: m.measured for m in load_database()}
v = json.load(open(sys.argv[1]))


def pair(s, scale=100):
    return f"{scale * s['average']:.1f} / {scale * s['worst']:.1f}"


for name, case in v["cases"].items():
    label = case.get("label") or name
    for var, r in case["variants"].items():
        s, mats = r["summary"], r["materials"]
        obs = {m: x["observed"] for m, x in mats.items()}
        rest = np.mean([e for m, e in obs.items() if m not in WHITE])
        within = sum(e <= 0.16 for e in obs.values())
        merl = [e for m, e in obs.items() if mats[m].get("measured", MEASURED.get(m))]
        merl_s = f"{100 * np.mean(merl):.1f} / {100 * np.max(merl):.1f}" if merl else "–"
        on, off = s["on_chart"]["observed"], s["off_chart"]["observed"]
        on_s = "–" if on["n"] == 0 else f"{100 * on['average']:.1f}"
        print(
            f"| {label} | {var} | {pair(s['whole'])} | {pair(s['theta80'])} | {pair(s['observed'])}"
            f" | {100 * rest:.2f} | {merl_s} | {100 * np.median(list(obs.values())):.1f} | {within}/{len(obs)}"
            f" | {pair(s['span_floor_observed'])} | {on_s} / {100 * off['average']:.1f}"
            f" | {100 * s['specular_bias']:+.1f} | {r['seconds']:.0f} s |"
        )
