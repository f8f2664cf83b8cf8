"""The light fit with other options on one capture: path error against the ground truth.

usage: lightfit_variants.py CAPTURE "dict(step=2);dict(z_prior_mm=5.0);..."
"""
import sys, json, numpy as np, time
from pathlib import Path
import pocketrefl.pipeline as PL
from pocketrefl.geometry import estimate_camera, estimate_light_path
cap = Path(sys.argv[1])
saved = {}
def setup(samples, chart, progress):
    saved.update(samples=samples, chart=chart); raise SystemExit
PL.locality_setup = setup
try:
    PL.reconstruct(cap, None, resolution=(64, 64), progress=False, references="local", clipped="bound")
except SystemExit:
    pass
samples, chart = saved["samples"], saved["chart"]
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]]).mean(1)
cam = estimate_camera(samples, chart)
gc = json.load(open(cap / "ground_truth/camera.json"))
print("camera eye est", np.round(cam.eye, 1), "true keys", list(gc)[:8])
for kw in [eval(a) for a in sys.argv[2].split(";")]:
    t0 = time.time()
    try:
        le = estimate_light_path(samples, chart, cam, **kw)
    except Exception as e:
        print(kw, "failed", e); continue
    d = le.ends.mean(1) - true
    seg = [f"{d[a:a+150,1].mean():6.1f}/{d[a:a+150,2].mean():5.1f}" for a in range(0, 900, 150)]
    print(kw, f"{time.time()-t0:.0f}s conv {le.converged} rms y {np.sqrt((d[:,1]**2).mean()):.1f} z {np.sqrt((d[:,2]**2).mean()):.1f} | dy/dz per 150 frames:", " ".join(seg), flush=True)
