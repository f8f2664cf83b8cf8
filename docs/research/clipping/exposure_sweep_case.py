"""A sweep case of the validation (the 5 cm target) captured with an exposure compensation.

``python docs/research/clipping/exposure_sweep_case.py OUT EV``: the locality part's
``sweep-target_mm50.0`` case (640 x 360 x 900, 33 materials, 5 cm target) with
``Setup.exposure_ev = EV``, reconstructed with ``paper`` and ``local+bound``; writes
``OUT/validation.json`` as ``pocketrefl validate`` does.
"""

import sys
from dataclasses import replace
from pathlib import Path

from pocketrefl.validate import protocol as P

ev = float(sys.argv[2])
base = [c for c in P.plan(False, ["locality"]) if c.name == "sweep-target_mm50.0"][0]
case = P.Case(
    f"t5-ev{ev:g}",
    "locality",
    replace(base.setup, exposure_ev=ev),
    base.materials,
    ["paper", "local+bound"],
    label=f"target 5 cm, {ev:+g} EV",
)
P.plan = lambda quick=False, parts=P.PARTS: [case]
P.run_validation(Path(sys.argv[1]), parts=["locality"], progress=False)
