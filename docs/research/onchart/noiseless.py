"""A target texel's noise-free calibrated sequence, from the simulator's own renderer, against
its local-reference model: is the references' mismatch in the rendering or in the sensor?

usage: noiseless.py DUMP.pkl NAME FIRST LAST (a main-case capture's dump, e.g. the TRUE-path
one of ``true_path_dump.py``; frames FIRST..LAST rendered)

The capture's case is rebuilt as ``pocketrefl.validate.protocol.simulate_case`` builds it;
each texel's pixels (their centres' plane points in the texel's square) and the Lambertian
tile's inset pixels are rendered with the light on and off (the ambient), and the texel's
sequence is calibrated as the pipeline does, ``r = d_L (I_x - I_x,off) / (I_L - I_L,off)``. Printed: the
noise-free sequence over the model ``a d + b_own s`` (the material's own albedos on its own
chart reference) and the capture's sequence over the same model, by frames from the peak.
"""
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "lightfit"))
from _samples import texels_of  # noqa: E402

from pocketrefl.brdf import get_material  # noqa: E402
from pocketrefl.brdf.split import split  # noqa: E402
from pocketrefl.chart import load_chart  # noqa: E402
from pocketrefl.simulate import _kernels as K  # noqa: E402
from pocketrefl.simulate.camera import default_camera  # noqa: E402
from pocketrefl.simulate.light import LinearLight, hand_path  # noqa: E402
from pocketrefl.simulate.scene import Scene  # noqa: E402
from pocketrefl.simulate.simulate import DEFAULT_AMBIENT, Renderer  # noqa: E402
from pocketrefl.simulate.targets import grid_target  # noqa: E402
from pocketrefl.validate import protocol as P  # noqa: E402

D = pickle.load(open(sys.argv[1], "rb"))
name, f0, f1 = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
refs, R, res, picks = D["refs"], D["R"], D["res"], D["picks"]
case = next(c for c in P.plan(False, ["main"]) if c.name == "main")
s = case.setup
mats = [get_material(n) for n in case.materials]
cols, rows = P._grid(len(mats))
chart = load_chart()
scene = Scene(grid_target(mats, cols, rows, size_mm=(s.target_mm, s.target_mm)), chart)
cam = default_camera(scene, s.width, s.height, distance_y=400.0 * s.distance,
                     height_mm=500.0 * s.distance)
light = LinearLight()
path = hand_path(s.frames, x_center=scene.x_center, seed=s.seed, length_mm=light.length_mm,
                 speed_variation=s.speed_variation)
ends = path.endpoints()
rd = Renderer(scene, cam, light, DEFAULT_AMBIENT)
xy = rd.pts


def render(idx, i, on):
    out = np.zeros((rd.n_pixels, 3), np.float32)
    d = ends[i, 1] - ends[i, 0]
    ln = float(np.linalg.norm(d))
    K.render_pixels(out, idx, rd.pts, rd.wo, rd.mat, rd.P, rd.width, rd.has_spec, rd.amb,
                    np.ascontiguousarray(ends[i, 0]), np.ascontiguousarray(d / ln), ln,
                    float(light.intensity), rd.glx, rd.glw, float(light.skip_tol), on)
    return out[idx].astype(np.float64)


# the Lambertian tile's inset pixels
lam = next(i for i, t in enumerate(chart.tiles) if t.role == "lambertian")
x0, y0, x1, y1 = chart.tiles[lam].rect_mm
ins = 0.2 * (x1 - x0)
cx, cy = xy[:, 0] - scene.chart_origin[0], xy[:, 1] - scene.chart_origin[1]
lam_idx = np.flatnonzero((rd.mat == scene.chart_offset + lam) & (cx > x0 + ins) & (cx < x1 - ins)
                         & (cy > y0 + ins) & (cy < y1 - ins))
names = [t.name for t in refs.chart.specular]
own = names.index(name)
sp = split(get_material(name).brdf())
tx, _, _ = texels_of(picks, name)
W = s.target_mm / res
tg = np.asarray(scene.target_origin)
frames = range(f0, f1 + 1)
for p in tx:
    rr, cc = divmod(int(p), res)
    u, v = xy[:, 0] - tg[0], xy[:, 1] - tg[1]
    idx = np.flatnonzero((u >= cc * W) & (u < (cc + 1) * W) & (v >= rr * W) & (v < (rr + 1) * W))
    both = np.ascontiguousarray(np.concatenate([idx, lam_idx]))
    off = render(both, 0, False)
    r = np.empty((len(frames), 3))
    for k, i in enumerate(frames):
        on = render(both, i, True) - off
        r[k] = 0.8 * on[: len(idx)].mean(0) / on[len(idx):].mean(0)
    a, B = refs.rows(rr, rr + 1, cc, cc + 1)
    t = np.array(frames) - 1  # sequence index t = frame - 1 (frame 0 is the light-off frame)
    m = a[0][t, None] * sp.d + B[0][own][t, None] * sp.s
    data = R[p][t]
    ip = int(np.argmax(m.sum(1)))
    line = []
    for lo, hi in [(-60, -30), (-30, -10), (-10, 10), (10, 30), (30, 60)]:
        sel = slice(max(0, ip + lo), max(0, ip + hi))
        line.append(f"[{lo},{hi}) {r[sel].sum() / m[sel].sum():.4f} {data[sel].sum() / m[sel].sum():.4f}")
    print(f"texel {p} ({len(idx)} px): noise-free/model, capture/model: " + "  ".join(line), flush=True)
