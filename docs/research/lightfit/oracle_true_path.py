"""The local references with the estimated and the TRUE light path: observed and whole errors.

usage: oracle_true_path.py CAPTURE DUMP.pkl LAMBERTIAN.pkl OUT.pkl [ENDS.pkl] (dump_inputs.py,
lambertian_points.py; ENDS.pkl: more paths, from lightfit_variants.py, evaluated the same way:
only the path changes, the tiles' roughness corrections and gains stay the dump's)
"""
import sys, pickle, json, dataclasses, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import solve_texels  # noqa: E402
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L
from pocketrefl.geometry.render import render_points
from pocketrefl.geometry.light import _robust_mean_axis0
from pocketrefl.validate.errors import Metric
cap = Path(sys.argv[1]); D = pickle.load(open(sys.argv[2], "rb")); LP = pickle.load(open(sys.argv[3], "rb"))["lam_pts"]
refs, R, Rsat, nb, res, picks, brdfs = D["refs"], D["R"], D["Rsat"], D["nb"], D["res"], D["picks"], D["brdfs"]
light, chart = refs.light, refs.chart
whole = Metric(chart)
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]])
texels = np.array(sorted({p for _, p, _ in picks}))
def variant(ends):
    E, _ = render_points(LP, refs.camera.eye, ends, light.brdf_params, irradiance_only=True)
    el = _robust_mean_axis0(E)
    # tile_specular only sets the support threshold: keep the estimate's
    lt = dataclasses.replace(light, ends=ends, lambertian_irradiance=el)
    return L.LocalReferences(refs.camera, lt, refs.gains, refs.resolution, chart)
def evaluate(rf, label):
    x, _ = solve_texels(rf, texels, R, Rsat, res, nb, len(chart.specular), S.solve_pixels_local)
    pos = {int(p): i for i, p in enumerate(texels)}
    po, pw = {}, {}
    for name, p, met in picks:
        po.setdefault(name, []).append(met.errors(brdfs[name], x[pos[p]][None])[0])
        pw.setdefault(name, []).append(whole.errors(brdfs[name], x[pos[p]][None])[0])
    o = np.array([np.mean(v) for v in po.values()]); w = np.array([np.mean(v) for v in pw.values()])
    print(f"{label:22s} observed {100*o.mean():6.2f} / {100*o.max():7.2f}   whole {100*w.mean():7.1f} / {100*w.max():7.1f}", flush=True)
    return {k: (float(np.mean(po[k])), float(np.mean(pw[k]))) for k in po}
out = {"est": evaluate(variant(light.ends), "estimated (auto step)"), "true": evaluate(variant(true), "true path")}
for k, e in (pickle.load(open(sys.argv[5], "rb")) if len(sys.argv) > 5 else {}).items():
    d = e.mean(1) - true.mean(1)
    print(k, "path rms y %.1f z %.1f" % (np.sqrt((d[:, 1]**2).mean()), np.sqrt((d[:, 2]**2).mean())))
    out[k] = evaluate(variant(e), k[:22])
pickle.dump(out, open(sys.argv[4], "wb"))
for k in sorted(out["est"], key=lambda k: -abs(out["true"][k][1] - out["est"][k][1]))[:8]:
    print(f"  {k:26s} obs {100*out['est'][k][0]:6.2f} -> {100*out['true'][k][0]:6.2f}  whole {100*out['est'][k][1]:7.1f} -> {100*out['true'][k][1]:7.1f}")
