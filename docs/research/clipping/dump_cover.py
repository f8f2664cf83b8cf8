"""Dump the main case's local-solve inputs as the shipped `local+bound` variant runs it (the
covering neighbourhoods), with the validation's picks and each material's observed error.

usage: dump_cover.py CAPTURE RESOLUTION OUT.pkl   (CAPTURE: OUT/captures/main of a validate run)
"""
import sys, pickle, functools
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightfit"))
import pocketrefl.pipeline as PL
PL.reconstruct = functools.partial(PL.reconstruct, neighbourhoods="cover")
import _samples
_samples.PL = PL
from _samples import run_recording_solve
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors
cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = sys.argv[3]
r, saved, R, Rsat = run_recording_solve(cap, res)
gt = load_ground_truth(cap)
obs = ObservedErrors(r.svbrdf, gt, cap, frame_step=3)
picks = [(gt.names[m], p, met) for m, v in obs.picks.items() for p, met in v]
brdfs = dict(zip(gt.names, gt.brdfs))
errs = obs.errors(r.svbrdf)
pickle.dump(dict(refs=saved["refs"], R=R, Rsat=Rsat, nb=saved["nb"], picks=picks,
                 brdfs=brdfs, res=res, errs=errs), open(out, "wb"))
import numpy as np
print("dumped", R.shape, "nb", saved["nb"].shape, "mean err", np.mean(list(errs.values())))
