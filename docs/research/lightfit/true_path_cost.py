"""The light fit's data cost at the TRUE path against the fitted paths (is the model biased?).

usage: true_path_cost.py CAPTURE STEP ENDS.pkl OUT.pkl (ENDS.pkl from lightfit_variants.py).
Each path's cost is minimised over the tile gains and the 3 ambient constants only (no priors);
OUT.pkl holds the residuals (J, T, 3), the ratios u, the weights and the tiles' roughness, for
the highlight-time comparison of the README (data against model at the true path).
"""
import sys, json, pickle, numpy as np, time
from pathlib import Path
from scipy.optimize import least_squares
sys.path.insert(0, str(Path(__file__).parent))
from _samples import samples_and_chart  # noqa: E402
import pocketrefl.geometry.light as GL
from pocketrefl.geometry import estimate_camera, estimate_light_path
cap = Path(sys.argv[1]); step = int(sys.argv[2])
samples, chart = samples_and_chart(cap)
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]])
cam = estimate_camera(samples, chart)
rows, L = GL._tile_rows(samples, chart)
tiles = np.asarray(samples.tiles, np.float64); sat = np.asarray(samples.tiles_saturated, bool)
off = np.asarray(samples.light_off.tiles, np.float64)
v, vL, o, oL = tiles[rows], tiles[L], off[rows], off[L]
valid = (~sat[rows]) & (~sat[L])[None]
model = GL._TileModel(cam, chart, samples, step, GL.TILE_INSET)
u = model.dL[None, None] * v / vL[None]
J, T, _ = u.shape
peak = np.array([u[j][valid[j]].max() for j in range(J)])
sigma = 0.01 + 0.02 * peak[:, None, None] + 0.05 * np.abs(u)
w = np.where(valid[:, :, None], 1.0 / sigma, 0.0)
def resid_for(ends):
    rad, radL = model(ends)
    def f(q):
        g = np.exp(q[:J]); b = np.exp(q[J:])
        N = g[:, None, None] * rad + b[None, None] * o[:, None, :]
        D = radL + b[None] * oL[None]
        return ((u - model.dL * N / D[None]) * w).ravel()
    q0 = np.r_[np.zeros(J), np.log(np.full(3, 3e-4))]
    r = least_squares(f, q0, method="lm")
    return r.fun.reshape(J, T, 3), r.x
out = {}
for name, ends in [("true", true)] + [(k, e) for k, e in pickle.load(open(sys.argv[3], "rb")).items()]:
    R, q = resid_for(ends)
    out[name] = (R, q)
    print(f"{name:40s} cost {0.5*(R**2).sum():8.2f} rms {np.sqrt((R[valid]**2).mean()):.4f} beta {np.round(np.exp(q[J:])*1e4,3)} gains {np.round(np.exp(q[:J]).min(),3)}-{np.round(np.exp(q[:J]).max(),3)}", flush=True)
pickle.dump(dict(out=out, u=u, w=w, valid=valid, P7=model.P0[:, 7]), open(sys.argv[4], "wb"))
