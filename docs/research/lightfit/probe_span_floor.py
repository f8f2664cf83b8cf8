"""Dump the local solver's inputs for the texels of chosen materials; compare the fit's
sequence residual with the span-floor combination's.

usage: probe_span_floor.py CAPTURE RESOLUTION OUT.pkl MATERIAL,MATERIAL,...
"""
import sys, pickle
import numpy as np
from pathlib import Path
import pocketrefl.reconstruct.solve as S
from pocketrefl.pipeline import reconstruct
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors, coefficients
from pocketrefl.reconstruct.nnls import nnls_gram

cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = Path(sys.argv[3])
names = sys.argv[4].split(",")
gt = load_ground_truth(cap)
idx = gt.at_texels((res, res), erode=1).ravel()
want = {gt.names.index(n) for n in names}
sel = np.nonzero(np.isin(idx, list(want)))[0]
store = {}
orig = S.solve_pixels_local
off = [0]
def wrap(a, B, R, **kw):
    P = a.shape[0]
    lo = off[0]; off[0] += P
    loc = sel[(sel >= lo) & (sel < lo + P)] - lo
    for p in loc:
        store[int(lo + p)] = dict(a=np.array(a[p]), B=np.array(B[p]), R=np.array(R[p]),
                                  sat=np.array(kw["R_sat"][p]))
    store["nb"] = np.array(kw["neighbourhoods"])
    return orig(a, B, R, **kw)
S.solve_pixels_local = wrap
r = reconstruct(cap, None, resolution=(res, res), progress=False, references="local", clipped="bound")
sv = r.svbrdf
obs = ObservedErrors(sv, gt, cap, frame_step=3)
x = coefficients(sv)
pickle.dump(dict(store=store, x=x, picks={m: [p for p, _ in v] for m, v in obs.picks.items()}), open(out, "wb"))
print("texels", len(sel), "stored", len(store) - 1)
for m in sorted(want):
    brdf = gt.brdfs[m]
    for p, metric in obs.picks.get(m, []):
        d = store.get(p)
        if d is None: continue
        X = np.vstack([d["a"][None], d["B"]])  # (J+1, T)
        ok = ~d["sat"]
        qc, tc, amax = metric.terms(brdf)
        e_fit = metric.errors(brdf, x[p][None])[0]
        xs = np.stack([nnls_gram(metric.Q, qc[:, c], float(tc[c]))[0] for c in range(3)])
        e_star = metric.errors(brdf, xs[None])[0]
        # sequence residuals (valid frames), per channel summed
        def seqres(xx):
            pred = (xx @ X).T  # (T,3)
            return float(np.sqrt(np.sum((d["R"][ok] - pred[ok]) ** 2) / max(1, ok.sum()*3)))
        # best in sequence space, per channel, all references
        Xo = X[:, ok]
        G = Xo @ Xo.T
        xq = np.stack([nnls_gram(G, Xo @ d["R"][ok, c], float(d["R"][ok, c] @ d["R"][ok, c]))[0] for c in range(3)])
        e_q = metric.errors(brdf, xq[None])[0]
        print(f"{gt.names[m]:20s} p={p:5d} valid {ok.sum():3d} | fit: brdf {100*e_fit:7.2f}% seq {seqres(x[p]):.5f} | "
              f"floor: brdf {100*e_star:6.2f}% seq {seqres(xs):.5f} | seqbest(23): brdf {100*e_q:7.2f}% seq {seqres(xq):.5f}")
