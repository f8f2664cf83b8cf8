"""Summaries of single_lobe.py's OUT.npz: the single lobe taken where its objective is within
(1 + tau) of the mixture's; per-material mean / worst, medians, the largest moves."""
import numpy as np, sys
d = np.load(sys.argv[1]); r = d["rows"]; names = d["names"]
u = list(dict.fromkeys(names))
def summ(sel):
    # per texel choose single where sel
    obs = np.where(sel, r[:, 6], r[:, 3]); wh = np.where(sel, r[:, 7], r[:, 4]); t8 = np.where(sel, r[:, 8], r[:, 5])
    m = lambda v: np.array([v[names == n].mean() for n in u]) * 100
    O, W, T = m(obs), m(wh), m(t8)
    return O, W, T
for tau in [None, 0, 0.05, 0.1, 0.25, 0.5, 1.0, np.inf]:
    sel = np.zeros(len(r), bool) if tau is None else (r[:, 1] <= (1 + tau) * r[:, 0])
    O, W, T = summ(sel)
    print(f"tau {tau}: single {sel.mean():.2f}  obs {O.mean():.2f}/{O.max():.1f} (<=8: {(O<=8).sum()})  whole {W.mean():.1f}/{W.max():.1f}  t80 {T.mean():.1f}/{T.max():.1f}")
print("medians")
base = summ(np.zeros(len(r), bool))
for tau in [0, 0.1, 0.5]:
    sel = r[:, 1] <= (1 + tau) * r[:, 0]
    O, W, T = summ(sel)
    print(tau, "whole median", np.median(base[1]).round(1), "->", np.median(W).round(1), " t80 median", np.median(base[2]).round(1), "->", np.median(T).round(1),
          "obs median", np.median(base[0]).round(2), "->", np.median(O).round(2),
          " whole better 2x:", (W < base[1] / 2).sum(), "worse 2x:", (W > base[1] * 2).sum(), " obs worse by >1pt:", (O > base[0] + 1).sum())
    if tau == 0:
        for i in np.argsort(W - base[1])[:8]: print("   ", u[i], base[0][i].round(1), base[1][i].round(1), "->", O[i].round(1), W[i].round(1))
        for i in np.argsort(W - base[1])[-5:]: print("   ", u[i], base[0][i].round(1), base[1][i].round(1), "->", O[i].round(1), W[i].round(1))
