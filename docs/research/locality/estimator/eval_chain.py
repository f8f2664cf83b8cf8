"""Gain form + exposure-aware ambient subtraction: with the estimated geometry and beta (from the
raw-ratio fit), the per-frame exposure ratio k_c(t) = e(t)wb_c(t)/(e(1)wb_c(1)) = v_L,c(t) beta_c /
(rad_L,c(t) + beta_c o_L,c) follows, and every sequence (tiles, target) is re-calibrated as
r = d_L (v - k o) / (v_L - k o_L) instead of Eq. 5's d_L (v - o) / (v_L - o_L).
usage: python eval_chain.py tag   (beta read from fit_{tag}.log)"""
import sys, re, json, time, numpy as np
sys.path.insert(0, "/tmp/loc"); sys.path.insert(0, "/tmp/loc2")
from oracle_lib import Geometry, iq_mean
from camest import CameraEstimate
from lightfit import TileModelRaw
from pocketrefl.svbrdf import load
from pocketrefl.validate import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors, Metric, coefficients
from pocketrefl.validate.groundtruth import ObservedGeometry
from pocketrefl.reconstruct.solve import solve_pixels
from pocketrefl.svbrdf.svbrdf import lobe_norms
from pocketrefl.brdf.split import split
from pocketrefl.capture.spec import load_capture
from pocketrefl.capture.sample import sample_capture
CAP = "/tmp/rc/demo/capture"; tag = sys.argv[1]
beta = np.array([float(v) for v in re.search(r"beta \[([^\]]+)\]", open(f"/tmp/loc2/fit_{tag}.log").read()).group(1).split()])
e = np.load(f"/tmp/loc2/light_est_{tag}.npz"); ends, eye = np.ascontiguousarray(e["ends"]), np.asarray(e["eye"], float)
d = np.load("/tmp/loc/stage1.npz"); fi = d["frame_indices"]; T = len(fi)
raw = np.load("/tmp/loc2/raw_tiles.npz"); names = list(raw["names"]); L = names.index("spectralon")
s = sample_capture(load_capture(CAP), resolution=128, progress=False)
o_t = np.asarray(s.light_off.target, float); vL, oL = raw["tiles"][L].astype(float), raw["off"][L].astype(float)
dL = np.array([0.8, 0.8, 0.8])
cam = CameraEstimate(CAP); cam.eye = eye
m = TileModelRaw(cam, cam.chart, step=4); m.dL = dL
_, radL = m(ends)
k = vL * beta[None] / (radL + beta[None] * oL[None])                     # (T, 3)
sens = json.load(open(f"{CAP}/ground_truth/sensor.json"))["frames"]     # score only
k_true = np.array([f["exposure"] * np.array(f["wb"]) for f in sens])[fi] / (sens[0]["exposure"] * np.array(sens[0]["wb"]))
print("exposure ratio k: rel err median %.4f max %.4f; range true %.2f..%.2f" % (np.median(np.abs(k / k_true - 1)), np.abs(k / k_true - 1).max(), k_true.min(), k_true.max()))
den = vL - k * oL[None]
tiles_c = dL * (raw["tiles"].astype(float) - k[None] * raw["off"].astype(float)[:, None]) / den[None]
# target raw from the stored calibrated values: v = o + r (v_L - o_L) / d_L
tgt_cal = d["target"]; tval = d["target_valid"]
g = Geometry(frame_indices=fi); g.i0, g.tol = 1.0, 1e-7 / 2500.0
g.chart_origin = np.asarray(e["chart_origin"], float); g.target_origin = np.array([-50.0, -50.0]); g.size_mm = np.array([100.0, 100.0])
sv0 = load("/tmp/loc/out_base"); gt = load_ground_truth(CAP); ry, rx = sv0.resolution
aux = np.load("/tmp/loc/stage2_N150_aux.npz"); subset, mats = aux["subset"], aux["mats"]
r_, c_ = np.divmod(subset, rx); pts = g.texel_world(r_, c_, sv0.resolution)
nb = d["nb"]; lam = next(t for t in g.chart.tiles if t.role == "lambertian")
tv = ~raw["sat"]
def bmeas(tl):
    B = np.empty((len(g.spec), T)); S = np.empty((len(g.spec), T), bool)
    for j, t in enumerate(g.spec):
        i = names.index(t.name); sp = split(t.brdf)
        B[j] = (tl[i] - sp.d[None]).sum(1) / float(np.sum(sp.s)); S[j] = ~(tv[i] & tv[L])
    return B, S
