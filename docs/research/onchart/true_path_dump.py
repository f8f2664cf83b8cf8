"""A dump whose references are rendered from the TRUE light path (the rest unchanged).

usage: true_path_dump.py CAPTURE DUMP.pkl LAMBERTIAN.pkl OUT.pkl (``docs/research/lightfit``'s
``dump_inputs.py`` and ``lambertian_points.py``); the result feeds ``alu.py`` like the dump.
"""
import dataclasses
import json
import pickle
import sys
from pathlib import Path

import numpy as np

from pocketrefl.geometry.light import _robust_mean_axis0
from pocketrefl.geometry.render import render_points
from pocketrefl.reconstruct import locality as L

cap = Path(sys.argv[1])
D = pickle.load(open(sys.argv[2], "rb"))
pts = pickle.load(open(sys.argv[3], "rb"))["lam_pts"]
refs = D["refs"]
frames = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
ends = np.array([[f["p0"], f["p1"]] for f in frames if f["on"]])
E, _ = render_points(pts, refs.camera.eye, ends, refs.light.brdf_params, irradiance_only=True)
light = dataclasses.replace(refs.light, ends=ends, lambertian_irradiance=_robust_mean_axis0(E))
D["refs"] = L.LocalReferences(refs.camera, light, refs.gains, refs.resolution, refs.chart)
pickle.dump(D, open(sys.argv[4], "wb"))
print("references from the true path:", ends.shape)
