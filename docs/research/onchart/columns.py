"""A dump's validation texels solved with the local references rendered by other schemes.

usage: columns.py DUMP.pkl [COLUMNS:TOLERANCE ...] (``docs/research/lightfit/dump_inputs.py``'s
pickle; default ``9:0 5:0.01 exact``: the former scheme, 9 columns per texel row and no split;
the shipped one; every texel rendered itself). Each texel's row is split on its own (the
pipeline splits blocks of rows: the same intervals where its rows agree). Per scheme: the time to render the texels' rows, the
observed error over the materials (mean / worst, the worst five) as the validation computes
it, with the dump's light path, gains and neighbourhoods.
"""
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "lightfit"))
from _samples import solve_texels  # noqa: E402

import pocketrefl.reconstruct.solve as S  # noqa: E402

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in "refs R Rsat nb res picks brdfs".split())
texels = np.array(sorted({p for _, p, _ in picks}))
pos = {int(p): i for i, p in enumerate(texels)}
J = len(refs.chart.specular)
per = {}
for spec in sys.argv[2:] or ["9:0", "5:0.01", "exact"]:
    cols, tol = spec.split(":") if spec != "exact" else (2, 0)
    rf = dataclasses.replace(refs, columns=int(cols), tolerance=float(tol))
    t0 = time.perf_counter()
    x, _ = solve_texels(rf, texels, R, Rsat, res, nb, J, S.solve_pixels_local, spec == "exact")
    dt = time.perf_counter() - t0
    err = {}
    for name, p, met in picks:
        err.setdefault(name, []).append(met.errors(brdfs[name], x[pos[p]][None])[0])
    m = {k: 100 * float(np.mean(v)) for k, v in err.items()}
    per[spec] = m
    worst = sorted(m.items(), key=lambda kv: -kv[1])[:5]
    print(f"{spec:8s} {dt:6.1f} s  observed {np.mean(list(m.values())):.2f} / {max(m.values()):.2f} %"
          f"  worst: " + ", ".join(f"{k} {v:.1f}" for k, v in worst), flush=True)
specs = list(per)
moved = sorted(per[specs[0]], key=lambda k: per[specs[-1]][k] - per[specs[0]][k])
print("largest changes", specs[0], "->", " -> ".join(specs[1:]), ":")
for k in moved[:6] + moved[-4:]:
    print(f"  {k:28s} " + " -> ".join(f"{per[s][k]:.2f}" for s in specs))
