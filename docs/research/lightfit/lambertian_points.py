"""The Lambertian tile's model points of the light fit (auto step), for E_L at any path.

usage: lambertian_points.py CAPTURE OUT.pkl
"""
import sys, pickle, numpy as np
from pathlib import Path
import pocketrefl.pipeline as PL
from pocketrefl.geometry import estimate_camera
from pocketrefl.geometry.light import _TileModel, auto_step
from pocketrefl.capture.sample import TILE_INSET
cap = Path(sys.argv[1]); saved = {}
def setup(samples, chart, progress):
    saved.update(samples=samples, chart=chart); raise SystemExit
PL.locality_setup = setup
try:
    PL.reconstruct(cap, None, resolution=(32, 32), progress=False, references="local")
except SystemExit:
    pass
s, ch = saved["samples"], saved["chart"]
cam = estimate_camera(s, ch)
st = auto_step(s, ch)
m = _TileModel(cam, ch, s, st, TILE_INSET)
pickle.dump(dict(lam_pts=m.pts[m.slices[0]], step=st), open(sys.argv[2], "wb"))
print("step", st, m.pts[m.slices[0]].shape)
