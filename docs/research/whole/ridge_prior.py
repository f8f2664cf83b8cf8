"""A ridge prior on the whole hemisphere: per texel, the best combination of the chart's
references over its observed pairs (the truth's, a stand-in for the data term), plus
lambda times the combination's own whole-hemisphere norm (the Eq. 4 Gram), against the
shipped reconstruction. Prints observed / whole errors (%) per material, 3 texels each.

usage: ridge_prior.py CAPTURE SVBRDF   (e.g. demo-out/capture demo-out/svbrdf). REPORT.md 1.
"""
import sys, numpy as np
from pocketrefl.svbrdf import load as load_svbrdf
from pocketrefl.validate.groundtruth import load_ground_truth, ObservedGeometry
from pocketrefl.validate.errors import Metric, coefficients
from pocketrefl.svbrdf.svbrdf import lobe_norms
from pocketrefl.reconstruct.nnls import nnls_gram

cap, svd = sys.argv[1], sys.argv[2]
sv = load_svbrdf(svd); gt = load_ground_truth(cap)
geo = ObservedGeometry.load(cap)
norms = lobe_norms(sv.chart)
W = Metric(sv.chart, norms=norms)
W80 = Metric(sv.chart, norms=norms, max_angle_deg=80)
x = coefficients(sv)
idx = gt.at_texels(sv.resolution, erode=1)
ry, rx = sv.resolution
rng = np.random.default_rng(0)
lams = [0, 1e-4, 1e-3, 1e-2, 1e-1]
for m, name in enumerate(gt.names):
    cand = np.nonzero(idx.ravel() == m)[0]
    cand = cand[np.isfinite(sv.residual.ravel()[cand])]
    if not cand.size: continue
    rows = []
    for p in rng.choice(cand, min(3, cand.size), replace=False):
        r, c = divmod(int(p), rx)
        pt = ((c + .5) / rx * gt.size_mm[0], (r + .5) / ry * gt.size_mm[1])
        O = Metric(sv.chart, directions=geo.at(pt, frame_step=4), norms=norms)
        brdf = gt.brdfs[m]
        row = [O.errors(brdf, x[p][None])[0], W.errors(brdf, x[p][None])[0], W80.errors(brdf, x[p][None])[0]]
        qo, to, a = O.terms(brdf)
        for lam in lams:
            G = O.Q / O.D + lam * W.Q / W.D
            xs = np.stack([nnls_gram(G, qo[:, ch] / O.D)[0] for ch in range(3)])
            row += [O.errors(brdf, xs[None])[0], W.errors(brdf, xs[None])[0]]
        rows.append(row)
    r = np.mean(rows, axis=0) * 100
    print(f"{name:28s} fit obs {r[0]:6.1f} whole {r[1]:7.1f} t80 {r[2]:6.1f} | " +
          " ".join(f"{lam:g}:{r[3+2*i]:.1f}/{r[4+2*i]:.1f}" for i, lam in enumerate(lams)), flush=True)
