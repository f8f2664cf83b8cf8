"""Diffuse and specular colours of a few materials' texels: estimated against the truth.

usage: decompose.py DUMP.pkl NAME [NAME ...] (dump_inputs.py's pickle)
"""
import sys, pickle, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import solve_texels
import pocketrefl.reconstruct.solve as S
from pocketrefl.brdf import get_material
from pocketrefl.brdf.split import split
D = pickle.load(open(sys.argv[1], "rb"))
refs, R, Rsat, nb, res, picks, brdfs = D["refs"], D["R"], D["Rsat"], D["nb"], D["res"], D["picks"], D["brdfs"]
J = len(refs.chart.specular)
for name in sys.argv[2:]:
    tx = np.array(sorted({p for n, p, _ in picks if n == name}))
    x, sr = solve_texels(refs, tx, R, Rsat, res, nb, J, S.solve_pixels_local)
    sp = split(get_material(name).brdf())
    pos = {int(p): i for i, p in enumerate(tx)}
    e = [met.errors(brdfs[name], x[pos[p]][None])[0] for n, p, met in picks if n == name]
    print(name, "err %.1f%%" % (100*np.mean(e)))
    print("  d true", np.round(sp.d, 4), "est", np.round(sr.diffuse.mean(0), 4))
    print("  s true", np.round(sp.s, 4), "est", np.round(sr.specular.mean(0), 4))
