"""Stage 1b: the pipeline's aligned target vectors R and their flags (what solve_pixels gets)."""
import numpy as np, pocketrefl.pipeline as pl
orig = pl._solve_chunked
def grab(a, B, R, B_sat, R_sat, nb, bar):
    np.save("/tmp/loc/R_aligned.npy", R); np.save("/tmp/loc/R_sat.npy", R_sat)
    np.save("/tmp/loc/B0_pipeline.npy", B)
    return orig(a, B, R, B_sat, R_sat, nb, bar)
pl._solve_chunked = grab
pl.reconstruct("/tmp/rc/demo/capture", None, resolution=128, progress=False)
print("ok")
