"""Why an on-chart material's fit misses: the fit against the truth pushed through the same
references.

usage: alu.py DUMP.pkl NAME [NAME ...] (``docs/research/lightfit/dump_inputs.py``'s pickle)

For each validation texel of the material: the shipped local solve's coefficients (``fit``),
the true combination (the material's Lambertian albedo on the diffuse column, its specular
albedo on its own chart reference: exact, its span floor is 0) and per-channel
least squares on [a, b_own] (``ls2``) and on [a, the fit's lobe mix] (``rcol``: the colours
re-fitted, the lobes kept); for each, the observed error and the data residual
against the texel's sequence over its unflagged frames (the references are the texel's local
ones, as the solve had them).
"""
import pickle
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

sys.path.insert(0, str(Path(__file__).parents[1] / "lightfit"))
from _samples import solve_texels, texel_references, texels_of  # noqa: E402

import pocketrefl.reconstruct.solve as S  # noqa: E402
from pocketrefl.brdf import get_material  # noqa: E402
from pocketrefl.brdf.split import split  # noqa: E402

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in "refs R Rsat nb res picks brdfs".split())
names = [t.name for t in refs.chart.specular]
J = len(names)


def resid(a, B, r, ok, x):
    m = a[:, None] * x[None, :, 0] + np.einsum("jt,cj->tc", B, x[:, 1:])
    return float(np.sum((r[ok] - m[ok]) ** 2))


for name in sys.argv[2:]:
    tx, pos, rows = texels_of(picks, name)
    x_fit, sr = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
    a, B = texel_references(refs, tx, R, Rsat, res, J)
    sp = split(get_material(name).brdf())
    own = names.index(name) if name in names else None
    x_true = np.zeros_like(x_fit)
    x_true[:, :, 0] = sp.d
    if own is not None:
        x_true[:, :, 1 + own] = sp.s
    x_ls = np.zeros_like(x_fit)
    x_rc = np.zeros_like(x_fit)
    xs = {"fit": x_fit, "true": x_true, "ls2": x_ls, "rcol": x_rc}
    rs = {k: [] for k in xs}
    inn, lw = [], []
    for i, p in enumerate(tx):
        ok = ~Rsat[p]
        r = np.asarray(R[p], float)
        if own is not None:
            for c in range(3):
                A = np.stack([a[i][ok], B[i, own][ok]], 1)
                w, _ = nnls(A, r[ok, c])
                x_ls[i, c, 0], x_ls[i, c, 1 + own] = w
        # the fit's lobe mix kept, the diffuse and specular of each channel re-fitted
        wl = x_fit[i, :, 1:].sum(0)
        wl = wl / max(wl.sum(), 1e-30)
        shape = wl @ B[i]
        for c in range(3):
            w, _ = nnls(np.stack([a[i][ok], shape[ok]], 1), r[ok, c])
            x_rc[i, c, 0], x_rc[i, c, 1:] = w[0], w[1] * wl
        for k, x in xs.items():
            rs[k].append(resid(a[i], B[i], r, ok, x[i]))
        mem = list(sr.members[i])
        inn.append(own in mem)
        lw.append(dict((names[m], round(float(w), 3)) for m, w in zip(mem, sr.lobe_weights[i])
                       if m >= 0 and w > 0.01))
    out = {k: 100 * float(np.mean([met.errors(brdfs[name], x[pos[p]][None])[0]
                                   for p, met in rows])) for k, x in xs.items()}
    print(f"{name}: {len(tx)} texels, own reference {'on' if own is not None else 'off'} the chart,"
          f" in the chosen neighbourhood for {np.mean(inn):.0%}")
    for k, x in xs.items():
        print(f"  {k:4s} observed {out[k]:6.2f} %  residual {np.median(rs[k]):.4g} (median)"
              f"  d {np.round(x[:, :, 0].mean(0), 4)}  s {np.round(x[:, :, 1:].sum(2).mean(0), 4)}")
    c = Counter()
    for d in lw:
        for n, w in d.items():
            c[n] += w / len(lw)
    print("  mean lobe weights:", {n: round(w, 3) for n, w in c.most_common(6)})
