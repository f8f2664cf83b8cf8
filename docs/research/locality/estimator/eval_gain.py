"""Demo figures of the gain-form locality-aware references with an ESTIMATED geometry
(light path + camera + chart placement from light_est_{tag}.npz), on /tmp/loc's texel subset,
with /tmp/loc/stage3.py's evaluation code.  usage: python eval_gain.py tag [tag ...]"""
import sys, json, time, numpy as np
sys.path.insert(0, "/tmp/loc"); sys.path.insert(0, "/tmp/loc2")
from oracle_lib import Geometry, iq_mean
from pocketrefl.svbrdf import load
from pocketrefl.validate import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors, Metric, coefficients
from pocketrefl.validate.groundtruth import ObservedGeometry
from pocketrefl.reconstruct.solve import solve_pixels
from pocketrefl.svbrdf.svbrdf import lobe_norms
from pocketrefl.brdf.split import split

N = 150
CAP = "/tmp/rc/demo/capture"
tags = sys.argv[1:]
d = np.load("/tmp/loc/stage1.npz"); fi = d["frame_indices"]
g = Geometry(frame_indices=fi)           # holds the chart BRDFs; every geometric field is overridden below
g.i0, g.tol = 1.0, 1e-7 / 2500.0
from lightfit import perturb_roughness
perturb_roughness(g.P); g.width = np.ascontiguousarray(np.maximum(g.P[:, 7], 1e-3))
print("roughness m used:", np.round(g.P[:, 7], 4).tolist())
sv0 = load("/tmp/loc/out_base"); gt = load_ground_truth(CAP)
ry, rx = sv0.resolution
aux = np.load(f"/tmp/loc/stage2_N{N}_aux.npz"); subset, mats = aux["subset"], aux["mats"]
r_, c_ = np.divmod(subset, rx)
names = list(d["tile_names"]); tiles, tv = d["tiles"], d["tiles_valid"]
tgt, tval = d["target"], d["target_valid"]; nb = d["nb"]; T = len(fi)
lam = next(t for t in g.chart.tiles if t.role == "lambertian")
B_meas = np.empty((len(g.spec), T)); B_meas_sat = np.empty((len(g.spec), T), bool)
for j, t in enumerate(g.spec):
    i = names.index(t.name); sp = split(t.brdf)
    B_meas[j] = (tiles[i].astype(float) - sp.d[None]).sum(1) / float(np.sum(sp.s)); B_meas_sat[j] = ~tv[i]

geo = ObservedGeometry.load(CAP); norms = lobe_norms(sv0.chart)
obs_metrics = {}
for p in subset:
    r, c = divmod(int(p), rx)
    pt = ((c + 0.5) / rx * gt.size_mm[0], (r + 0.5) / ry * gt.size_mm[1])
    obs_metrics[int(p)] = Metric(sv0.chart, directions=geo.at(pt, frame_step=3), norms=norms)
m80 = Metric(sv0.chart, max_angle_deg=80)
obs0 = ObservedErrors(sv0, gt, CAP)
X0 = coefficients(sv0)
def evaluate(x):
    out = {}
    for m, name in enumerate(gt.names):
        ps = subset[mats == m]; brdf = gt.brdfs[m]
        demo = np.mean([metric.errors(brdf, x[p][None])[0] for p, metric in obs0.picks[m]])
        eo = np.mean([obs_metrics[int(p)].errors(brdf, x[p][None])[0] for p in ps])
        out[name] = dict(demo_obs=100 * demo, obs_sub=100 * eo, th80=100 * m80.errors(brdf, x[ps]).mean())
    return out
def put(x, p, so):
    x[p] = 0.0; x[p, :, 0] = so.diffuse[0]; mem = so.members[0]; ok = mem >= 0
    xp = x[p]; xp[:, 1 + mem[ok]] = so.specular[0][:, None] * so.lobe_weights[0][ok][None, :]

results = {}
for tag in tags:
    e = np.load(f"/tmp/loc2/light_est_{tag}.npz")
    ends, eye = np.ascontiguousarray(e["ends"]), np.asarray(e["eye"], float)
    if "lm" in e.files and np.any(e["lm"] != 0):
        g.P = np.ascontiguousarray(g.P.copy()); g.P[:, 7] *= np.exp(e["lm"]); g.width = np.ascontiguousarray(np.maximum(g.P[:, 7], 1e-3))
        print("using the fitted roughness:", np.round(g.P[:, 7], 4).tolist())
    g.chart_origin = np.asarray(e["chart_origin"], float)      # (chart R2 is identity here; checked in camest)
    g.target_origin = np.array([-50.0, -50.0]); g.size_mm = np.array([100.0, 100.0])
    pts = g.texel_world(r_, c_, sv0.resolution)
    t0 = time.time()
    E_x, S_x = g.render(pts, ends=ends, eye=eye)
    t_B = time.time() - t0
    E_Lp, _ = g.render(g.tile_points(lam), ends=ends, eye=eye, P=g.P[:1], width=g.width[:1]); E_L = iq_mean(E_Lp, 0)
    B_tile = np.empty((len(g.spec), T))
    for j, t in enumerate(g.spec):
        _, S_t = g.render(g.tile_points(t), ends=ends, eye=eye, P=g.P[j:j + 1], width=g.width[j:j + 1])
        B_tile[j] = np.pi * iq_mean(S_t[:, 0].sum(-1), 0) / E_L / g.s_sum[j]
    a_x = E_x / E_L[None]; B_x = np.pi * S_x.sum(-1) / E_L[None, None] / g.s_sum[None, :, None]; del S_x
    gain = np.array([np.sum((B_tile[j] * B_meas[j])[~B_meas_sat[j]]) / np.sum((B_tile[j] ** 2)[~B_meas_sat[j]])
                     for j in range(len(g.spec))])
    x = X0.copy()
    for q, p in enumerate(subset):
        Rm = np.asarray(tgt[p], float)[None]; Rs = (~tval[p])[None]
        put(x, p, solve_pixels(a_x[q], gain[:, None] * B_x[q], Rm, R_sat=Rs, neighbourhoods=nb))
    results[tag] = evaluate(x)
    v = results[tag]
    o = [v[n]["demo_obs"] for n in gt.names]
    print(f"{tag:14s} B(x) render {t_B:.1f}s for {len(pts)} texels ({1e3 * t_B / len(pts):.1f} ms/texel); gains {np.round(gain, 3).tolist()}")
    print(f"{tag:14s} " + " ".join(f"{n[:10]}:{v[n]['demo_obs']:5.1f}" for n in gt.names)
          + f"   demo mean {np.mean(o):.2f} worst {np.max(o):.2f} | sub {np.mean([v[n]['obs_sub'] for n in gt.names]):.2f}"
          + f" th80 {np.mean([v[n]['th80'] for n in gt.names]):.1f}", flush=True)
    json.dump(results, open(f"/tmp/loc2/eval_{'_'.join(tags)}.json", "w"), indent=1)
