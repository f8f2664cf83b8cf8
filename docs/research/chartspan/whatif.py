"""What if the chart had one more, sharper reference? A dump's texels (lightfit/dump_inputs.py)
solved with every reference in one neighbourhood, the chart's 23 against the 23 plus a virtual
near-mirror dielectric tile (Cook-Torrance, Beckmann m, eta 1.5, white specular s, diffuse
0.002; rendered at each texel by the same local model, gain 1); observed errors per material.

usage: whatif.py DUMP.pkl M [S]     (e.g. M = 0.006)
"""

import sys, pickle, dataclasses, types, numpy as np
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
from _samples import solve_texels
import pocketrefl.reconstruct.solve as S
from pocketrefl.brdf import from_descriptor
from pocketrefl.brdf.split import split
from pocketrefl.validate.errors import Metric

D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, res, picks, brdfs = D["refs"], D["R"], D["Rsat"], D["res"], D["picks"], D["brdfs"]
J = len(refs.chart.specular)
m_new = float(sys.argv[2])
s_new = float(sys.argv[3]) if len(sys.argv) > 3 else 0.04
desc = {
    "model": "cook-torrance",
    "m": m_new,
    "ndf_normalized": False,
    "fresnel": {"type": "dielectric", "eta": 1.5},
    "specular": [s_new] * 3,
    "diffuse": [0.002] * 3,
}
nb_brdf = from_descriptor(desc)
light = refs.light
light2 = dataclasses.replace(
    light,
    brdf_params=np.vstack([light.brdf_params, nb_brdf.pack()[None]]),
    tile_specular=np.vstack([light.tile_specular, np.zeros((1, light.tile_specular.shape[1]))]),
)
chart2 = types.SimpleNamespace(
    specular=list(refs.chart.specular) + [types.SimpleNamespace(brdf=nb_brdf)]
)
refs2 = dataclasses.replace(refs, light=light2, gains=np.append(refs.gains, 1.0), chart=chart2)
norms2 = np.array([float(np.sum(split(t.brdf).s)) for t in chart2.specular])
texels = np.array(sorted({p for _, p, _ in picks}))
pos = {int(p): i for i, p in enumerate(texels)}
x1, _ = solve_texels(refs, texels, R, Rsat, res, np.arange(J)[None], J, S.solve_pixels_local)
x2, _ = solve_texels(
    refs2, texels, R, Rsat, res, np.arange(J + 1)[None], J + 1, S.solve_pixels_local
)
e1, e2, f1, f2 = {}, {}, {}, {}
for name, p, met in picks:
    w = met.W / met.wi[:, 2] ** 2
    met2 = Metric(chart2, directions=(met.wi, met.wo, w), norms=norms2)
    e1.setdefault(name, []).append(met.errors(brdfs[name], x1[pos[p]][None])[0])
    e2.setdefault(name, []).append(met2.errors(brdfs[name], x2[pos[p]][None])[0])
    f1.setdefault(name, []).append(met.floor(brdfs[name]))
    f2.setdefault(name, []).append(met2.floor(brdfs[name]))
o1 = {k: 100 * np.mean(v) for k, v in e1.items()}
o2 = {k: 100 * np.mean(v) for k, v in e2.items()}
a1, a2 = np.array(list(o1.values())), np.array([o2[k] for k in o1])
print(
    f"m={m_new} s={s_new}: observed 23 refs {a1.mean():.2f} / {a1.max():.2f}   24 refs {a2.mean():.2f} / {a2.max():.2f}"
)
wo = [k for k in o1 if k not in ("silver-polished", "aluminium-polished")]
print(
    f"  without the white metals {np.mean([o1[k] for k in wo]):.2f} -> {np.mean([o2[k] for k in wo]):.2f}"
)
for k in sorted(o1, key=lambda k: -abs(o1[k] - o2[k]))[:16]:
    print(
        f"  {k:28s} {o1[k]:7.1f} -> {o2[k]:7.1f}   floor {100 * np.mean(f1[k]):6.1f} -> {100 * np.mean(f2[k]):6.1f}"
    )
