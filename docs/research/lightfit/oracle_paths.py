"""Local references with other light paths (true, scaled): fit error and residual.

usage: oracle_paths.py CAPTURE RESOLUTION OUT.pkl
"""
import sys, pickle, json, dataclasses, numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import run_recording_solve, solve_texels  # noqa: E402
import pocketrefl.reconstruct.solve as S
from pocketrefl.reconstruct import locality as L
from pocketrefl.geometry.light import _TileModel, _robust_mean_axis0
from pocketrefl.capture.sample import TILE_INSET
from pocketrefl.brdf.split import split
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors

cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = sys.argv[3]
r, saved, R, Rsat = run_recording_solve(cap, res)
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
    x, sr = solve_texels(rf, texels, R, Rsat, res, saved["nb"], len(chart.specular),
                         S.solve_pixels_local)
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
