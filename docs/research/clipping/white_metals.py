"""White metals: per texel, the fit against the span floor's combination (the best over the
observed pairs, all references) pushed through the texel's references: errors, the bounded
objective at several overshoot weights, the unclipped residual, the predicted peak against the
clip level; and a per-channel bounded solve with all references at those weights.

usage: [LEAVE=0] [OW=W] white_metals.py DUMP.pkl NAME[,NAME...]   (LEAVE=0: the references peaking in
clipped frames kept, as the pipeline now does with --clipped bound; default 1, as before)
"""
import os, sys, pickle, numpy as np
import pocketrefl.reconstruct._kernels as K

if "OW" in os.environ:  # the overshoot weight of the fit (compiled in: a fresh NUMBA_CACHE_DIR)
    K.BOUND_OVERSHOOT = float(os.environ["OW"])
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
from _samples import solve_texels, texels_of
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L
from pocketrefl.reconstruct.nnls import nnls_gram
from scipy.optimize import lsq_linear

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in ["refs","R","Rsat","nb","res","picks","brdfs"])
J = len(refs.chart.specular)
names = sys.argv[2].split(",")
LEAVE = os.environ.get("LEAVE","1")=="1"
ows = [1e-3, 1e-4, 1e-5, 0.0]

def objective(y, sat, pred, ow):
    r = y - pred
    o = np.sum(r[~sat] ** 2)
    rs = r[sat]
    o += np.sum(np.where(rs > 0, rs**2, ow * rs**2))
    return o

def bsolve(X, y, sat, ow, cap=None):
    # per channel: active-set bound LS, all references. X (K,T)
    xs = []
    for c in range(3):
        yc = y[:, c]
        w = np.ones(len(yc))
        for it in range(60):
            sw = np.sqrt(w)
            A = (X * sw[None]).T
            sol = lsq_linear(A, yc * sw, bounds=(0, np.inf), method="bvls").x
            pred = sol @ X
            nw = np.where(sat & (pred > yc), ow, 1.0)
            if np.array_equal(nw, w):
                break
            w = nw
        xs.append(sol)
    return np.array(xs)

for name in names:
    tx, pos, mine = texels_of(picks, name)
    x, sr = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
    for p, met in mine:
        i = pos[p]
        rr, cc = divmod(int(p), res)
        ai, Bi = refs.rows(rr, rr + 1, cc, cc + 1)
        Bi = Bi.copy()
        if LEAVE: L.leave_out_unobserved(Bi, ~Rsat[[p]], refs.support)
        X = np.vstack([ai[0][None], Bi[0]])
        X = np.nan_to_num(X)
        y = R[p].astype(float)
        sat3 = np.repeat(Rsat[p][:, None], 3, 1)
        brdf = brdfs[name]
        qc, tc, amax = met.terms(brdf)
        xf = np.stack([nnls_gram(met.Q, qc[:, c], float(tc[c]))[0] for c in range(3)])
        e = lambda xx: 100 * met.errors(brdf, xx[None])[0]
        out = [e(x[i]), e(xf)]
        objs = []
        for ow in ows:
            objs.append((objective(y, sat3, (x[i] @ X).T, ow), objective(y, sat3, (xf @ X).T, ow)))
        sol_e = []
        for ow in ows[1:]:
            xb = bsolve(X, y, Rsat[p], ow)
            sol_e.append(e(xb))
        # unclipped-only rms
        ok = ~Rsat[p]
        rms = lambda xx: np.sqrt(np.mean((y[ok] - (xx @ X).T[ok]) ** 2))
        peak = lambda xx: (xx @ X).max()
        print(f"{name} px{p} clipped {Rsat[p].sum()} err fit {out[0]:.1f} floor {out[1]:.1f} | obj(fit,floor) "
              + " ".join(f"{ow:g}:{a:.4f}/{b:.4f}" for ow, (a, b) in zip(ows, objs))
              + f" | unclipped rms {rms(x[i]):.5f}/{rms(xf):.5f} | clip lvl {y[Rsat[p]].max() if Rsat[p].any() else 0:.3f} peak {peak(x[i]):.3f}/{peak(xf):.3f}"
              + " | allref solve err " + " ".join(f"{ow:g}:{v:.1f}" for ow, v in zip(ows[1:], sol_e)), flush=True)
        print("   fit lobes", {j: round(float(x[i][1, j]), 4) for j in np.nonzero(x[i][1])[0]},
              " floor", {j: round(float(xf[1, j]), 4) for j in np.nonzero(xf[1] > 1e-4)[0]})
