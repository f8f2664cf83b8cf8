"""The main validation case captured with an exposure compensation (the capture-side lever).

``python docs/research/clipping/exposure.py OUT EV [VARIANTS]``: simulate the main case (130
materials, 1280 x 720 x 900) with the default camera's auto-exposure shifted by ``EV`` stops
(both metering targets, ``Sensor.key`` and ``Sensor.highlight_key``, times 2**EV: what a
phone's exposure-compensation slider does), reconstruct it with ``VARIANTS`` (comma-separated,
default ``local+bound``) and write ``OUT/validation.json`` as ``pocketrefl validate`` does.
With ``CHART=FILE`` in the environment the capture is simulated with that chart file instead
of the default one (e.g. ``docs/research/chartspan/swap_chart.py``'s).
"""

import os
import sys
from dataclasses import replace
from pathlib import Path

import pocketrefl.chart as C
import pocketrefl.simulate.sensor as S
from pocketrefl.validate import protocol as P

out, ev = Path(sys.argv[1]), float(sys.argv[2])
variants = (sys.argv[3] if len(sys.argv) > 3 else "local+bound").split(",")
_Sensor = S.Sensor


def shifted(**kw):
    base = _Sensor(**kw)
    f = 2.0**ev
    return replace(base, key=base.key * f, highlight_key=base.highlight_key * f)


S.Sensor = shifted
if os.environ.get("CHART"):
    _load = C.load_chart
    C.load_chart = lambda path=None: _load(path if path is not None else os.environ["CHART"])
_plan = P.plan


def main_only(quick=False, parts=P.PARTS):
    case = _plan(quick, ["main"])[0]
    case.variants = variants
    return [case]


P.plan = main_only
P.run_validation(out, parts=["main"], progress=False)
