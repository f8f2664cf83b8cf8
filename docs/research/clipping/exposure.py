"""Validation cases captured with an exposure compensation (the capture-side lever).

``python docs/research/clipping/exposure.py OUT EV [CASE,CASE...] [VARIANT,VARIANT...]``:
the protocol's cases of those names (default ``main``: 130 materials, 1280 x 720 x 900; or
sweep cases such as ``sweep``, ``sweep-target_mm50.0``) with ``Setup.exposure_ev = EV`` (the
camera's auto-exposure compensated by EV stops, ``Sensor.exposure_compensation``: what a
phone's exposure slider does), reconstructed with ``VARIANTS`` (default ``paper,local+bound``);
writes ``OUT/validation.json`` as ``pocketrefl validate`` does (case names gain ``-evEV``).
With ``CHART=FILE`` in the environment the captures are simulated with that chart file instead
of the default one (e.g. ``docs/research/chartspan/swap_chart.py``'s).
"""

import os
import sys
from dataclasses import replace
from pathlib import Path

import pocketrefl.chart as C
from pocketrefl.validate import protocol as P

out, ev = Path(sys.argv[1]), float(sys.argv[2])
names = (sys.argv[3] if len(sys.argv) > 3 else "main").split(",")
variants = (sys.argv[4] if len(sys.argv) > 4 else "paper,local+bound").split(",")
if os.environ.get("CHART"):
    _load = C.load_chart
    C.load_chart = lambda path=None: _load(path if path is not None else os.environ["CHART"])
cases = {c.name: c for c in P.plan(False, ["main", "locality", "robustness"])}
picked = [
    P.Case(
        f"{n}-ev{ev:g}",
        cases[n].part,
        replace(cases[n].setup, exposure_ev=ev),
        cases[n].materials,
        variants,
        label=f"{cases[n].label or n}, {ev:+g} EV",
    )
    for n in names
]
P.plan = lambda quick=False, parts=P.PARTS, variants=None: picked
P.run_validation(out, parts=["main", "locality", "robustness"], progress=False)
