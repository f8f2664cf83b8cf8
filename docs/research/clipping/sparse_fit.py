"""Clipped-white texels: bounded fits restricted to k = 1 or 2 chart lobes (+ the Lambertian),
the lobes chosen by the bounded objective over the texel's data, against the shipped fit and
against the best single lobe over the texel's observed pairs (which needs the truth).

usage: sparse_fit.py DUMP.pkl NAME[,NAME...] [OW]   (DUMP from dump_cover.py; OW the overshoot
weight of the sparse fits, default 0: the clipped frames as pure lower bounds)
REPORT.md section 7.
"""
import sys, pickle, itertools, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
from _samples import bounded_fit, solve_texels, texels_of, texel_references
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct.nnls import nnls_gram

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in ["refs","R","Rsat","nb","res","picks","brdfs"])
J = len(refs.chart.specular)
OW = float(sys.argv[3]) if len(sys.argv) > 3 else 0.0


for name in sys.argv[2].split(","):
    tx, pos, mine = texels_of(picks, name)
    x, _ = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
    a, B = texel_references(refs, tx, R, Rsat, res, J)
    rows = []
    for p, met in mine:
        i = pos[p]
        X = np.nan_to_num(np.vstack([a[i][None], B[i]]))
        y = R[p].astype(float); sat = Rsat[p]
        brdf = brdfs[name]
        e = lambda xx: 100 * met.errors(brdf, xx[None])[0]
        res_k = {}
        for k in (1, 2):
            best = None
            live = [j for j in range(J) if X[1 + j].max() > 0]
            for combo in itertools.combinations(live, k):
                cols = [0] + [1 + j for j in combo]
                xx = np.zeros((3, J + 1)); tot = 0
                for c in range(3):
                    sol, obj = bounded_fit(X[cols], y[:, c], sat, OW)
                    xx[c, cols] = sol; tot += obj
                if best is None or tot < best[0]: best = (tot, combo, xx)
            res_k[k] = (e(best[2]), best[1])
        # oracle best single lobe over observed pairs
        qc, tc, am = met.terms(brdf)
        orc = []
        for j in range(J):
            cols = [0, 1 + j]
            xx = np.zeros((3, J + 1))
            for c in range(3):
                xx[c, cols] = nnls_gram(met.Q[np.ix_(cols, cols)], qc[cols, c])[0]
            orc.append(e(xx))
        rows.append((e(x[i]), res_k[1][0], res_k[2][0], min(orc)))
        print(f"{name} px{p} clipped {sat.mean():.2f} shipped {e(x[i]):.1f} k1 {res_k[1][0]:.1f} {res_k[1][1]} k2 {res_k[2][0]:.1f} {res_k[2][1]} oracle1 {min(orc):.1f} (lobe {int(np.argmin(orc))})", flush=True)
    print(name, "MEAN shipped/k1/k2/oracle1", np.round(np.mean(rows, 0), 1), flush=True)
