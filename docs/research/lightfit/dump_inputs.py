"""Dump what the target-refinement experiment needs: refs (auto-step light fit), R, picks.

usage: dump_inputs.py CAPTURE RESOLUTION OUT.pkl
"""
import sys, pickle, numpy as np
from pathlib import Path
import pocketrefl.pipeline as PL
import pocketrefl.reconstruct.solve as S
from pocketrefl.pipeline import reconstruct
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors
from pocketrefl.reconstruct import locality as L
cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = sys.argv[3]
saved = {}
orig_setup = PL.locality_setup
def setup(samples, chart, progress):
    r = orig_setup(samples, chart, progress)
    saved.update(refs=r[0], B_meas=L.measured_tile_responses(samples, chart, r[0].light.exposure_ratio))
    return r
PL.locality_setup = setup
orig = S.solve_pixels_local
parts = []
def wrap(a, B, R, **kw):
    parts.append((np.array(R, np.float32), np.array(kw["R_sat"])))
    saved["nb"] = kw["neighbourhoods"]
    return orig(a, B, R, **kw)
S.solve_pixels_local = wrap
r = reconstruct(cap, None, resolution=(res, res), progress=False, references="local", clipped="bound")
R = np.concatenate([p[0] for p in parts]); Rsat = np.concatenate([p[1] for p in parts])
gt = load_ground_truth(cap)
obs = ObservedErrors(r.svbrdf, gt, cap, frame_step=3)
picks = [(gt.names[m], p, met) for m, v in obs.picks.items() for p, met in v]
brdfs = dict(zip(gt.names, gt.brdfs))
pickle.dump(dict(refs=saved["refs"], B_meas=saved["B_meas"], R=R, Rsat=Rsat, nb=saved["nb"], picks=picks,
                 brdfs=brdfs, res=res, idx=gt.at_texels((res, res), erode=1)), open(out, "wb"))
print("dumped", R.shape)
