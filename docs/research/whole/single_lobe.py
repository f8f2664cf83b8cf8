"""Model selection: every texel of a dump fitted with the best single chart lobe (+ the
Lambertian; bounded, the shipped overshoot weight) and its objective compared with the shipped
mixture's; observed / whole / θ ≤ 80° errors of both. usage: single_lobe.py DUMP.pkl OUT.npz,
then single_lobe_table.py OUT.npz (REPORT.md 2; DUMP from ../clipping/dump_cover.py)."""
import sys, pickle, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
from _samples import bounded_fit, solve_texels, texel_references
import pocketrefl.reconstruct.solve as S
from pocketrefl.validate.errors import Metric

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in ["refs","R","Rsat","nb","res","picks","brdfs"])
J = len(refs.chart.specular)
OW = 3e-4
W = Metric(refs.chart); W80 = Metric(refs.chart, max_angle_deg=80)


def objective(X, y, sat, xx):
    tot = 0
    for c in range(3):
        r = y[:, c] - xx[c] @ X
        tot += np.sum(r[~sat]**2) + np.sum(np.where(r[sat] > 0, r[sat]**2, OW * r[sat]**2))
    return tot

tx = np.array([p for _, p, _ in picks])
x, _ = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
a, B = texel_references(refs, tx, R, Rsat, res, J)
out = []
for i, (name, p, met) in enumerate(picks):
    X = np.nan_to_num(np.vstack([a[i][None], B[i]])); y = R[p].astype(float); sat = Rsat[p]
    brdf = brdfs[name]
    o_mix = objective(X, y, sat, x[i])
    best = None
    for j in range(J):
        if X[1 + j].max() <= 0: continue
        cols = [0, 1 + j]; xx = np.zeros((3, J + 1)); tot = 0
        for c in range(3):
            sol, ob = bounded_fit(X[cols], y[:, c], sat, OW, max_iter=30); xx[c, cols] = sol; tot += ob
        if best is None or tot < best[0]: best = (tot, j, xx)
    xs = best[2]
    row = [o_mix, best[0], best[1]] + [m.errors(brdf, v[None])[0] for v in (x[i], xs) for m in (met, W, W80)]
    out.append(row)
    if i % 40 == 0: print(i, name, np.round(row, 3), flush=True)
np.savez(sys.argv[2], rows=np.array(out), names=np.array([n for n, _, _ in picks]))
