"""Does the Gaussian repair of a clipped run (method.md §4.5, the paper's repair for matching)
predict the peak that the span floor's combination (≈ the truth) predicts? Per texel of the
main-case dump (dump_cover.py), every channel, n_side 5-30: the repaired peak over the floor's,
the median ratio over the clipped frames, and the clip level over the floor's peak.

usage: repair_peak.py DUMP.pkl NAME[,NAME...]   (run from the repository root)
"""
import sys, pickle, numpy as np
from pathlib import Path
sys.path.insert(0, "docs/research/lightfit")
from _samples import texels_of
from pocketrefl.reconstruct import locality as L
from pocketrefl.reconstruct.nnls import nnls_gram
from pocketrefl.calibrate.calibrate import repair_saturated
D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in ["refs","R","Rsat","nb","res","picks","brdfs"])
for name in sys.argv[2].split(","):
    tx, pos, mine = texels_of(picks, name)
    ratios = {n: [] for n in (5, 10, 15, 20, 30)}
    for p, met in mine[:8]:
        rr, cc = divmod(int(p), res)
        ai, Bi = refs.rows(rr, rr + 1, cc, cc + 1)
        X = np.nan_to_num(np.vstack([ai[0][None], Bi[0]]))
        y = R[p].astype(float); sat = Rsat[p]
        if not sat.any():
            continue
        brdf = brdfs[name]
        qc, tc, amax = met.terms(brdf)
        xf = np.stack([nnls_gram(met.Q, qc[:, c], float(tc[c]))[0] for c in range(3)])
        pf = (xf @ X).T  # (T,3) the floor's sequence
        for n in ratios:
            rep = np.stack([repair_saturated(y[:, c], sat, n_side=n, max_gain=10.0) for c in range(3)], 1)
            # peak over the clipped frames: repair vs floor, and the rms ratio there
            ratios[n].append((rep[sat].max() / pf[sat].max(), np.median(rep[sat] / np.maximum(pf[sat], 1e-9)), y[sat].max() / pf[sat].max()))
    for n, v in ratios.items():
        v = np.array(v)
        print(f"{name:20s} n_side {n:2d}: peak repair/floor {np.round(v[:,0],2)}  median ratio {np.round(v[:,1],2)}  clip/floor {np.round(v[:,2],2)}")