E_x, S_x = g.render(pts, ends=ends, eye=eye)
E_Lp, _ = g.render(g.tile_points(lam), ends=ends, eye=eye, P=g.P[:1], width=g.width[:1]); E_L = iq_mean(E_Lp, 0)
B_tile = np.empty((len(g.spec), T))
for j, t in enumerate(g.spec):
    _, S_t = g.render(g.tile_points(t), ends=ends, eye=eye, P=g.P[j:j + 1], width=g.width[j:j + 1])
    B_tile[j] = np.pi * iq_mean(S_t[:, 0].sum(-1), 0) / E_L / g.s_sum[j]
a_x = E_x / E_L[None]; B_x = np.pi * S_x.sum(-1) / E_L[None, None] / g.s_sum[None, :, None]; del S_x
geo = ObservedGeometry.load(CAP); norms = lobe_norms(sv0.chart); obs0 = ObservedErrors(sv0, gt, CAP); X0 = coefficients(sv0)
obs_metrics = {int(p): Metric(sv0.chart, directions=geo.at(((p % rx + 0.5) / rx * 100, (p // rx + 0.5) / ry * 100), frame_step=3), norms=norms) for p in subset}
def evaluate(x):
    out = {}
    for mi, name in enumerate(gt.names):
        ps = subset[mats == mi]; brdf = gt.brdfs[mi]
        out[name] = dict(demo_obs=100 * np.mean([mt.errors(brdf, x[p][None])[0] for p, mt in obs0.picks[mi]]),
                         obs_sub=100 * np.mean([obs_metrics[int(p)].errors(brdf, x[p][None])[0] for p in ps]))
    return out
def put(x, p, so):
    x[p] = 0.0; x[p, :, 0] = so.diffuse[0]; mem = so.members[0]; ok = mem >= 0
    xp = x[p]; xp[:, 1 + mem[ok]] = so.specular[0][:, None] * so.lobe_weights[0][ok][None, :]
res = {}
for variant in ("eq5", "k-corrected"):
    if variant == "eq5":
        Bm, Bs = bmeas(d["tiles"].astype(float))
    else:
        Bm, Bs = bmeas(tiles_c)
    gain = np.array([np.sum((B_tile[j] * Bm[j])[~Bs[j]]) / np.sum((B_tile[j] ** 2)[~Bs[j]]) for j in range(len(g.spec))])
    x = X0.copy()
    for q, p in enumerate(subset):
        rc = np.asarray(tgt_cal[p], float)
        if variant != "eq5":
            v = o_t[p][None] + rc * (vL - oL[None]) / dL
            rc = dL * (v - k * o_t[p][None]) / den
        put(x, p, solve_pixels(a_x[q], gain[:, None] * B_x[q], rc[None], R_sat=(~tval[p])[None], neighbourhoods=nb))
    v_ = res[variant] = evaluate(x); o = [v_[n]["demo_obs"] for n in gt.names]
    print(f"{variant:12s} gains {np.round(gain, 3).tolist()}\n{variant:12s} " + " ".join(f"{n[:10]}:{v_[n]['demo_obs']:5.1f}" for n in gt.names)
          + f"   demo mean {np.mean(o):.2f} worst {np.max(o):.2f} | sub {np.mean([v_[n]['obs_sub'] for n in gt.names]):.2f}", flush=True)
json.dump(res, open(f"/tmp/loc2/eval_chain_{tag}.json", "w"), indent=1)
