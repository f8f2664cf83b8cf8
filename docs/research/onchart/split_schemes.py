"""How closely each column scheme of the local references follows the direct rendering.

usage: split_schemes.py DUMP.pkl [COLUMNS:TOLERANCE ...] (``docs/research/lightfit/
dump_inputs.py``'s pickle; default ``9:0 5:0.01 9:0.01 5:0.005 9:0.005``)

For blocks of 4 texel rows (the pipeline's at 128², ``pipeline.LOCAL_BLOCK``) at the top,
middle and bottom of the map: the seconds per block, the columns rendered, and the largest
|b_j(x, t) - direct| over the frames relative to the direct peak, for every texel and
reference whose peak there is at least 5 % of the reference's largest (median / p95 / max).
First, the direct peak of chrome's and tungsten-carbide's b_j(x) along the map's top row, every
8th column, and the error of 9 columns' interpolation there.
"""
import dataclasses
import pickle
import sys
import time

import numpy as np

from pocketrefl.reconstruct import locality as L

D = pickle.load(open(sys.argv[1], "rb"))
refs = D["refs"]
rx = refs.resolution[1]
direct = dataclasses.replace(refs, columns=rx, support=0.0, tolerance=0.0)
blocks = [(0, 4), (40, 44), (80, 84), (124, 128)]
ref = {b: direct.rows(*b) for b in blocks}
names = [t.name for t in refs.chart.specular]
B0 = ref[(0, 4)][1][:rx]
B9 = dataclasses.replace(direct, columns=9).rows(0, 1)[1]
for name in ("chrome", "tungsten-carbide"):
    j = names.index(name)
    pk, p9 = B0[:, j].max(axis=1), B9[:, j].max(axis=1)
    print(f"{name}, row 0, peak b_j(x) every 8th column:", np.round(pk[::8], 1).tolist())
    print("  9 columns' peak error, %:", np.round(100 * (p9 - pk)[::8] / pk[::8], 2).tolist())
rendered = []
_columns = L.LocalReferences._columns


def counted(self, rows, c0, c1):
    out = _columns(self, rows, c0, c1)
    rendered.append(len(out[0]))
    return out


L.LocalReferences._columns = counted
for spec in sys.argv[2:] or ["9:0", "5:0.01", "9:0.01", "5:0.005", "9:0.005"]:
    n0, tol = spec.split(":")
    rf = dataclasses.replace(refs, columns=int(n0), support=0.0, tolerance=float(tol))
    rendered.clear()
    t0 = time.perf_counter()
    errs = []
    for b in blocks:
        a, B = rf.rows(*b)
        B0 = ref[b][1]
        pk = B0.max(axis=2)
        ok = pk > 0.05 * pk.max(axis=0, keepdims=True)
        errs.append((np.abs(B - B0).max(axis=2) / np.maximum(pk, 1e-30))[ok])
    e = 100 * np.concatenate(errs)
    print(f"columns {n0} tolerance {tol}: {(time.perf_counter() - t0) / len(blocks):.2f} s per "
          f"block, columns {rendered}; |dB| / peak median {np.median(e):.3f} %, p95 "
          f"{np.percentile(e, 95):.3f} %, max {e.max():.2f} %", flush=True)
