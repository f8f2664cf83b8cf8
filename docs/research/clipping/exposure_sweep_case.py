"""Sweep cases of the validation captured with an exposure compensation.

``python docs/research/clipping/exposure_sweep_case.py OUT EV [CASE,CASE...]``: the locality
and robustness parts' cases of those names (default ``sweep-target_mm50.0``, the 5 cm target;
``sweep`` is the baseline) with ``Setup.exposure_ev = EV``, reconstructed with ``paper`` and
``local+bound``; writes ``OUT/validation.json`` as ``pocketrefl validate`` does (case names
gain ``-evEV``).
"""

import sys
from dataclasses import replace
from pathlib import Path

from pocketrefl.validate import protocol as P

ev = float(sys.argv[2])
names = (sys.argv[3] if len(sys.argv) > 3 else "sweep-target_mm50.0").split(",")
cases = {c.name: c for c in P.plan(False, ["locality", "robustness"])}
picked = [
    P.Case(
        f"{n}-ev{ev:g}",
        cases[n].part,
        replace(cases[n].setup, exposure_ev=ev),
        cases[n].materials,
        ["paper", "local+bound"],
        label=f"{cases[n].label}, {ev:+g} EV",
    )
    for n in names
]
P.plan = lambda quick=False, parts=P.PARTS: picked
P.run_validation(Path(sys.argv[1]), parts=["locality", "robustness"], progress=False)
