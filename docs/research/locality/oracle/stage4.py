"""Stage 4: the oracle with the capture's exact measurement chain.  Stage 2 showed that the
chart tiles' measured b_j are ~8 % above the model for sharp lobes: the light-off frame is
taken at frame 1's exposure (1.83) while auto-exposure drops to 0.44 near the highlights, so
the ambient is over-subtracted, most of all from the Lambertian tile.  Here every reference
response is modelled through the same chain as the measurement:
  v_c(t) = e(t) wb_c(t) (rad_c(t) + amb_c),   v_off,c = e(1) wb_c(1) amb_c
  r_c(t) = d_L,c (v_c(t) - v_off,c) / (v_L,c(t) - v_L,off,c)                  (Eqs. 5 and x d_L)
  amb = (d + s_dir(wo)) E_a / pi  (the simulator's ambient), a(x) = the chain for a unit
  Lambertian at x, b_j(x) = sum_c (r_j,c(x) - d_j,c a_c(x)) / sum_c s_j,c      (Eq. 13)
Variants (same subset as stage 2):
  C0 control   chain at the tiles (tile-area), the pipeline's tile warps, aligned target, a = 1
  C1 oracle    chain at x, a(x); measured target unaligned
  C1a1         C1 with a = 1
  C2 shift     chain at the tiles, per-(x, j) best shift along the light's y, a(x)
  C3 shift+gain
  C1k23        C1 with one neighbourhood of all 23 references
"""
import sys, json, time, numpy as np
sys.path.insert(0, "/tmp/loc")
from oracle_lib import Geometry, iq_mean
from pocketrefl.svbrdf import load
from pocketrefl.validate import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors, Metric, coefficients
from pocketrefl.validate.groundtruth import ObservedGeometry
from pocketrefl.reconstruct.solve import solve_pixels
from pocketrefl.svbrdf.svbrdf import lobe_norms
from pocketrefl.brdf.split import split
from pocketrefl.align.dtw import align_batch
from pocketrefl.simulate import _kernels as K

N = int(sys.argv[1]) if len(sys.argv) > 1 else 150
CAP = "/tmp/rc/demo/capture"
t00 = time.time()
d = np.load("/tmp/loc/stage1.npz"); fi = d["frame_indices"]
g = Geometry(frame_indices=fi)
sv0 = load("/tmp/loc/out_base"); gt = load_ground_truth(CAP)
ry, rx = sv0.resolution
aux = np.load(f"/tmp/loc/stage2_N{N}_aux.npz"); subset, mats = aux["subset"], aux["mats"]
r_, c_ = np.divmod(subset, rx); pts = g.texel_world(r_, c_, sv0.resolution)
names = list(d["tile_names"]); tiles, tv = d["tiles"], d["tiles_valid"]
tgt, tval = d["target"], d["target_valid"]; nb = d["nb"]; T = len(fi); J = len(g.spec)
sens = json.load(open(f"{CAP}/ground_truth/sensor.json"))["frames"]
e = np.array([f["exposure"] for f in sens]); wb = np.array([f["wb"] for f in sens])
ew = e[fi][:, None] * wb[fi]                 # (T, 3) gain of the lit frames
ew_off = e[0] * wb[0]                        # (3,) of the light-off frame
Ea = json.load(open(f"{CAP}/ground_truth/scene.json"))["ambient_irradiance"]
lam = next(t for t in g.chart.tiles if t.role == "lambertian")
dL = np.asarray(lam.brdf.diffuse, float)
sp_ = [split(t.brdf) for t in g.spec]
dj = np.array([s.d for s in sp_]); sj = np.array([s.s for s in sp_])

def s_dir(j, w):
    f = np.empty(3); w = w / np.linalg.norm(w)
    K.specular_albedo(g.P[j], w[0], w[1], w[2], g.width[j], 256, 64, f); return f.copy()
wo_t = g.eye - np.array([0.0, 0.0, 0.0])                      # target centre
amb_t = np.array([(dj[j] + s_dir(j, wo_t)) * Ea / np.pi for j in range(J)])   # (J, 3)
ambL = dL * Ea / np.pi

E_Lp, _ = g.render(g.tile_points(lam), P=g.P[:1], width=g.width[:1]); E_L = iq_mean(E_Lp, 0)
den = ew * (dL[None] * E_L[:, None] / np.pi + ambL[None]) - ew_off[None] * ambL[None]   # (T, 3)

