"""Prototype: refine the light path by the target texels' own fit residual (variable projection)."""
import sys, pickle, json, dataclasses, time, numpy as np
from pathlib import Path
from scipy.optimize import least_squares, nnls
from pocketrefl.geometry import render_points
from pocketrefl.geometry.light import _TileModel, _robust_mean_axis0, _bspline_basis
from pocketrefl.capture.sample import TILE_INSET
from pocketrefl.brdf.split import split
from pocketrefl.reconstruct import locality as L
import pocketrefl.reconstruct.solve as S

# usage: refine_by_target.py CAPTURE DUMP.pkl N_INTERVALS N_TEXELS LAMBERTIAN.pkl OUT.pkl
cap = Path(sys.argv[1]); D = pickle.load(open(sys.argv[2], "rb")); NI = int(sys.argv[3]); NT = int(sys.argv[4])
refs, R, Rsat, nb, res = D["refs"], D["R"], D["Rsat"], D["nb"], D["res"]
light, cam, chart = refs.light, refs.camera, refs.chart
T = R.shape[1]
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]])
def path_err(ends):
    d = ends.mean(1) - true.mean(1); return np.sqrt((d[:, 1:] ** 2).mean(0))
print("initial path rms y/z", path_err(light.ends))
lum = R.mean(2); ok = ~Rsat
score = np.where(ok.all(1), lum.max(1) / np.maximum(np.median(lum, 1), 1e-6), 0)
grid = np.arange(res * res).reshape(res, res)
bs = res // int(np.sqrt(NT))
sel = []
for i in range(0, res, bs):
    for j in range(0, res, bs):
        blk = grid[i:i + bs, j:j + bs].ravel()
        sel.append(blk[np.argmax(score[blk])])
sel = np.array(sel)
print("texels", len(sel), "score median", np.median(score[sel]))
rr, cc = np.divmod(sel, res)
pts = np.stack([cam.texel_points((res, res), np.array([r]), np.array([float(c)])).reshape(2) for r, c in zip(rr, cc)])
EL0 = light.lambertian_irradiance
scale = np.pi * refs.gains / np.array([float(np.sum(split(t.brdf).s)) for t in chart.specular])
basis = _bspline_basis(T, NI)
nc = basis.shape[1]
# fixed members from a first solve
def responses(ends, pts_):
    E, Sx = render_points(pts_, cam.eye, ends, light.brdf_params)
    return E, Sx.sum(axis=3) * scale[None, :, None]
def lam_EL(ends):
    E, _ = render_points(LP, cam.eye, ends, light.brdf_params, irradiance_only=True)
    return _robust_mean_axis0(E)
# the Lambertian tile's points of the light fit (lambertian_points.py): E_L at any path
LP = pickle.load(open(sys.argv[5], "rb"))["lam_pts"]
print("lambertian points", LP.shape)
EL_check = lam_EL(light.ends)
print("E_L reproduced to", np.max(np.abs(EL_check / EL0 - 1)))
E0, S0 = responses(light.ends, pts)
a0 = E0 / EL0; B0 = S0 / EL0[None, None]
sr = S.solve_pixels_local(a0, B0, R[sel], R_sat=Rsat[sel], neighbourhoods=nb, clipped="drop")
members = [np.r_[0, 1 + m[m >= 0]] for m in sr.members]
def ends_of(theta):
    dy = basis @ theta[:nc]; dz = basis @ theta[nc:2 * nc]
    e = light.ends.copy(); e[:, :, 1] += dy[:, None]; e[:, :, 2] += dz[:, None]; return e
PRIOR = 20.0
def resid(theta):
    e = ends_of(theta)
    EL = lam_EL(e)
    E, Sx = responses(e, pts)
    out = []
    for i in range(len(sel)):
        X = np.vstack([E[i][None] / EL, Sx[i] / EL[None]])[members[i]]  # (m, T)
        v = ok[sel[i]]
        Xv = X[:, v].T
        for c in range(3):
            y = R[sel[i], v, c]
            u, _ = nnls(Xv, y)
            out.append((y - Xv @ u) / max(np.sqrt(np.mean(y ** 2)), 1e-6))
    out.append(theta / PRIOR)
    return np.concatenate(out)
t0 = time.time()
r0 = resid(np.zeros(2 * nc)); print("initial cost", 0.5 * r0 @ r0, f"{time.time()-t0:.1f}s/eval", flush=True)
fit = least_squares(resid, np.zeros(2 * nc), x_scale=5.0, diff_step=0.2 / 5.0, max_nfev=12, verbose=2)
theta = fit.x
print("final cost", fit.cost, "path rms y/z", path_err(ends_of(theta)), f"{time.time()-t0:.0f}s")
pickle.dump(dict(theta=theta, ends=ends_of(theta), NI=NI), open(sys.argv[6], "wb"))
