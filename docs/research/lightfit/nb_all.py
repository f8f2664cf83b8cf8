"""Observed errors of a dump's texels with every reference in one neighbourhood (k = all),
against the default candidates; the estimated path, local+bound.

usage: nb_all.py DUMP.pkl OUT.pkl (dump_inputs.py's pickle)
"""
import sys, pickle, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import solve_texels
import pocketrefl.reconstruct.solve as S
D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = D["refs"], D["R"], D["Rsat"], D["nb"], D["res"], D["picks"], D["brdfs"]
chart = refs.chart
J = len(chart.specular)
texels = np.array(sorted({p for _, p, _ in picks}))
def evaluate(nbv, label):
    x, sr = solve_texels(refs, texels, R, Rsat, res, nbv, J, S.solve_pixels_local)
    pos = {int(p): i for i, p in enumerate(texels)}
    po = {}
    for name, p, met in picks:
        po.setdefault(name, []).append(met.errors(brdfs[name], x[pos[p]][None])[0])
    o = {k: float(np.mean(v)) for k, v in po.items()}
    a = np.array(list(o.values()))
    print(f"{label:34s} observed {100*a.mean():6.2f} / {100*a.max():7.2f}  (nb {nbv.shape})", flush=True)
    return o
out = {"base": evaluate(nb, "default candidates")}
out["all"] = evaluate(np.arange(J)[None], "k = all 23 (one neighbourhood)")
pickle.dump(out, open(sys.argv[2], "wb"))
b, a = out["base"], out["all"]
for k in sorted(b, key=lambda k: -(b[k] - a[k]))[:12]:
    print(f"  {k:28s} {100*b[k]:6.1f} -> {100*a[k]:6.1f}")
