"""A variant of the kernels with a prior on the *relative* overshoot: weight BOUND_OVERSHOOT *
(y_ref / y)^REL_POWER above a bound y, y_ref the texel's largest bound (frames whose calibrated
clip level is low, the light near, weigh less). Measured, not adopted (REPORT.md section 4).

``install(power)`` writes the shipped _kernels.py patched so, and loads it as
pocketrefl.reconstruct._kernels before anything imports the solver; variants.py uses it with
REL=1 (POW= the power, OW= the weight; a fresh NUMBA_CACHE_DIR).
"""
import importlib.util, sys, os
from pathlib import Path

SRC = Path(__file__).resolve().parents[3] / "src/pocketrefl/reconstruct/_kernels.py"
OUT = Path(os.environ.get("TMPDIR", "/tmp"))
def install(power=2.0):
    s = open(SRC).read()
    s = s.replace('''@njit
def _hinge(XT, rows, u, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, n):''', '''@njit
def _yref(Yc, satlist, nsat):
    m = 0.0
    for a in range(nsat):
        for c in range(3):
            v = Yc[satlist[a], c]
            if v > m:
                m = v
    return m


@njit
def _cw(code, y, yref):
    if code == 0:
        return 0.0
    if code == 2:
        return BOUND_OVERSHOOT * (yref / y) ** REL_POWER
    return 1.0


@njit
def _hinge(XT, rows, u, dcol, scol, Yc, Yk, f_mask, satlist, nsat, act, n):''')
    s = s.replace('''    total = 0.0
    changed = False
    for a in range(nsat):
        t = satlist[a]
        skip = f_mask[t] != 0''', '''    total = 0.0
    changed = False
    yref = _yref(Yc, satlist, nsat)
    for a in range(nsat):
        t = satlist[a]
        skip = f_mask[t] != 0''')
    assert "                    total += BOUND_OVERSHOOT * d * d\n" in s
    s = s.replace("                    total += BOUND_OVERSHOOT * d * d\n", "                    total += BOUND_OVERSHOOT * (yref / y) ** REL_POWER * d * d\n")
    old = '''    dyy = 0.0
    for a in range(nsat):
        al = 0.0'''
    assert old in s
    s = s.replace(old, '''    dyy = 0.0
    yref = _yref(Yc, satlist, nsat)
    for a in range(nsat):
        al = 0.0''')
    old = '''            wt = _code_weight(code) - _code_weight(o)
            if wt == 0.0:
                continue
            moved = True
            y = Yc[satlist[a], c]'''
    assert old in s
    s = s.replace(old, '''            y = Yc[satlist[a], c]
            wt = _cw(code, y, yref) - _cw(o, y, yref)
            if wt == 0.0:
                continue
            moved = True''')
    s = s.replace("BOUND_OVERSHOOT = 3e-4", f"BOUND_OVERSHOOT = {float(os.environ.get('OW','3e-4'))!r}\nREL_POWER = {power!r}")
    path = OUT / f"_kernels_rel_{os.getpid()}.py"
    open(path, "w").write(s)
    spec = importlib.util.spec_from_file_location("pocketrefl.reconstruct._kernels", path,
                                                  submodule_search_locations=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "pocketrefl.reconstruct"
    sys.modules["pocketrefl.reconstruct._kernels"] = mod
    spec.loader.exec_module(mod)
    import pocketrefl.reconstruct as pr
    pr._kernels = mod
    return mod
