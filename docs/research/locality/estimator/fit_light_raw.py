"""Estimate the light path from the capture alone; score against the ground truth (score only).
usage: python fit_light.py [corner_noise_px] [tag]   -> /tmp/loc2/light_est_{tag}.npz"""
import sys, json, time, numpy as np
sys.path.insert(0, "/tmp/loc2")
from camest import CameraEstimate
from lightfit import TileModel, LightFit, ends_from, TileModelRaw, LightFitRaw, LightFitRawM

CAP = "/tmp/rc/demo/capture"
noise = float(sys.argv[1]) if len(sys.argv) > 1 else 0.0
tag = sys.argv[2] if len(sys.argv) > 2 else "est"
import os
SIGZ = float(os.environ.get("SIGZ", "0")) or None
NZ = int(os.environ.get("NZ", "15")); NYAW = int(os.environ.get("NYAW", "15")); NY = int(os.environ.get("NY", "45")); LAM = float(os.environ.get("LAM", "1"))
print("options: SIGZ", SIGZ, "NZ", NZ, "NYAW", NYAW, "NY", NY, "corner noise", noise)
t00 = time.time()
d = np.load("/tmp/loc/stage1.npz")
cam = CameraEstimate(CAP, corner_noise_px=noise, seed=int(os.environ.get("CAMSEED", "3")))
names = list(d["tile_names"])
model = TileModel(cam, cam.chart, step=int(os.environ.get("STEP", "4")))
rows = [names.index(t.name) for t in model.spec]
meas = d["tiles"][rows].astype(float); val = d["tiles_valid"][rows].copy()
T = meas.shape[1]
tt = np.arange(T, dtype=float)

# ---- initialisation from the sharp tiles' highlight times + a grid over a constant height -----
sharp = [j for j in range(len(model.spec)) if model.P[j, 7] < 0.05]
cen = np.array([cam.chart_to_world(np.mean(np.reshape(t.rect_mm, (2, 2)), 0)) for t in model.spec])
tj = []
for j in sharp:
    s = meas[j].sum(-1).copy(); mx = s[val[j]].max(); s[~val[j]] = mx
    k = np.nonzero(s > 0.5 * mx)[0]; w = s[k]
    tj.append(np.sum(k * w) / np.sum(w))
tj = np.array(tj)
eye = cam.eye
allx = np.r_[cam.chart_to_world([[0, 0], list(cam.chart.size_mm)])[:, 0], -cam.size[0] / 2, cam.size[0] / 2]
x0 = 0.5 * (allx.min() + allx.max())
print(f"camera: f {cam.f:.1f}, eye {eye.round(2)}; x0 {x0:.1f}; sharp tiles {len(sharp)}, highlight frames {np.sort(tj).round(0)}")

def init_path(z0):
    py = cen[sharp, 1]
    yL = py - (eye[1] - py) * z0 / eye[2]
    A = np.c_[np.ones_like(tj), tj]
    c = np.linalg.lstsq(A, yL, rcond=None)[0]
    return c[0] + c[1] * tt, np.full(T, z0)

fit0 = LightFit(model, meas, val, n_y=3, n_z=1, fit_x=False)
best = None
for z0 in (500, 700, 900, 1100, 1300, 1600, 2000):
    y, z = init_path(z0)
    p = fit0.best_gains(fit0.pack(x0, y, z))
    c = 0.5 * np.sum(fit0.fun(p) ** 2)  # 2 renders
    print(f"  z0 {z0}: cost {c:.4g}  y(0) {y[0]:.0f} y(T) {y[-1]:.0f}")
    if best is None or c < best[0]: best = (c, z0, y, z)
_, z0, y, z = best
print("init z0", z0, f"({time.time() - t00:.1f}s)")

# ---- coarse to fine --------------------------------------------------------------------------
stages = [dict(n_y=6, n_z=1, n_yaw=0, fit_x=False, nfev=15),
          dict(n_y=15, n_z=3, n_yaw=0, fit_x=True, nfev=15),
          dict(n_y=NY, n_z=NZ, n_yaw=NYAW, fit_x=True, nfev=30)]
