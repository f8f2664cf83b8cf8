"""Local references with other light paths (true, scaled): fit error and residual.

usage: oracle_paths.py CAPTURE RESOLUTION OUT.pkl
"""
import sys, pickle, json, dataclasses, numpy as np
from pathlib import Path
import pocketrefl.pipeline as PL
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L
from pocketrefl.geometry.light import _TileModel, _robust_mean_axis0
from pocketrefl.capture.sample import TILE_INSET
from pocketrefl.brdf.split import split
from pocketrefl.pipeline import reconstruct
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors

cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = sys.argv[3]
saved = {}
orig_setup = PL.locality_setup
def setup(samples, chart, progress):
    r = orig_setup(samples, chart, progress)
    saved.update(samples=samples, chart=chart, refs=r[0])
    return r
PL.locality_setup = setup
orig = S.solve_pixels_local
parts = []
def wrap(a, B, R, **kw):
    parts.append((np.array(R, np.float32), np.array(kw["R_sat"])))
    saved["nb"] = kw["neighbourhoods"]
    return orig(a, B, R, **kw)
S.solve_pixels_local = wrap
r = reconstruct(cap, None, resolution=(res, res), progress=False, references="local", clipped="bound")
S.solve_pixels_local = orig
R = np.concatenate([p[0] for p in parts]); Rsat = np.concatenate([p[1] for p in parts])
gt = load_ground_truth(cap)
obs = ObservedErrors(r.svbrdf, gt, cap, frame_step=3)
samples, chart, refs = saved["samples"], saved["chart"], saved["refs"]
light = refs.light
model = _TileModel(refs.camera, chart, samples, 4, TILE_INSET)
model.set_log_roughness(light.log_roughness)
s_sum = np.array([float(np.sum(split(t.brdf).s)) for t in model.spec])
B_meas, B_sat = L.measured_tile_responses(samples, chart, light.exposure_ratio)
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]])
picks = [(m, p, met) for m, v in obs.picks.items() for p, met in v]
texels = np.array(sorted({p for _, p, _ in picks}))
def variant(ends):
    E, Sx = model.render(ends)
    el = _robust_mean_axis0(E[model.slices[0]])
    bt = np.empty((len(model.spec), ends.shape[0]))
    for j in range(len(model.spec)):
        bt[j] = np.pi * _robust_mean_axis0(Sx[model.slices[j + 1]].sum(-1)) / el
    bt /= s_sum[:, None]
    lt = dataclasses.replace(light, ends=ends, lambertian_irradiance=el, tile_specular=bt)
    g = L.reference_gains(bt, B_meas, B_sat)
    g = np.clip(g, *L.GAIN_RANGE)
    return L.LocalReferences(refs.camera, lt, g, refs.resolution, chart)
def evaluate(rf, label):
    a = np.empty((len(texels), R.shape[1])); B = np.empty((len(texels), len(chart.specular), R.shape[1]))
    for i, p in enumerate(texels):
        rr, cc = divmod(int(p), res)
        ai, Bi = rf.rows(rr, rr + 1, cc, cc + 1)
        a[i], B[i] = ai[0], Bi[0]
    L.leave_out_unobserved(B, ~Rsat[texels], rf.support)
    sr = orig(a, B, R[texels], R_sat=Rsat[texels], neighbourhoods=saved["nb"], clipped="bound")
    J = len(chart.specular)
    x = np.zeros((len(texels), 3, J + 1))
    x[:, :, 0] = sr.diffuse
    for i in range(len(texels)):
        for mbr, w in zip(sr.members[i], sr.lobe_weights[i]):
            if mbr >= 0: x[i, :, 1 + mbr] += sr.specular[i] * w
    pos = {int(p): i for i, p in enumerate(texels)}
    per = {}
    for m, p, met in picks:
        per.setdefault(gt.names[m], []).append(met.errors(gt.brdfs[m], x[pos[p]][None])[0])
    per = {k: float(np.mean(v)) for k, v in per.items()}
    vals = np.array(list(per.values()))
    print(f"{label:28s} observed mean {100*vals.mean():6.2f} worst {100*vals.max():7.2f} | residual sum {np.sum(sr.residual_rms**2):.4f} median rel {np.median(sr.residual_relative):.4f}", flush=True)
    return per, float(np.sum(sr.residual_rms**2))
results = {}
results["est"] = evaluate(refs, "estimated path (pipeline)")
results["est-rerendered"] = evaluate(variant(light.ends), "estimated, re-rendered")
results["true"] = evaluate(variant(true), "true path")
c = np.array([0.0, 0.0, 0.0])
for s in [0.94, 0.96, 0.97, 0.98, 0.99, 1.01]:
    results[f"scale{s}"] = evaluate(variant(c + s * (light.ends - c)), f"estimated x{s} about origin")
pickle.dump(results, open(out, "wb"))
