"""Design-space errors (Eq. 4 local-linear reconstruction, k = 8, all 100 measured lobes) of the
default chart and of every swap of one of its references for a near-mirror dielectric.

usage: design_swaps.py CHART.json     (e.g. the chart of the commit before the replacement)
"""

import sys
import json, numpy as np
from pocketrefl.brdf import load_database
from pocketrefl.brdf.split import split
from pocketrefl.chart.design import lobe_gram, reconstruction_errors

db = load_database(measured=True)
names = [m.name for m in db]
old = [t["name"] for t in json.load(open(sys.argv[1]))["tiles"] if t["role"] != "lambertian"]
g = lobe_gram([split(m.brdf()).lobe for m in db], resolution="coarse")
idx = [names.index(n) for n in old]
e0 = reconstruction_errors(g, idx)
print(
    f"default: mean {e0.mean():.4f} max {e0.max():.4f}; worst {[(names[i], round(e0[i], 3)) for i in np.argsort(-e0)[:8]]}"
)
sharp = [
    "green-plastic",
    "specular-orange-phenolic",
    "specular-black-phenolic",
    "black-obsidian",
    "aventurnine",
    "specular-white-phenolic",
    "blue-acrylic",
    "red-specular-plastic",
]
res = []
for c in sharp:
    for j in range(len(old)):
        p = idx[:j] + idx[j + 1 :] + [names.index(c)]
        e = reconstruction_errors(g, p)
        res.append((e.mean(), e.max(), c, old[j]))
res.sort()
for r in res[:12]:
    print("  mean %.4f max %.4f  + %-26s - %s" % r)
for c in sharp:
    best = min(r for r in res if r[2] == c)
    print("best for", c, "mean %.4f max %.4f drop %s" % (best[0], best[1], best[3]))
