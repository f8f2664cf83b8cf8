"""Is a material's error the solver's or the data's? Per texel of a dump (lightfit/dump_inputs.py),
the fit's observed error and sequence residual against (1) the span floor's combination (the
best over the observed pairs, all references) pushed through the texel's references and (2) the
best combination in the data's own terms (per-channel NNLS of the sequence, all references).

usage: data_floor.py DUMP.pkl NAME[,NAME...]
"""

import sys, pickle, numpy as np
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
from _samples import solve_texels, texels_of
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L
from pocketrefl.reconstruct.nnls import nnls_gram

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = (
    D["refs"],
    D["R"],
    D["Rsat"],
    D["nb"],
    D["res"],
    D["picks"],
    D["brdfs"],
)
J = len(refs.chart.specular)
names = sys.argv[2].split(",")
for name in names:
    tx, pos, mine = texels_of(picks, name)
    x, sr = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
    rows = []
    for p, met in mine:
        i = pos[p]
        rr, cc = divmod(int(p), res)
        ai, Bi = refs.rows(rr, rr + 1, cc, cc + 1)
        Bi = Bi.copy()
        L.leave_out_unobserved(Bi, ~Rsat[[p]], refs.support)
        X = np.vstack([ai[0][None], Bi[0]])  # (J+1, T)
        ok = ~Rsat[p]
        y = R[p].astype(float)
        brdf = brdfs[name]
        qc, tc, amax = met.terms(brdf)
        xs = np.stack([nnls_gram(met.Q, qc[:, c], float(tc[c]))[0] for c in range(3)])

        def seq(xx):
            pred = (xx @ X).T
            return float(np.sqrt(np.sum((y[ok] - pred[ok]) ** 2) / max(1, ok.sum() * 3)))

        Xo = X[:, ok]
        G = Xo @ Xo.T
        xq = np.stack(
            [nnls_gram(G, Xo @ y[ok, c], float(y[ok, c] @ y[ok, c]))[0] for c in range(3)]
        )
        e = lambda xx: 100 * met.errors(brdf, xx[None])[0]
        rows.append((e(x[i]), seq(x[i]), e(xs), seq(xs), e(xq), seq(xq), ok.sum()))
        if len(rows) <= 2:
            print(
                " fit  d",
                np.round(x[i][:, 0], 4),
                "lobes",
                {j: round(float(x[i][1, j]), 5) for j in np.nonzero(x[i][1])[0]},
            )
            print(
                " flr  d",
                np.round(xs[:, 0], 4),
                "lobes",
                {j: round(float(xs[1, j]), 5) for j in np.nonzero(xs[1])[0]},
            )
            print(
                " seqb d",
                np.round(xq[:, 0], 4),
                "lobes",
                {j: round(float(xq[1, j]), 5) for j in np.nonzero(xq[1])[0]},
            )
    a = np.array(rows)
    print(
        f"{name:26s} n={len(a)} fit err {a[:, 0].mean():6.1f}% seq {a[:, 1].mean():.5f} | floor err {a[:, 2].mean():6.1f}% seq {a[:, 3].mean():.5f} | seqbest err {a[:, 4].mean():6.1f}% seq {a[:, 5].mean():.5f}",
        flush=True,
    )