xc, yaw, lg, lb, lm = x0, np.zeros(T), None, None, None
FITM = float(os.environ.get('FITM', '0'))
raw = np.load("/tmp/loc2/raw_tiles.npz"); rn = list(raw["names"]); assert rn == names
rmodel = TileModelRaw(cam, cam.chart, step=int(os.environ.get("STEP", "4"))); rmodel.dL = np.asarray(rmodel.lam.brdf.diffuse, float)
L = rn.index(rmodel.lam.name)
v, vL, o, oL = raw["tiles"][rows], raw["tiles"][L], raw["off"][rows], raw["off"][L]
valr = (~raw["sat"][rows]) & (~raw["sat"][L])[None]
for si, st in enumerate(stages):
    use_m = FITM > 0 and si == len(stages) - 1
    Cls = LightFitRawM if use_m else LightFitRaw
    kwm = dict(sig_m=FITM) if use_m else {}
    f = Cls(rmodel, v, vL, o, oL, valr, rmodel.dL, n_y=st["n_y"], n_z=st["n_z"], n_yaw=st["n_yaw"], fit_x=st["fit_x"], sig_z=SIGZ, lam_smooth=LAM, **kwm)
    p = f.pack(xc, y, z, yaw, lg, lb) if not use_m else f.pack(xc, y, z, yaw, lg, lb, lm)
    if lg is None: p = f.best_gains(p)
    t0 = time.time(); nr0 = model.n_render
    t0 = time.time(); nr0 = rmodel.n_render
    p, r = f.solve(p, max_nfev=st["nfev"])
    if use_m:
        lm = p[-f.J:]; p = p[:-f.J]
        print("fitted log roughness vs spec:", np.round(lm, 3).tolist())
    xc, y, z, yaw = f.path(p); lg = p[-3 - f.J:-3]; lb = p[-3:]
    print(f"stage {st}: cost {r.cost:.4g} nfev {r.nfev} renders {rmodel.n_render - nr0} ({time.time() - t0:.1f}s)", flush=True)
t_est = time.time() - t00
ends_est = ends_from(xc, y, z, yaw)

# ---- score (ground truth used ONLY here) ------------------------------------------------------
lp = json.load(open(f"{CAP}/ground_truth/light_path.json"))
ends_gt = np.array([[fr["p0"], fr["p1"]] for fr in lp["frames"]], float)[d["frame_indices"]]
cg = ends_gt.mean(1); ax = ends_gt[:, 1] - ends_gt[:, 0]; yaw_gt = np.arctan2(ax[:, 1], ax[:, 0])
ey, ez = y - cg[:, 1], z - cg[:, 2]
print(f"estimation {t_est:.1f}s, {model.n_render + rmodel.n_render} renders ({model.t_render + rmodel.t_render:.1f}s rendering); beta {np.exp(lb)}")
print(f"x_c est {xc:.2f} (true {cg[:, 0].mean():.2f}); gains {np.round(np.exp(lg), 3).tolist()}")
for nm, e in (("y", ey), ("z", ez)):
    print(f"{nm} error mm: mean {e.mean():+.2f}  rms {np.sqrt((e ** 2).mean()):.2f}  |max| {np.abs(e).max():.2f}  "
          f"p95 {np.percentile(np.abs(e), 95):.2f}; in the highlight band (frames {int(tj.min())}-{int(tj.max())}) "
          f"rms {np.sqrt((e[int(tj.min()):int(tj.max())] ** 2).mean()):.2f}")
# the quantity the references really depend on near the chart: the mirror point of a plane point
for py in (-50.0, 0.0, 50.0):
    m_est = py - (eye[1] - py) * 0 + 0  # placeholder for clarity
print("y err by frame decile (rms):", [round(float(np.sqrt((q ** 2).mean())), 2) for q in np.array_split(ey, 10)])
print("z err by frame decile (rms):", [round(float(np.sqrt((q ** 2).mean())), 2) for q in np.array_split(ez, 10)])
np.savez(f"/tmp/loc2/light_est_{tag}.npz", ends=ends_est, eye=cam.eye, f=cam.f, xc=xc, y=y, z=z, yaw=yaw, gains=np.exp(lg),
         chart_origin=cam.chart_origin, chart_R2=cam.chart_R2, t_est=t_est, ey=ey, ez=ez, corner_noise=noise, lm=np.zeros(len(lg)) if lm is None else lm)
print("total", time.time() - t00)
