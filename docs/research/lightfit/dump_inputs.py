"""Dump what the target-refinement experiment needs: refs (auto-step light fit), R, picks.

usage: dump_inputs.py CAPTURE RESOLUTION OUT.pkl
"""
import sys, pickle
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import run_recording_solve  # noqa: E402
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors
from pocketrefl.reconstruct import locality as L
cap = Path(sys.argv[1]); res = int(sys.argv[2]); out = sys.argv[3]
r, saved, R, Rsat = run_recording_solve(cap, res)
saved["B_meas"] = L.measured_tile_responses(saved["samples"], saved["chart"],
                                            saved["refs"].light.exposure_ratio)
gt = load_ground_truth(cap)
obs = ObservedErrors(r.svbrdf, gt, cap, frame_step=3)
picks = [(gt.names[m], p, met) for m, v in obs.picks.items() for p, met in v]
brdfs = dict(zip(gt.names, gt.brdfs))
pickle.dump(dict(refs=saved["refs"], B_meas=saved["B_meas"], R=R, Rsat=Rsat, nb=saved["nb"], picks=picks,
                 brdfs=brdfs, res=res, idx=gt.at_texels((res, res), erode=1)), open(out, "wb"))
print("dumped", R.shape)