def chain_b(E, S, amb):
    """E (T,), S (J, T, 3) light-only specular radiance, amb (J, 3) -> a_c (T,3), b (J, T)."""
    a = (ew * (E[:, None] / np.pi + Ea / np.pi) - ew_off[None] * Ea / np.pi) / den * dL[None]  # unit Lambertian
    rad = dj[:, None, :] * E[None, :, None] / np.pi + S                                       # (J, T, 3)
    r = (ew[None] * (rad + amb[:, None, :]) - ew_off[None, None] * amb[:, None, :]) / den[None] * dL[None, None]
    b = (r - dj[:, None, :] * a[None]).sum(-1) / sj.sum(1)[:, None]
    return a, b

t0 = time.time()
E_x, S_x = g.render(pts)
B_tile = np.empty((J, T)); 
for j, t in enumerate(g.spec):
    tp = g.tile_points(t)
    E_t, S_t = g.render(tp, P=g.P[j:j + 1], width=g.width[j:j + 1])
    wo_j = g.eye - np.array([*tp.mean(0), 0.0])
    amb_j = (dj[j] + s_dir(j, wo_j)) * Ea / np.pi
    # the tile's IQ mean is over pixels of the full chain; per point then IQ mean
    rows = []
    for k in range(len(tp)):
        Sk = np.zeros((J, T, 3)); Sk[j] = S_t[k, 0]
        ambk = amb_t.copy(); ambk[j] = amb_j
        rows.append(chain_b(E_t[k], Sk, ambk)[1][j])
    B_tile[j] = iq_mean(np.array(rows), 0)
print("render", time.time() - t0)
sane = {}
for j, t in enumerate(g.spec):
    i = names.index(t.name)
    bm = (tiles[i].astype(float) - sp_[j].d[None]).sum(1) / float(np.sum(sp_[j].s)); v = tv[i]
    gn = np.sum((B_tile[j] * bm)[v]) / np.sum((B_tile[j] ** 2)[v])
    sane[t.name] = (round(float(np.linalg.norm((bm - B_tile[j])[v]) / np.linalg.norm(bm[v])), 4), round(float(gn), 4))
print("chain model vs measured tile b_j: (rel diff, gain)", sane)

# aligned-target control
ref = names.index(str(d["reference"])); rowsJ = [names.index(t.name) for t in g.spec]
cal_r = np.zeros((len(names), T, 3), np.float32)
for j, i in enumerate(rowsJ): cal_r[i] = B_tile[j][:, None] / 3.0
al = align_batch(d["tiles_match"][ref], d["tiles_match"], cal_r, flags=~d["tiles_valid"])
B_c0 = np.stack([al.warped[i].sum(-1) for i in rowsJ]).astype(float)
R_al = np.load("/tmp/loc/R_aligned.npy", mmap_mode="r"); R_sat = np.load("/tmp/loc/R_sat.npy", mmap_mode="r")

yc = g.ends[:, :, 1].mean(1); ygrid = np.arange(yc[0], yc[-1], 0.5)
Bt_y = np.stack([np.interp(ygrid, yc, b) for b in B_tile]); nfft = 2 * len(ygrid)
Ft = np.conj(np.fft.rfft(Bt_y, nfft)); maxlag = 400
lags = np.concatenate([np.arange(0, maxlag + 1), np.arange(-maxlag, 0)])
def shifted(bx, j):
    c = np.fft.irfft(np.fft.rfft(np.interp(ygrid, yc, bx), nfft) * Ft[j], nfft)
    cc = np.concatenate([c[:maxlag + 1], c[-maxlag:]]); k = int(np.argmax(cc))
    km, kp = (k - 1) % len(cc), (k + 1) % len(cc); dn = cc[km] - 2 * cc[k] + cc[kp]
    fr = 0.5 * (cc[km] - cc[kp]) / dn if dn < 0 else 0.0
    return np.interp(yc - (lags[k] + fr) * 0.5, ygrid, Bt_y[j], left=0.0, right=0.0), (lags[k] + fr) * 0.5

