"""Every material of a dump (dump_cover.py), solved by the shipped kernel with variants of the
clipped-frame handling: the references whose highlight falls in clipped frames left out
(LEAVE=1, as before) or kept (LEAVE=0), and the overshoot prior's weight (OW). Prints the mean /
worst observed error and the 12 worst; writes each material's error (OUT.json) and the texels'
coefficients (OUT.json.npz).

usage: NUMBA_CACHE_DIR=FRESH OW=1e-4 LEAVE=0 [REL=1 POW=2] python variants.py DUMP.pkl OUT.json
(the weight is compiled into the kernels: a fresh numba cache folder per weight)
"""
import os, sys, json, pickle, numpy as np
if os.environ.get("REL") == "1":  # the relative-overshoot prior (relative_prior.py)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import relative_prior

    K = relative_prior.install(float(os.environ.get("POW", "2")))
    OW = K.BOUND_OVERSHOOT
else:
    import pocketrefl.reconstruct._kernels as K
    OW = float(os.environ.get("OW", "1e-3"))
    K.BOUND_OVERSHOOT = OW
LEAVE = os.environ.get("LEAVE", "1") == "1"
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (D[k] for k in ["refs","R","Rsat","nb","res","picks","brdfs"])
J = len(refs.chart.specular)
tx = np.array(sorted({p for _, p, _ in picks}))
a = np.empty((len(tx), R.shape[1])); B = np.empty((len(tx), J, R.shape[1]))
for i, p in enumerate(tx):
    rr, cc = divmod(int(p), res)
    ai, Bi = refs.rows(rr, rr + 1, cc, cc + 1)
    a[i], B[i] = ai[0], Bi[0]
if LEAVE:
    L.leave_out_unobserved(B, ~Rsat[tx], refs.support)
sr = S.solve_pixels_local(a, B, R[tx], R_sat=Rsat[tx], neighbourhoods=nb, clipped="bound")
x = np.zeros((len(tx), 3, J + 1)); x[:, :, 0] = sr.diffuse
for i in range(len(tx)):
    for mbr, w in zip(sr.members[i], sr.lobe_weights[i]):
        if mbr >= 0:
            x[i, :, 1 + mbr] += sr.specular[i] * w
pos = {int(p): i for i, p in enumerate(tx)}
err = {}
for n, p, met in picks:
    err.setdefault(n, []).append(100 * met.errors(brdfs[n], x[pos[p]][None])[0])
err = {n: float(np.mean(v)) for n, v in err.items()}
v = np.array(list(err.values()))
wm = [n for n in err if n not in ("silver-polished", "aluminium-polished")]
print(f"OW={OW:g} LEAVE={LEAVE}: mean {v.mean():.2f} worst {v.max():.1f} w/o wm {np.mean([err[n] for n in wm]):.2f} <=16: {(v<=16).sum()}")
for n in sorted(err, key=err.get)[-12:]:
    print(f"   {n:28s} {err[n]:7.1f}")
json.dump(err, open(sys.argv[2], "w"), indent=1)
np.savez(sys.argv[2] + ".npz", x=x, tx=tx, members=sr.members, nbi=sr.neighbourhood)
