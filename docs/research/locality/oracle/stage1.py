"""Stage 1: baseline reconstruction of the demo capture at 128^2 (the pipeline as is), demo
figures, and a dump of what the oracle needs (calibrated target, chart side, warps)."""
import sys, json, pickle, time, numpy as np, shutil
from pathlib import Path
import pocketrefl.pipeline as pl
from pocketrefl.validate import load_ground_truth, material_errors
from pocketrefl.validate.errors import observed_errors
from pocketrefl.svbrdf import save
cap_dir = "/tmp/rc/demo/capture"
out = Path("/tmp/loc/out_base")
t0 = time.time()
res = pl.reconstruct(cap_dir, None, resolution=128, progress=False)
print("reconstruct", time.time() - t0, "s", res.timings.as_dict() if hasattr(res.timings, "as_dict") else "")
shutil.rmtree(out, ignore_errors=True)
save(res.svbrdf, out)
gt = load_ground_truth(cap_dir)
errs = material_errors(res.svbrdf, gt)
e80 = {e.name: e.mean for e in material_errors(res.svbrdf, gt, max_angle_deg=80)}
obs = observed_errors(res.svbrdf, gt, cap_dir)
rows = {e.name: (100 * e.mean, 100 * e80[e.name], 100 * obs[e.name]) for e in errs}
for k, v in rows.items():
    print(f"{k:24s} whole {v[0]:8.2f}  th80 {v[1]:7.2f}  obs {v[2]:6.2f}")
a = np.array(list(rows.values()))
print("mean", a.mean(0).round(2), "worst", a.max(0).round(2))
json.dump(rows, open("/tmp/loc/base_figures.json", "w"))
d = res.diagnostics
cal = d["calibrated"]
ta = d["tiles_aligned"]
np.savez("/tmp/loc/stage1.npz",
         target=cal.target, target_valid=cal.target_valid, tiles=cal.tiles, tiles_valid=cal.tiles_valid,
         tiles_match=cal.tiles_match, target_match=cal.target_match,
         frame_valid=cal.frame_valid, frame_indices=cal.frame_indices,
         tiles_warped=ta.warped, tiles_flags=ta.flags, tiles_positions=ta.positions,
         target_positions=d["target_positions"], a=d["a"], B=d["B"], B_sat=d["B_sat"],
         nb=d["neighbourhoods"], tile_names=np.array(cal.tile_names), tile_roles=np.array(cal.tile_roles),
         lambertian_index=cal.lambertian_index, reference=d["reference"])
print("done", time.time() - t0)