X0 = coefficients(sv0)
def put(x, p, so):
    x[p] = 0.0; x[p, :, 0] = so.diffuse[0]; mem = so.members[0]; ok = mem >= 0
    xp = x[p]; xp[:, 1 + mem[ok]] = so.specular[0][:, None] * so.lobe_weights[0][ok][None, :]
V = ["C0", "C1", "C1a1", "C2", "C3", "C1k23"]
xs = {v: X0.copy() for v in V}
allnb = np.arange(J)[None]; ones = np.ones(T)
gains, shifts = np.zeros((len(subset), J)), np.zeros((len(subset), J))
t0 = time.time()
for q, p in enumerate(subset):
    a_c, Bx = chain_b(E_x[q], S_x[q], amb_t); a = a_c.mean(1)
    Rm = np.asarray(tgt[p], float)[None]; Rs = (~tval[p])[None]
    put(xs["C0"], p, solve_pixels(ones, B_c0, np.asarray(R_al[p], float)[None], R_sat=np.asarray(R_sat[p])[None], neighbourhoods=nb))
    put(xs["C1"], p, solve_pixels(a, Bx, Rm, R_sat=Rs, neighbourhoods=nb))
    put(xs["C1a1"], p, solve_pixels(ones, Bx, Rm, R_sat=Rs, neighbourhoods=nb))
    put(xs["C1k23"], p, solve_pixels(a, Bx, Rm, R_sat=Rs, neighbourhoods=allnb))
    B2 = np.empty_like(Bx); B3 = np.empty_like(Bx)
    for j in range(J):
        bs, dy = shifted(Bx[j], j); gn = float(bs @ Bx[j] / max(bs @ bs, 1e-30))
        B2[j] = bs; B3[j] = gn * bs; gains[q, j] = gn; shifts[q, j] = dy
    put(xs["C2"], p, solve_pixels(a, B2, Rm, R_sat=Rs, neighbourhoods=nb))
    put(xs["C3"], p, solve_pixels(a, B3, Rm, R_sat=Rs, neighbourhoods=nb))
print("solves", time.time() - t0)

geo = ObservedGeometry.load(CAP); norms = lobe_norms(sv0.chart)
obs_metrics = {}
for p in subset:
    r, c = divmod(int(p), rx)
    obs_metrics[int(p)] = Metric(sv0.chart, directions=geo.at(((c + 0.5) / rx * 100, (r + 0.5) / ry * 100), frame_step=3), norms=norms)
m80 = Metric(sv0.chart, max_angle_deg=80); obs0 = ObservedErrors(sv0, gt, CAP)
def evaluate(x):
    out = {}
    for m, name in enumerate(gt.names):
        ps = subset[mats == m]; brdf = gt.brdfs[m]
        out[name] = dict(demo_obs=100 * np.mean([mt.errors(brdf, x[p][None])[0] for p, mt in obs0.picks[m]]),
                         obs_sub=100 * np.mean([obs_metrics[int(p)].errors(brdf, x[p][None])[0] for p in ps]),
                         th80=100 * m80.errors(brdf, x[ps]).mean())
    return out
results = {"V0": evaluate(X0)}
for v in V: results[v] = evaluate(xs[v])
json.dump(dict(results=results, sanity=sane, gains=np.percentile(gains, [5, 50, 95]).tolist(),
               shift_abs_mm=float(np.abs(shifts).mean())), open(f"/tmp/loc/stage4_N{N}.json", "w"), indent=1)
print(f"\n{'variant':8s} " + " ".join(f"{n[:12]:>16s}" for n in gt.names) + "   mean(demo/sub/th80)   worst(demo/sub)")
for k, v in results.items():
    print(f"{k:8s} " + " ".join(f"{v[n]['demo_obs']:5.1f}/{v[n]['obs_sub']:4.1f}/{v[n]['th80']:4.0f}" for n in gt.names)
          + "   " + "/".join(f"{np.mean([v[n][m] for n in gt.names]):4.1f}" for m in ("demo_obs", "obs_sub", "th80"))
          + "   " + "/".join(f"{np.max([v[n][m] for n in gt.names]):4.1f}" for m in ("demo_obs", "obs_sub")))
print("gains p5/50/95", np.percentile(gains, [5, 50, 95]).round(3), "mean |shift| mm", np.abs(shifts).mean().round(1))
print("total", time.time() - t00)
