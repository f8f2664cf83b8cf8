"""The light fit with other options on one capture: path and exposure-scale error against
the ground truth; the fitted ends pickled for oracle_true_path.py (the exposure ratios to OUT.kr).

usage: lightfit_variants.py CAPTURE "dict(step=2);dict(data_weight=1.0);dict(_smooth=0.025)" OUT.pkl
(``_smooth``: the module's SMOOTHNESS for that variant; 0.1 otherwise)
"""
import sys, json, pickle, time
import numpy as np
from pathlib import Path
sys.path.insert(0, str(Path(__file__).parent))
from _samples import samples_and_chart  # noqa: E402
import pocketrefl.geometry.light as GL
from pocketrefl.geometry import estimate_camera, estimate_light_path
cap, variants, out = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
samples, chart = samples_and_chart(cap)
gtl = json.load(open(cap / "ground_truth/light_path.json"))["frames"]
true = np.array([[f["p0"], f["p1"]] for f in gtl if f["on"]]).mean(1)
sens = json.load(open(cap / "ground_truth/sensor.json"))["frames"]
ew = np.array([f["exposure"] * np.array(f["wb"]) for f in sens])
k_true = ew[samples.frame_indices] / ew[samples.light_off.frame_index]
cam = estimate_camera(samples, chart)
print("camera eye est", np.round(cam.eye, 1), flush=True)
ENDS, KR = {}, {}
for kw in [eval(a) for a in variants.split(";")]:
    label = repr(kw)
    GL.SMOOTHNESS = kw.pop("_smooth", 0.1)
    t0 = time.time()
    try:
        le = estimate_light_path(samples, chart, cam, **kw)
    except Exception as e:
        print(label, "failed", e); continue
    ENDS[label], KR[label] = le.ends, le.exposure_ratio
    pickle.dump(ENDS, open(out, "wb")); pickle.dump(KR, open(out + ".kr", "wb"))
    d = le.ends.mean(1) - true
    seg = [f"{d[a:a+150,1].mean():6.1f}/{d[a:a+150,2].mean():5.1f}" for a in range(0, len(d), 150)]
    ks = np.median(le.exposure_ratio / k_true, axis=0)
    print(label, f"{time.time()-t0:.0f}s conv {le.converged} rms y {np.sqrt((d[:,1]**2).mean()):.1f}"
          f" z {np.sqrt((d[:,2]**2).mean()):.1f} k scale {np.round(ks, 3)} | dy/dz per 150 frames:",
          " ".join(seg), flush=True)
