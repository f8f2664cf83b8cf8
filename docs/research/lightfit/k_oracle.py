"""A capture reconstructed (local+bound) with the TRUE exposure ratios in the ambient
subtraction, or the estimated ones; observed error per material pickled to OUT_DIR/MODE.pkl.

usage: k_oracle.py CAPTURE RESOLUTION true|est OUT_DIR
"""
import sys, json, dataclasses, pickle, numpy as np
from pathlib import Path
import pocketrefl.pipeline as PL
from pocketrefl.validate.groundtruth import load_ground_truth
from pocketrefl.validate.errors import ObservedErrors
cap = Path(sys.argv[1]); res = int(sys.argv[2]); mode = sys.argv[3]; out = Path(sys.argv[4])
sens = json.load(open(cap / "ground_truth/sensor.json"))["frames"]
ew = np.array([f["exposure"] * np.array(f["wb"]) for f in sens])
orig = PL.locality_setup
info = {}
def setup(samples, chart, progress):
    local, locality = orig(samples, chart, progress)
    k_true = ew[samples.frame_indices] / ew[samples.light_off.frame_index]
    info["scale"] = np.median(local.light.exposure_ratio / k_true, axis=0)
    if mode == "true":
        local = dataclasses.replace(local, light=dataclasses.replace(local.light, exposure_ratio=k_true))
    return local, locality
PL.locality_setup = setup
r = PL.reconstruct(cap, None, resolution=(res, res), progress=False, references="local", clipped="bound")
gt = load_ground_truth(cap)
e = ObservedErrors(r.svbrdf, gt, cap, frame_step=3).errors(r.svbrdf)
v = np.array(list(e.values()))
print(mode, "k scale", np.round(info["scale"], 3), "observed %.2f / %.2f" % (100 * v.mean(), 100 * v.max()))
pickle.dump(e, open(out / f"{mode}.pkl", "wb"))
