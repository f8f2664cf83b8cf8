"""Model responses of the chart's references at arbitrary plane points, under the TRUE light
path and camera of a simulated capture (the simulator's own line-light kernels)."""
import json, math, numpy as np
from numba import njit
from pocketrefl.simulate import _kernels as K
from pocketrefl.simulate.light import gauss_legendre01
from pocketrefl.chart import load_chart
from pocketrefl.brdf.split import split

CAP = "/tmp/rc/demo/capture"


@njit(cache=True)
def render_points(pts, eye, P, width, ends, i0, glx, glw, tol, E, S):
    """E[n, t]: irradiance at pts[n] (normal +Z); S[n, j, t, c]: specular radiance of
    reference j at pts[n] towards eye, for frame t with the tube ends[t, 0] - ends[t, 1]."""
    f = np.empty(3)
    a = np.empty(3)
    for n in range(pts.shape[0]):
        x = pts[n, 0]
        y = pts[n, 1]
        wx = eye[0] - x
        wy = eye[1] - y
        wz = eye[2]
        nrm = math.sqrt(wx * wx + wy * wy + wz * wz)
        wx /= nrm
        wy /= nrm
        wz /= nrm
        for t in range(ends.shape[0]):
            p0 = ends[t, 0]
            d0 = ends[t, 1, 0] - p0[0]
            d1 = ends[t, 1, 1] - p0[1]
            d2 = ends[t, 1, 2] - p0[2]
            length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            a[0] = d0 / length
            a[1] = d1 / length
            a[2] = d2 / length
            E[n, t] = K.line_irradiance(x, y, 0.0, 0.0, 0.0, 1.0, p0, a, length, i0)
            for j in range(P.shape[0]):
                K.line_specular(P[j], x, y, wx, wy, wz, width[j], p0, a, length, i0, glx, glw, tol, f)
                S[n, j, t, 0] = f[0]
                S[n, j, t, 1] = f[1]
                S[n, j, t, 2] = f[2]


class Geometry:
    def __init__(self, cap=CAP, frame_indices=None):
        gt = f"{cap}/ground_truth"
        lp = json.load(open(f"{gt}/light_path.json"))
        cam = json.load(open(f"{gt}/camera.json"))
        sc = json.load(open(f"{gt}/scene.json"))
        self.light = lp["light"]
        fr = lp["frames"]
        ends = np.array([[f["p0"], f["p1"]] for f in fr], float)
        self.all_ends = ends
        self.frame_indices = np.arange(1, len(fr)) if frame_indices is None else np.asarray(frame_indices)
        self.ends = np.ascontiguousarray(ends[self.frame_indices])
        self.eye = np.asarray(cam["eye_mm"], float)
        self.target_origin = np.asarray(sc["target"]["origin_world_mm"], float)
        self.size_mm = np.asarray(sc["target"]["size_mm"], float)
        self.chart_origin = np.asarray(sc["chart_origin_world_mm"], float)
        self.chart = load_chart(f"{cap}/chart.json")
        self.spec = list(self.chart.specular)
        self.P = np.ascontiguousarray(np.stack([np.asarray(t.brdf.pack(), float) for t in self.spec]))
        self.width = np.ascontiguousarray(np.maximum(self.P[:, 7], 1e-3))
        self.s_sum = np.array([float(np.sum(split(t.brdf).s)) for t in self.spec])
        self.glx, self.glw = gauss_legendre01(int(self.light["nodes_per_side"]))
        self.i0 = float(self.light["intensity"])
        self.tol = float(self.light["skip_tol"])

    def texel_world(self, r, c, res):
        ry, rx = res
        x = (np.asarray(c) + 0.5) / rx * self.size_mm[0] + self.target_origin[0]
        y = (np.asarray(r) + 0.5) / ry * self.size_mm[1] + self.target_origin[1]
        return np.stack([x, y], axis=-1)

    def tile_points(self, tile, n=7, inset=0.2):
        x0, y0, x1, y1 = tile.rect_mm
        w, h = x1 - x0, y1 - y0
        u = (np.arange(n) + 0.5) / n
        xs = x0 + inset * w + u * (1 - 2 * inset) * w + self.chart_origin[0]
        ys = y0 + inset * h + u * (1 - 2 * inset) * h + self.chart_origin[1]
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X.ravel(), Y.ravel()], axis=1)

    def render(self, pts, ends=None, eye=None, P=None, width=None):
        pts = np.ascontiguousarray(pts, float)
        ends = self.ends if ends is None else np.ascontiguousarray(ends)
        eye = self.eye if eye is None else np.asarray(eye, float)
        P = self.P if P is None else P
        width = self.width if width is None else width
        E = np.empty((len(pts), len(ends)))
        S = np.empty((len(pts), len(P), len(ends), 3))
        render_points(pts, eye, P, width, ends, self.i0, self.glx, self.glw, self.tol, E, S)
        return E, S


def iq_mean(v, axis=0, trim=0.25):
    v = np.sort(v, axis=axis)
    n = v.shape[axis]
    k = int(np.floor(trim * n))
    return np.take(v, np.arange(k, n - k), axis=axis).mean(axis=axis)
