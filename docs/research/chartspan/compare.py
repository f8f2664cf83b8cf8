"""Two validation JSONs, one variant each: observed mean / worst, without the white metals, the
materials within 16 %, the whole-hemisphere mean; then the materials that moved most.

usage: compare.py A.json B.json [N] [VARIANT_A] [VARIANT_B]   (case main)
"""

import json, sys, numpy as np


def load(f, case="main", var="local+bound"):
    return json.load(open(f))["cases"][case]["variants"][var]["materials"]


va = sys.argv[4] if len(sys.argv) > 4 else "local+bound"
vb = sys.argv[5] if len(sys.argv) > 5 else va
a, b = load(sys.argv[1], var=va), load(sys.argv[2], var=vb)
ea = {k: 100 * v["observed"] for k, v in a.items()}
eb = {k: 100 * v["observed"] for k, v in b.items()}
wm = ("silver-polished", "aluminium-polished")
for lab, e in (("A", ea), ("B", eb)):
    x = np.array(list(e.values()))
    print(
        lab,
        "mean %.2f worst %.1f  w/o white metals %.2f  <=16%%: %d  whole %.1f"
        % (
            x.mean(),
            x.max(),
            np.mean([v for k, v in e.items() if k not in wm]),
            (x <= 16).sum(),
            100 * np.mean([v["whole"] for v in (a if lab == "A" else b).values()]),
        ),
    )
for k in sorted(ea, key=lambda k: -abs(ea[k] - eb[k]))[
    : int(sys.argv[3]) if len(sys.argv) > 3 else 14
]:
    print(f"  {k:28s} {ea[k]:7.2f} -> {eb[k]:7.2f}")
